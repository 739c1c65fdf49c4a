"""Files read and written safely: loads that never run code, writes that are atomic, and a full
disk reported as a full disk.

- :func:`load_torch_file` reads checkpoints and weight files with ``torch.load(weights_only=True)``:
  tensors, containers and plain values only. A file that carries any other pickled object (whose
  ``__reduce__`` could run a shell command on load) is refused with :class:`UnsafeFileError`
  naming the file and the object; it never executes.
- :func:`atomic_write_text` / :func:`atomic_write_bytes` write a temporary file in the same folder,
  flush it to disk and ``os.replace`` it over the target, so a reader sees the old or the new
  contents, never half a file, and a failed write (full disk, killed process) leaves the old file.
- :func:`check_writable_folder` refuses an output folder that cannot take a file before the work
  that would fill it starts.
- :func:`describe_write_failure` turns a failed write into a message that says how much space was
  left where, instead of ``[enforce fail at inline_container.cc:672]``.
"""

from __future__ import annotations

import contextlib

import errno
import os
import pickle
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable

from depthbins.errors import DataError


class UnsafeFileError(DataError):
    """A file holds pickled objects that could run code when loaded; it was not loaded."""


class WriteError(OSError):
    """A result could not be written (the message says where and why: full disk, permissions…)."""

    def __str__(self) -> str:
        return str(self.strerror)


def load_torch_file(path: str | Path, what: str = "checkpoint", map_location: Any = "cpu", mmap: bool = False) -> Any:
    """``torch.load(path, weights_only=True)`` with errors that name the file.

    Raises:
        DataError: the file is missing, truncated or not a torch file.
        UnsafeFileError: it holds pickled objects other than tensors and plain values.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: {what} does not exist")
    try:
        return torch.load(path, map_location=map_location, weights_only=True, mmap=mmap)
    except pickle.UnpicklingError as err:
        detail = _unsafe_detail(str(err))
        if not detail:  # the weights-only unpickler also fails this way on damaged data
            raise DataError(f"{path}: cannot read the {what} ({_first_line(err)}); the file is damaged or not a torch file") from None
        raise UnsafeFileError(
            f"{path}: refused to load this {what}: it holds pickled Python objects other than tensors and plain "
            f"values{detail}, and loading them could run arbitrary code. depthbins' own files never need that; "
            "load only files you trust, and re-save them as plain state dicts."
        ) from None
    except Exception as err:  # zip, EOF, KeyError from a cut pickle…
        raise DataError(f"{path}: cannot read the {what} ({type(err).__name__}: {_first_line(err)}); "
                        "the file is truncated, still being written, or not a torch file") from None


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[-1][:200] if text else type(err).__name__


def _unsafe_detail(message: str) -> str:
    """The offending global from torch's weights-only error, e.g. `` (posix.system)``."""
    import re

    match = re.search(r"GLOBAL ([\w.]+)", message) or re.search(r"(Unsupported (?:global|class)[^\n.]*)", message)
    return f" ({match.group(1)})" if match else ""


def atomic_write_bytes(path: str | Path, data: bytes, verify: Callable[[Path], None] | None = None) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename).

    ``verify(temporary path)``, when given, runs on the complete temporary file before the rename;
    whatever it raises leaves ``path`` as it was (absent, or the earlier file) and no temporary behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's 0600 would make results private
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if verify is not None:
            verify(Path(tmp))
        os.replace(tmp, path)
    except BaseException as err:
        with _suppress():
            os.unlink(tmp)
        if isinstance(err, OSError):
            raise WriteError(err.errno, describe_write_failure(path, err)) from None
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_writable_folder(folder: str | Path, what: str) -> None:
    """Refuse, before any work, a folder that cannot take a new file (created if missing).

    Raises:
        WriteError: naming ``what`` and the folder (permission, read-only filesystem, not a folder).
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".depthbins-probe.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise WriteError(err.errno, describe_write_failure(folder / what, err)) from None


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


class _suppress:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return exc[0] is not None and issubclass(exc[0], OSError)


def free_bytes(folder: str | Path) -> int | None:
    """Free bytes on the filesystem holding ``folder`` (its nearest existing parent), or ``None``."""
    folder = Path(folder)
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def describe_write_failure(path: str | Path, err: BaseException, needed: int | None = None) -> str:
    """What went wrong writing ``path``, in words: no space left (with the free space), no
    permission, a read-only filesystem, or the original error."""
    path = Path(path)
    code = getattr(err, "errno", None)
    free = free_bytes(path.parent)
    text = str(err).splitlines()[0][:200] if str(err) else type(err).__name__
    if code in (errno.EACCES, errno.EPERM):
        return f"cannot write {path}: permission denied (is {path.parent} writable?)"
    if code == errno.EROFS:
        return f"cannot write {path}: {path.parent} is on a read-only filesystem"
    low_space = free is not None and (free < (needed or 0) or free < 64 * 2**20)
    if code in (errno.ENOSPC, errno.EDQUOT) or low_space or "No space left" in str(err):
        need = f"; it needs about {needed / 2**20:.0f} MB" if needed else ""
        have = f"{free / 2**20:.0f} MB free" if free is not None else "no free space"
        return f"no space left on the device for {path} ({have} on {_mount_of(path.parent)}{need}): free some space or write elsewhere (paths.log_dir=…)"
    return f"could not write {path}: {text}"


def _mount_of(folder: Path) -> str:
    folder = folder.resolve() if folder.exists() else folder
    while not os.path.ismount(folder) and folder != folder.parent:
        folder = folder.parent
    return str(folder)


@contextlib.contextmanager
def exclusive_lock(path: str | Path):
    """Hold an exclusive advisory lock on ``path`` (created, with its folder) for the block: processes
    that take the same lock run the block one at a time. POSIX ``flock``; elsewhere no lock."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
