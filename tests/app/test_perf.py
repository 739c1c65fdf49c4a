"""The entry points' allocator settings (``depthbins.app.perf``): with them a large tensor comes from
glibc's heap and its memory is reused; without them glibc maps it and unmaps it on free."""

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

# allocates a 64 MiB tensor (over glibc's largest mmap threshold, 32 MiB) and prints the bytes
# glibc holds in mmapped blocks while it lives, then the minor page faults of using a second one
# after the first was freed
_PROBE = textwrap.dedent("""
    import ctypes, ctypes.util, resource, sys
    from depthbins.app.perf import tune_allocator
    applied = tune_allocator()
    import torch

    class Info(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    libc.mallinfo2.restype = Info
    x = torch.ones(2**24)  # 64 MiB
    mapped = libc.mallinfo2().hblkhd
    del x
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    y = torch.ones(2**24)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    print(applied, mapped, faults)
""")


def _probe(**env) -> tuple[bool, int, int]:
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=300, env={**os.environ, **env})
    assert out.returncode == 0, out.stderr[-2000:]
    applied, mapped, faults = out.stdout.split()
    return applied == "True", int(mapped), int(faults)


def test_a_tensor_over_the_mmap_threshold_comes_from_the_heap_and_its_pages_are_reused():
    applied, mapped, faults = _probe()
    assert applied and mapped < 2**24
    assert faults < 1000  # 64 MiB of fresh pages would be 16384 faults of 4 KiB


def test_without_the_settings_glibc_maps_the_tensor_and_its_successor_faults_its_pages_in_again():
    applied, mapped, faults = _probe(DEPTHBINS_TUNE_MALLOC="0")
    assert not applied and mapped >= 2**26
    assert faults > 8000
