"""``torch.compile`` for the objective's arithmetic (``loss.compile=true``), with a way out.

The photometric error (SSIM + L1) and the sampling grid (back-projection, projection, the grid's
sanitising) are chains of elementwise passes over full-resolution tensors, forward and backward;
inductor fuses each chain into a few loops. :func:`compiled` gives the compiled form of such a
function, once per process; the first call of each input shape compiles (tens of seconds on a CPU,
cached on disk by torch afterwards). Where compiling fails — no C++ compiler for inductor's CPU
code, an unsupported platform — the function runs eagerly, with one warning naming why.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable

import torch

log = logging.getLogger("depthbins")


class CompiledOrEager:
    """``torch.compile(fn)``, falling back to ``fn`` for good after the first compiler failure."""

    def __init__(self, fn: Callable):
        self.fn = fn
        self.compiled: Callable | None = torch.compile(fn, dynamic=False)

    def __call__(self, *args):
        if self.compiled is not None:
            try:
                return self.compiled(*args)
            except Exception as err:  # noqa: BLE001 - any compiler failure; a real input error re-raises below
                log.warning("loss.compile: torch.compile of %s failed (%s: %s); it runs uncompiled", self.fn.__name__, type(err).__name__,
                            str(err).strip().splitlines()[0][:300] if str(err).strip() else "")
                self.compiled = None
        return self.fn(*args)


@functools.cache
def compiled(fn: Callable) -> CompiledOrEager:
    """The compiled form of ``fn`` (one per function and process)."""
    return CompiledOrEager(fn)
