"""Prediction on images, folders and videos: disparity PNGs, depth ``.npy``, uncertainty maps.

Any input size: frames are resized to the model's training resolution (INTER_AREA), and the scaled
disparity is resized back (bilinear) before inverting, so every output has the input's size. Depth
is in metres for a metric model (``supervision=mv``, its tracked scale applied) and a stereo-trained
one (×5.4), else in the monocular model's scale-free units; ``predictions.json`` says which
(:func:`depth_units`). With uncertainty sources (``uncertainty=``,
by default the volume's for a discrete head: entropy, the bins' standard deviation and the same in
metres; ``post`` for any head) each map is written too (:mod:`depthbins.uncertainty.sources`).
"""

from __future__ import annotations

import tempfile
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from depthbins.data.check import read_image_checked
from depthbins.files import WriteError, describe_write_failure
from depthbins.plots import colormap

IMAGE_EXTS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
VIDEO_EXTS = {".mp4", ".avi", ".mov", ".mkv", ".webm"}


@dataclass
class Frame:
    """One input: its output ``name``, its ``source`` and the RGB image — or why there is none."""

    name: str
    source: str
    rgb: np.ndarray | None = None
    problem: str | None = None


def output_names(files: list[Path]) -> dict[Path, str]:
    """Output stems: the file's stem, or ``<stem>_<ext>`` where two inputs share a stem
    (``a.png`` and ``a.jpg`` must not overwrite each other's outputs)."""
    stems = Counter(p.stem for p in files)
    return {p: p.stem if stems[p.stem] == 1 else f"{p.stem}_{p.suffix[1:].lower()}" for p in files}


def frames(path: Path, video_stride: int = 1) -> Iterator[Frame]:
    """Every input of an image, a folder of images or a video (every n-th frame). A file that
    cannot be decoded (or is truncated) yields a :class:`Frame` with its ``problem``; the others
    still come."""
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTS | VIDEO_EXTS and p.is_file())
        if not files:
            raise FileNotFoundError(f"{path}: no images or videos ({', '.join(sorted(IMAGE_EXTS | VIDEO_EXTS))})")
        names = output_names(files)
        for p in files:
            yield from _file_frames(p, names[p], video_stride)
        return
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    yield from _file_frames(path, path.stem, video_stride)


