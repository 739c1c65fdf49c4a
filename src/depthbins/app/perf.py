"""Process-level speed settings the entry points apply before any tensor exists.

**The allocator (glibc, Linux).** A training step allocates and frees hundreds of tensors of
1–300 MB. glibc returns every block above its mmap threshold to the kernel when it is freed, and
trims the heap's top eagerly, so the next step's tensors of the same size come back as fresh pages,
each one a page fault on first touch, a measurable part of a CPU training step (``bench/README.md``).
:func:`tune_allocator` serves every block from the heap (no mmap: glibc's threshold cannot be raised
above 32 MiB, and a 128-bin volume of one 640×192 image is 63 MB) and raises the trim threshold to
1 GiB, so freed memory is kept for reuse. The resident set stays at its peak between steps instead
of shrinking, and the heap's fragmentation adds to that peak (``bench/README.md`` measures both).
Reuse is not immediate: torch asks ``posix_memalign`` for 64-byte alignment, glibc then looks for a
block slightly larger than the one just freed, and a small allocation that lands past the freed block
keeps it from merging, so a loop of one 64 MiB tensor grew the heap by up to 8 such blocks before its
pages were reused (``tests/app/test_perf.py``). A training step's many sizes fill those holes sooner.
``DEPTHBINS_TUNE_MALLOC=0`` turns it off. Elsewhere (macOS, musl, Windows) it does nothing.

Transparent huge pages are left to the user: neither torch's ``THP_MEM_ALLOC_ENABLE=1`` nor
glibc's ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1`` changed the training step measurably here
(``bench/README.md``). Either can be set in the environment before Python starts.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**30

_applied: bool | None = None


def tune_allocator() -> bool:
    """Apply the glibc settings once per process; True if they are in effect."""
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if os.environ.get("DEPTHBINS_TUNE_MALLOC", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    _applied = bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _applied
