"""``gt_depths.npz``: the test split's ground-truth depth maps — export, save and load, without pickles.

Monodepth2 stores the maps as one NumPy *object* array under key ``data`` (the test dates have
different image sizes), which ``np.load`` can only read with ``allow_pickle=True``: a crafted file
then runs whatever code its pickle names. depthbins never does that:

- **depthbins' layout** (what :func:`save_gt_depths` writes): ``shapes`` ``(N, 2)`` int64 and
  ``depths``, every map's float32 values concatenated in order, plus ``format`` =
  ``"depthbins-ragged-v1"``. Plain arrays only; read with ``allow_pickle=False``.
- **Monodepth2's object-array files** (``export_gt_depth.py``'s output, and the files people already
  have) are read by :func:`read_object_array`, an unpickler that knows exactly the four globals a
  pickled array of arrays needs (``ndarray``, ``dtype``, ``_reconstruct`` and ``_codecs.encode``) and
  refuses every other one with :class:`~depthbins.files.UnsafeFileError`, before anything runs.
  The result must be a 1-D array of numeric 2-D arrays.
- A plain ``(N, H, W)`` numeric ``data`` array (all maps the same size) is read as it is.

Monodepth2's own ``evaluate_depth.py`` cannot read the ragged layout; depthbins reads both, and
``depthbins-export-gt format=monodepth2`` writes the object-array layout for such tools.
"""

from __future__ import annotations

import codecs
import pickle
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from depthbins.data.errors import DataError
from depthbins.data.kitti.layout import calib_dir, velodyne_path
from depthbins.data.kitti.splits import SplitEntry
from depthbins.data.kitti.velodyne import generate_depth_map
from depthbins.files import UnsafeFileError, atomic_write_bytes

FORMAT = "depthbins-ragged-v1"
GT_FILE = "gt_depths.npz"


# ------------------------------------------------------------------------- writing
GT_LAYOUTS = ("depthbins", "monodepth2")


def save_gt_depths(maps: Sequence[np.ndarray], output: str | Path, force: bool = False, layout: str = "depthbins") -> Path:
    """Write ``maps`` (2-D float arrays), atomically; an existing file is replaced only with ``force``.

    ``layout``: ``depthbins`` (the ragged, pickle-free layout) or ``monodepth2`` — one 1-D object
    array under ``data``, what Monodepth2's ``evaluate_depth.py`` and other tools load with
    ``allow_pickle=True`` (depthbins reads it back without unpickling anything but arrays)."""
    import io

    if layout not in GT_LAYOUTS:
        raise ValueError(f"format={layout!r} must be one of {GT_LAYOUTS}")

    output = Path(output)
    if output.exists() and not force:
        raise FileExistsError(f"{output} exists; pass force=true to overwrite it")
    maps = [np.asarray(m, dtype=np.float32) for m in maps]
    for i, m in enumerate(maps):
        if m.ndim != 2:
            raise ValueError(f"depth map {i} has shape {m.shape}; expected (H, W)")
    buffer = io.BytesIO()
    if layout == "monodepth2":
        data = np.empty(len(maps), dtype=object)  # 1-D even when every map has one size (np.array would stack them)
        for i, m in enumerate(maps):
            data[i] = m
        np.savez_compressed(buffer, data=data)
    else:
        shapes = np.array([m.shape for m in maps], dtype=np.int64).reshape(-1, 2)
        depths = np.concatenate([m.ravel() for m in maps]) if maps else np.zeros(0, np.float32)
        np.savez_compressed(buffer, format=np.array(FORMAT), shapes=shapes, depths=depths)
    atomic_write_bytes(output, buffer.getvalue())
    return output


def export_gt_depths(root: str | Path, entries: Sequence[SplitEntry], output: str | Path, variant: str = "monodepth2", force: bool = False,
                     layout: str = "depthbins") -> Path:
    """Monodepth2's ``export_gt_depth.py``: camera 2, ``vel_depth=True``, one map per test line
    (the same maps, stored without pickles — see the module docstring)."""
    output = Path(output)
    if output.exists() and not force:
        raise FileExistsError(f"{output} exists; pass force=true to overwrite it")
    maps = [generate_depth_map(calib_dir(root, e.folder), velodyne_path(root, e.folder, e.frame), 2, True, variant) for e in entries]
    return save_gt_depths(maps, output, force=True, layout=layout)


