"""Prediction on images, folders and videos: disparity PNGs, depth ``.npy``, uncertainty maps.

Any input size: frames are resized to the model's training resolution (INTER_AREA), and the scaled
disparity is resized back (bilinear) before inverting, so every output has the input's size. Depth
is in the model's (self-supervised, scale-ambiguous) units. Discrete heads also give per-pixel
entropy and the standard deviation of the bins (normalised disparity) from the probability volume.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from depthbins.discretization.uncertainty import bin_std, entropy
from depthbins.geometry.disparity import disp_to_depth
from depthbins.lightning.callbacks import colormap

IMAGE_EXTS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
VIDEO_EXTS = {".mp4", ".avi", ".mov", ".mkv", ".webm"}


def frames(path: Path, video_stride: int = 1) -> Iterator[tuple[str, np.ndarray]]:
    """``(name, RGB uint8)`` for an image, every image of a folder, or every n-th frame of a video."""
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTS)
        if not files:
            raise FileNotFoundError(f"{path}: no images ({', '.join(sorted(IMAGE_EXTS))})")
        for p in files:
            yield from frames(p)
        return
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    if path.suffix.lower() in VIDEO_EXTS:
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise ValueError(f"{path}: cannot open the video")
        i = 0
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            if i % video_stride == 0:
                yield f"{path.stem}_{i:06d}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            i += 1
        cap.release()
        return
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{path}: cannot decode the image")
    yield path.stem, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@torch.no_grad()
def predict_frame(module, rgb: np.ndarray, height: int, width: int) -> dict[str, np.ndarray]:
    """One RGB frame → ``disp`` (scaled disparity), ``depth``, and for discrete heads ``entropy``,
    ``std`` — all at the frame's own size, float32."""
    H, W = rgb.shape[:2]
    small = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
    x = torch.from_numpy(small).permute(2, 0, 1)[None].float().div(255).to(module.device)
    out = module.inference_net()(x, scales=(0,))[0]
    objective = module.model.objective
    scaled, _ = disp_to_depth(out.disp, objective.min_depth, objective.max_depth)
    scaled = F.interpolate(scaled, (H, W), mode="bilinear", align_corners=False)
    result = {"disp": scaled[0, 0].cpu().numpy(), "depth": (1 / scaled)[0, 0].cpu().numpy()}
    if out.prob is not None:
        up = lambda t: F.interpolate(t, (H, W), mode="bilinear", align_corners=False)[0, 0].cpu().numpy()  # noqa: E731
        result["entropy"] = up(entropy(out.prob))
        result["std"] = up(bin_std(out.prob, out.bins))
    return result


def write_outputs(out_dir: Path, name: str, result: dict[str, np.ndarray], force: bool) -> list[Path]:
    paths = {"disp": out_dir / f"{name}_disp.png", "depth": out_dir / f"{name}_depth.npy"}
    if "entropy" in result:
        paths["entropy"] = out_dir / f"{name}_entropy.png"
        paths["uncertainty"] = out_dir / f"{name}_uncertainty.npz"
    existing = [p for p in paths.values() if p.exists()]
    if existing and not force:
        raise FileExistsError(f"{existing[0]} exists; pass force=true to replace the outputs")
    cv2.imwrite(str(paths["disp"]), cv2.cvtColor(colormap(result["disp"]), cv2.COLOR_RGB2BGR))
    np.save(paths["depth"], result["depth"].astype(np.float32))
    if "entropy" in result:
        ent = result["entropy"]
        cv2.imwrite(str(paths["entropy"]), cv2.cvtColor(colormap(ent, 99), cv2.COLOR_RGB2BGR))
        np.savez_compressed(paths["uncertainty"], entropy=ent.astype(np.float32), std=result["std"].astype(np.float32))
    return list(paths.values())
