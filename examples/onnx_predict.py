"""Depth from a depthbins ONNX export with onnxruntime, numpy and OpenCV only (no torch).

    python examples/onnx_predict.py model.onnx street.jpg street_disp.png
"""
import sys

import cv2
import numpy as np
import onnxruntime as ort

model, image, output = sys.argv[1:4]
session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
meta = session.get_modelmeta().custom_metadata_map  # depth range and resolution, written by depthbins-export
height, width = int(meta["depthbins.height"]), int(meta["depthbins.width"])
bgr = cv2.imread(image)
if bgr is None:
    sys.exit(f"{image}: cannot read the image")
rgb = cv2.cvtColor(cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
outputs = dict(zip([o.name for o in session.get_outputs()], session.run(None, {"image": rgb.transpose(2, 0, 1)[None].astype(np.float32) / 255})))
disp = outputs["disp"][0, 0]  # normalised disparity in [0, 1]; Monodepth2's disp_to_depth gives depth:
lo, hi = 1 / float(meta["depthbins.max_depth"]), 1 / float(meta["depthbins.min_depth"])
depth = 1 / (lo + (hi - lo) * disp)  # up to the unknown monocular scale
cv2.imwrite(output, cv2.applyColorMap((255 * disp / disp.max()).astype(np.uint8), cv2.COLORMAP_MAGMA))
print(f"{output}: depth {np.percentile(depth, 5):.2f}-{np.percentile(depth, 95):.2f} (scaled units); outputs: {', '.join(outputs)}")
