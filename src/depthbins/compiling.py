"""``torch.compile`` for the objective's arithmetic (``accel.compile=true``), with a way out.

The photometric error (SSIM + L1) and the sampling grid (back-projection, projection, the grid's
sanitising) are chains of elementwise passes over full-resolution tensors, forward and backward;
inductor fuses each chain into a few loops. :func:`compiled` gives the compiled form of such a
function, once per process; the first call of each input shape compiles (cached on disk by torch
afterwards). Where compiling fails — no C++ compiler for inductor's CPU
code, an unsupported platform — the function runs eagerly, with one warning naming why.

Each function is compiled for static shapes, one graph per input shape (the objective's functions
take one per scale); past torch's default ``recompile_limit`` dynamo would run a new shape eagerly
without failing, so the first compiled function raises the limit to :data:`RECOMPILE_LIMIT` (a
process-wide dynamo setting, never lowered here).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable

import torch

log = logging.getLogger("depthbins")


#: Graphs per compiled function (input shapes) before dynamo would run a new shape eagerly.
RECOMPILE_LIMIT = 64


class CompiledOrEager:
    """``torch.compile(fn)``, falling back to ``fn`` for good after the first compiler failure;
    ``backend``: torch's (inductor unless given; the tests' ``eager`` skips code generation)."""

    def __init__(self, fn: Callable, backend: str = "inductor"):
        self.fn = fn
        config = torch._dynamo.config
        config.recompile_limit = max(config.recompile_limit, RECOMPILE_LIMIT)
        self.compiled: Callable | None = torch.compile(fn, dynamic=False, backend=backend)

    def __call__(self, *args):
        if self.compiled is not None:
            try:
                return self.compiled(*args)
            except Exception as err:  # noqa: BLE001 - any compiler failure; a real input error re-raises below
                log.warning("accel.compile: torch.compile of %s failed (%s: %s); it runs uncompiled", self.fn.__name__, type(err).__name__,
                            str(err).strip().splitlines()[0][:300] if str(err).strip() else "")
                self.compiled = None
        return self.fn(*args)


@functools.cache
def compiled(fn: Callable) -> CompiledOrEager:
    """The compiled form of ``fn`` (one per function and process)."""
    return CompiledOrEager(fn)
