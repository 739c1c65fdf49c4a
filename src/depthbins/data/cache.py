"""An on-disk cache of resized image pyramids (``data.cache_dir``), so that epochs after the first
skip JPEG decoding and resizing.

One ``.npy`` file per (image, flip, sizes, resampler), holding the pyramid's scales flattened and
concatenated (uint8; about 210 KB for 416×128 and four scales). The key also holds the image's
absolute path, byte size and modification time, so an image that changes is decoded again. The
cache only ever writes inside ``cache_dir``, never into the dataset. Files are written to a
temporary name and renamed, so concurrent loader workers never read half a file. A file that
cannot be read back (wrong length, not an array) counts as a miss and is rewritten. A failed write
(disk full, read-only folder) warns once and turns writing off for that process.

The cached pyramid is the one :func:`~depthbins.data.resample.load_pyramid` returns, bit for bit.
Flipped and unflipped images are separate entries, because the exact resampler flips before
resizing, as Monodepth2 does.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from depthbins.data.resample import load_pyramid

Pyramid = list[np.ndarray]


class PyramidCache:
    """An on-disk cache of resized image pyramids (``data.cache_dir``), keyed by the source file's identity.

    Args:
        cache_dir: folder for the cache (created on first write).
    """

    def __init__(self, cache_dir: str | Path):
        self.dir = Path(cache_dir)
        self._writable = True

    def key(self, path: str | Path, sizes: Sequence[tuple[int, int]], resampler: str, flip: bool) -> str:
        path = Path(path).resolve()
        st = path.stat()
        text = f"{path}|{st.st_size}|{st.st_mtime_ns}|{resampler}|{int(flip)}|{[tuple(map(int, s)) for s in sizes]}"
        return hashlib.sha1(text.encode()).hexdigest()

    def file(self, key: str) -> Path:
        return self.dir / key[:2] / f"{key}.npy"

    def get(self, path: str | Path, sizes: Sequence[tuple[int, int]], resampler: str, flip: bool, compute: Callable[[], Pyramid]) -> Pyramid:
        """The cached pyramid of ``path``, or ``compute()``'s, which is then stored."""
        file = self.file(self.key(path, sizes, resampler, flip))
        shapes = [(int(h), int(w), 3) for h, w in sizes]
        cached = self._read(file, shapes)
        if cached is not None:
            return cached
        pyramid = compute()
        if [p.shape for p in pyramid] == shapes and all(p.dtype == np.uint8 for p in pyramid):
            self._write(file, pyramid)
        return pyramid

    @staticmethod
    def _read(file: Path, shapes: list[tuple[int, int, int]]) -> Pyramid | None:
        try:
            flat = np.load(file, allow_pickle=False)
        except (OSError, ValueError, EOFError):
            return None  # absent or unreadable: a miss
        counts = [int(np.prod(s)) for s in shapes]
        if flat.dtype != np.uint8 or flat.ndim != 1 or flat.size != sum(counts):
            return None
        out, start = [], 0
        for shape, n in zip(shapes, counts):
            out.append(flat[start : start + n].reshape(shape))
            start += n
        return out

    def _write(self, file: Path, pyramid: Pyramid) -> None:
        if not self._writable:
            return
        tmp = file.with_name(f".{file.stem}.{os.getpid()}.tmp.npy")
        try:
            file.parent.mkdir(parents=True, exist_ok=True)
            np.save(tmp, np.concatenate([p.reshape(-1) for p in pyramid]))
            os.replace(tmp, file)
        except OSError as err:
            self._writable = False
            try:
                tmp.unlink()
            except OSError:
                pass
            warnings.warn(f"data.cache_dir={str(self.dir)!r}: cannot write the image cache ({err}); loading without it", stacklevel=2)


def cached_pyramid(cache: PyramidCache | None, path: str | Path, sizes: Sequence[tuple[int, int]], resampler: str, flip: bool = False, native_shape: tuple[int, int] | None = None) -> Pyramid:
    """:func:`~depthbins.data.resample.load_pyramid` through ``cache`` (``None``: no cache)."""
    compute = lambda: load_pyramid(path, sizes, resampler, flip, native_shape)  # noqa: E731
    return compute() if cache is None else cache.get(path, sizes, resampler, flip, compute)