def _file_frames(path: Path, name: str, video_stride: int) -> Iterator[Frame]:
    if path.suffix.lower() in VIDEO_EXTS:
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            yield Frame(name, str(path), problem="cannot open the video")
            return
        i = 0
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            if i % video_stride == 0:
                yield Frame(f"{name}_{i:06d}", f"{path} frame {i}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            i += 1
        cap.release()
        if i == 0:
            yield Frame(name, str(path), problem="the video has no decodable frame")
        return
    bgr, problem = read_image_checked(path)
    if problem:
        yield Frame(name, str(path), problem=problem)
        return
    yield Frame(name, str(path), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def check_writable(out_dir: Path) -> None:
    """Create ``out_dir`` and make sure files can be written there (before any prediction runs)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out_dir, prefix=".depthbins-write-test-"):
            pass
    except OSError as err:
        raise WriteError(err.errno or 0, describe_write_failure(out_dir / "<outputs>", err)) from None


@torch.no_grad()
def predict_frame(module, rgb: np.ndarray, height: int, width: int, sources: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """One RGB frame → ``disp`` (scaled disparity), ``depth``, and one map per uncertainty source
    (default: the module's, i.e. the volume's for a discrete head; ``depth_std`` in metres) — all at
    the frame's own size, float32."""
    H, W = rgb.shape[:2]
    sources = module.uncertainty_sources if sources is None else tuple(sources)
    small = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
    x = torch.from_numpy(small).permute(2, 0, 1)[None].float().div(255).to(module.device)
    scaled, maps, _ = module.predict_with_uncertainty(x, sources)
    up = lambda t: F.interpolate(t, (H, W), mode="bilinear", align_corners=False)[0, 0].cpu().numpy()  # noqa: E731
    scaled = up(scaled)
    factor = depth_units(module)[1]
    result = {"disp": scaled, "depth": factor / scaled}
    # a spread in depth is in the depth's unit (metres for a metric or stereo model)
    result.update({f"uncertainty/{name}": up(m) * (factor if name == "depth_std" else 1.0) for name, m in maps.items()})
    return result


def depth_units(module) -> tuple[str, float]:
    """``(unit, factor)`` of the depth a module predicts: ``("metres", 1)`` for a metric model
    (``supervision=mv``; its tracked metres per network unit where it has one), ``("metres", 5.4)`` for a stereo-trained one (KITTI's baseline over the
    training's 0.1), else ``("relative", 1)`` (monocular: scale-free, a median ratio away from metres)."""
    median_scaling, factor = module.eval_scaling
    if getattr(module, "metric", False):
        return "metres", float(factor) * module.metres_per_unit()
    if not median_scaling and factor != 1.0:
        return "metres", float(factor)
    return "relative", 1.0


MANIFEST = "predictions.json"


def _manifest(module, ckpt_path) -> dict:
    unit, factor = depth_units(module)
    return {"checkpoint": str(ckpt_path), "depth_unit": unit, "depth_factor": factor, "metric": bool(getattr(module, "metric", False))}


def check_manifest(out_dir: Path, module, ckpt_path, force: bool) -> None:
    """Refuse (``FileExistsError``) an output folder whose ``predictions.json`` describes another
    checkpoint's outputs, unless ``force``: its depths would be mixed with these under one unit."""
    import json

    path = Path(out_dir) / MANIFEST
    if force or not path.is_file():
        return
    try:
        found = json.loads(path.read_text())
    except (OSError, ValueError):
        found = {}
    if found != _manifest(module, ckpt_path):
        raise FileExistsError(f"{path} describes the outputs of {found.get('checkpoint', 'another run')!r}; pass force=true or another output_dir")


def write_manifest(out_dir: Path, module, ckpt_path) -> Path:
    """``predictions.json`` beside the outputs: the checkpoint and the depth's unit (``depth_unit``:
    ``metres`` or ``relative``) and factor, written atomically."""
    import json

    from depthbins.files import atomic_write_text

    path = Path(out_dir) / MANIFEST
    atomic_write_text(path, json.dumps(_manifest(module, ckpt_path), indent=2) + "\n")
    return path


def _imwrite(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise WriteError(0, describe_write_failure(path, OSError("cv2.imwrite returned False")))


#: The percentile of an uncertainty map that its colour bar's top stands for (robust to outliers).
UNCERTAINTY_VMAX_PERCENTILE = 99


def write_outputs(out_dir: Path, name: str, result: dict[str, np.ndarray], force: bool) -> list[Path]:
    """``<name>_disp.png``, ``<name>_depth.npy`` and, with uncertainty sources, ``<name>_<source>.png``
    (magma, 0 to the map's 99th percentile) and ``<name>_uncertainty.npz`` (every source's map at
    the input's size, and ``<source>_range``: the colour bar's ``[min, max]`` in the source's unit).
    Existing outputs are replaced only with ``force``; every write is checked
    (:class:`~depthbins.files.WriteError` says where and why it failed)."""
    sources = [k.split("/", 1)[1] for k in result if k.startswith("uncertainty/")]
    paths = {"disp": out_dir / f"{name}_disp.png", "depth": out_dir / f"{name}_depth.npy"}
    for source in sources:
        paths[source] = out_dir / f"{name}_{source}.png"
    if sources:
        paths["uncertainty"] = out_dir / f"{name}_uncertainty.npz"
    existing = [p for p in paths.values() if p.exists()]
    if existing and not force:
        raise FileExistsError(f"{existing[0]} exists; pass force=true to replace the outputs")
    _imwrite(paths["disp"], colormap(result["disp"]))
    arrays = {}
    for source in sources:
        u = result[f"uncertainty/{source}"].astype(np.float32)
        arrays[source] = u
        arrays[f"{source}_range"] = np.array([0.0, float(np.percentile(u, UNCERTAINTY_VMAX_PERCENTILE)) or 1.0], np.float32)
    try:
        np.save(paths["depth"], result["depth"].astype(np.float32))
        if sources:
            np.savez_compressed(paths["uncertainty"], **arrays)
    except OSError as err:
        raise WriteError(err.errno or 0, describe_write_failure(out_dir / name, err)) from None
    for source in sources:
        _imwrite(paths[source], colormap(arrays[source], UNCERTAINTY_VMAX_PERCENTILE))
    return list(paths.values())
