"""The entry points' allocator settings (``depthbins.app.perf``): with them a large tensor comes from
glibc's heap and, once the heap has warmed up, its memory is reused; without them glibc maps every
one and unmaps it on free."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux") or not hasattr(ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6"), "mallinfo2"),
                                reason="glibc >= 2.33 (mallinfo2) on Linux")

ROUNDS, SETTLED = 48, 16  # the last SETTLED rounds are checked; warm-up took at most 8 in 32 runs here

# allocates a 64 MiB tensor (over glibc's largest mmap threshold, 32 MiB) ROUNDS times, each freed
# before the next, as a training step does; prints whether the settings are in effect, the bytes
# glibc held in mmapped blocks while the last one lived, and the minor page faults of each round.
# A freed block does not take its successor at once: torch asks posix_memalign for 64-byte
# alignment, glibc asks for a little more than the block, and a small allocation that lands just
# past the block keeps the hole from merging; here the heap held up to 8 blocks before reuse set in.
_PROBE = textwrap.dedent(f"""
    import ctypes, ctypes.util, resource
    from depthbins.app.perf import tune_allocator
    applied = tune_allocator()
    import torch

    class Info(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    libc.mallinfo2.restype = Info
    faults = []
    for _ in range({ROUNDS}):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        x = torch.ones(2**24)  # 64 MiB
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
        mapped = libc.mallinfo2().hblkhd
        del x
    print(applied, mapped, *faults)
""")


def _probe(**env) -> tuple[bool, int, list[int]]:
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=300, env={**os.environ, **env})
    assert out.returncode == 0, out.stderr[-2000:]
    applied, mapped, *faults = out.stdout.split()
    assert len(faults) == ROUNDS, out.stdout
    return applied == "True", int(mapped), [int(f) for f in faults]


def test_a_tensor_over_the_mmap_threshold_comes_from_the_heap_and_its_pages_are_reused_once_warm():
    applied, mapped, faults = _probe()
    assert applied and mapped < 2**24
    assert faults[0] > 8000  # the first one is fresh pages: 64 MiB is 16384 faults of 4 KiB
    assert sum(faults[-SETTLED:]) < 1000, faults  # the last rounds reuse the heap's pages


def test_without_the_settings_glibc_maps_the_tensor_and_every_successor_faults_its_pages_in_again():
    applied, mapped, faults = _probe(DEPTHBINS_TUNE_MALLOC="0")
    assert not applied and mapped >= 2**26
    assert min(faults[-SETTLED:]) > 8000, faults