# ------------------------------------------------------------------------- reading
_ALLOWED_GLOBALS = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("numpy.core.multiarray", "_reconstruct"): np.ndarray.__reduce__(np.zeros(0))[0],
    ("numpy._core.multiarray", "_reconstruct"): np.ndarray.__reduce__(np.zeros(0))[0],
    ("_codecs", "encode"): codecs.encode,  # Python 2 era pickles store bytes this way
}


class _ArrayUnpickler(pickle.Unpickler):
    """Unpickles arrays of arrays and nothing else: any other global is refused before it is called."""

    def __init__(self, file, source: str):
        super().__init__(file, encoding="latin1")
        self.source = source

    def find_class(self, module: str, name: str):
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise UnsafeFileError(
                f"{self.source}: refused to load: its pickle names {module}.{name}, which is not part of a NumPy array "
                "(a crafted file could run code this way). Re-export the ground truth with depthbins-export-gt."
            ) from None

    def persistent_load(self, pid):
        raise UnsafeFileError(f"{self.source}: refused to load: unexpected persistent id in the pickle")


def read_object_array(npz_path: str | Path, key: str = "data") -> np.ndarray:
    """Read ``key`` of an ``.npz`` holding a NumPy object array without running arbitrary pickles."""
    npz_path = Path(npz_path)
    source = f"{npz_path}[{key}]"
    with zipfile.ZipFile(npz_path) as zf, zf.open(f"{key}.npy") as fp:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fp)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(fp)
        if not dtype.hasobject:
            raise DataError(f"{source}: expected an object array")
        array = _ArrayUnpickler(fp, source).load()
    if not isinstance(array, np.ndarray) or array.shape != tuple(shape):
        raise DataError(f"{source}: the pickle does not hold the {tuple(shape)} array its header announces")
    return array


def _as_maps(data: np.ndarray, source: str) -> list[np.ndarray]:
    if data.dtype == object:
        items = list(data.ravel())
    elif data.ndim == 3:
        items = list(data)
    else:
        raise DataError(f"{source}: expected one depth map per test line, got an array of shape {data.shape}")
    maps = []
    for i, m in enumerate(items):
        if not isinstance(m, np.ndarray) or m.ndim != 2 or m.dtype.kind not in "fiu":
            what = f"{type(m).__name__} {getattr(m, 'shape', '')} {getattr(m, 'dtype', '')}".strip()
            raise DataError(f"{source}: entry {i} is not a 2-D numeric depth map ({what})")
        maps.append(m.astype(np.float32, copy=False))
    return maps


def load_gt_depths(path: str | Path) -> list[np.ndarray]:
    """The maps of a ``gt_depths.npz`` (either layout), one ``(H, W)`` float32 array per test line.

    Raises:
        DataError: missing or malformed file; UnsafeFileError: a pickle with anything but arrays.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: ground truth is missing; create it with depthbins-export-gt")
    try:
        with np.load(path, allow_pickle=False) as f:
            keys = list(f.keys())
            if "shapes" in keys and "depths" in keys:
                shapes, depths = f["shapes"], f["depths"]
                if shapes.ndim != 2 or shapes.shape[1] != 2 or int(np.prod(shapes, axis=1).sum()) != depths.size:
                    raise DataError(f"{path}: 'shapes' {shapes.shape} does not describe the {depths.size} values of 'depths'")
                ends = np.cumsum(np.prod(shapes, axis=1))
                return [d.reshape(int(h), int(w)) for d, (h, w) in zip(np.split(depths.astype(np.float32, copy=False), ends[:-1]), shapes)]
            if "data" not in keys:
                raise DataError(f"{path}: expected key 'data' (Monodepth2) or 'shapes'/'depths' (depthbins), found {keys}")
            try:
                data = f["data"]
            except ValueError:  # an object array: only the restricted reader may open it
                data = read_object_array(path, "data")
    except (zipfile.BadZipFile, OSError, EOFError) as err:
        raise DataError(f"{path}: cannot read the ground truth ({err})") from None
    return _as_maps(data, f"{path}[data]")
