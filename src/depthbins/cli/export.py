"""``depthbins-export``: the depth network with its head as ONNX or TorchScript.
::

    depthbins-export ckpt_path=logs/train/runs/<run>/checkpoints/last.ckpt format=onnx output=model.onnx
    depthbins-export ckpt_path=… format=torchscript

examples/onnx_predict.py runs the ONNX file with onnxruntime, numpy and OpenCV only.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from omegaconf import DictConfig

from depthbins.cli._hydra import hydra_app


@hydra_app("export")
def main(cfg: DictConfig) -> None:
    from depthbins.app.export import FORMATS, export_onnx, export_torchscript
    from depthbins.app.predict import depth_units
    from depthbins.config import ConfigError
    from depthbins.files import WriteError, check_writable_folder
    from depthbins.stack import load_module

    if cfg.format not in FORMATS:
        sys.exit(f"depthbins-export: format={cfg.format!r} must be one of {', '.join(FORMATS)}")
    ckpt = Path(cfg.ckpt_path)
    output = Path(cfg.output) if cfg.output else ckpt.with_suffix(".onnx" if cfg.format == "onnx" else ".pt")
    if output.exists() and not cfg.force:
        sys.exit(f"depthbins-export: {output} exists; pass force=true to replace it")
    try:
        check_writable_folder(output.parent, output.name)  # before the work, not after it
        module, train_cfg = load_module(ckpt, fast_inference=False, uncertainty="none")
    except (ConfigError, WriteError) as err:
        sys.exit(f"depthbins-export: {err}")
    height, width = int(cfg.height or train_cfg.data.height), int(cfg.width or train_cfg.data.width)
    if height % 32 or width % 32:
        sys.exit(f"depthbins-export: height={height} and width={width} must be multiples of 32")
    net = module.depth_net.eval()
    t0 = time.perf_counter()
    try:
        if cfg.format == "torchscript":
            export_torchscript(net, output, height, width)
            print(f"wrote {output} ({height}x{width}, loaded back and checked; {time.perf_counter() - t0:.1f} s)")
            return
        head = train_cfg.discretization._target_.rsplit(".", 1)[-1]
        rng = net.depth_range
        metadata = {"depthbins.head": head, "depthbins.min_depth": str(rng.min_depth), "depthbins.max_depth": str(rng.max_depth),
                    "depthbins.height": str(height), "depthbins.width": str(width), "depthbins.checkpoint": ckpt.name,
                    "depthbins.metric": str(bool(module.metric)).lower(), "depthbins.depth_unit": depth_units(module)[0],
                    "depthbins.depth_factor": str(depth_units(module)[1])}
        sigma = module.trained_uncertainty().sigma
        if sigma is not None:  # the sigma output: which trained source it is, in which unit
            from depthbins.uncertainty.sources import SOURCES

            metadata.update({"depthbins.sigma": sigma, "depthbins.sigma_unit": SOURCES[sigma].unit})
        _, errors = export_onnx(net, output, height, width, int(cfg.opset), metadata, check=bool(cfg.check))
    except WriteError as err:
        sys.exit(f"depthbins-export: {err}; {'the earlier ' + output.name + ' is kept' if output.exists() else 'no file was left'}")
    except (OSError, RuntimeError, AssertionError) as err:
        sys.exit(f"depthbins-export: {output} was not written: {err}")
    print(f"wrote {output} ({height}x{width}, opset {cfg.opset}, dynamic batch; {time.perf_counter() - t0:.1f} s)")
    if errors is not None:
        print("onnxruntime agrees with the eager model: " + ", ".join(f"{k} {v:.1e}" for k, v in errors.items()))
    elif cfg.check:
        print("not checked: onnxruntime is not installed (pip install 'depthbins[export]')")

if __name__ == "__main__":
    main()
