"""The non-finite guard: a NaN or Inf in the loss, the gradients or the warping grid stops the run
with an error that names the step and the term — or skips the step (``guard.nonfinite=skip``).

Where it looks, and what it costs:

- the objective replaces non-finite values of the warping grid before ``grid_sample`` (whose CPU
  backward segfaults on a NaN grid) and flags them in its terms (``grid_nonfinite/<scale>``), without
  a host synchronisation;
- :meth:`NonFiniteGuard.check_loss` reads the loss and those flags once per step (one
  synchronisation, which the progress bar's loss display costs anyway) *before* the backward pass;
- :meth:`NonFiniteGuard.check_gradients` reads one norm per parameter tensor after the backward
  pass, before the optimiser step.

``stop`` (default) raises :class:`NonFiniteError` before the bad step changes the weights. ``skip``
drops the step (no backward, or no optimiser update) and counts it; ``max_consecutive_skips`` in a
row, or weights that are themselves non-finite (nothing left to save the run), stop it anyway.
``off`` checks nothing. Under DDP the ranks decide together. Checkpoints are also checked when
written (:class:`~depthbins.lightning.checkpointing.AtomicCheckpointIO`), so a non-finite state
never replaces a finite one on disk.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import torch
from torch import Tensor

log = logging.getLogger("depthbins")

MODES = ("stop", "skip", "off")


class NonFiniteError(FloatingPointError):
    """A non-finite loss, gradient or warping grid (the message names the step and the term)."""


def first_non_finite(named: Mapping[str, Tensor] | list[tuple[str, Tensor]]) -> list[str]:
    items = named.items() if isinstance(named, Mapping) else named
    return [name for name, t in items if t is not None and t.is_floating_point() and not bool(torch.isfinite(t).all())]


class NonFiniteGuard:
    """Stops (or skips) a training step whose loss, gradients or warping grids are not finite.

    Args:
        nonfinite: ``"stop"`` | ``"skip"`` | ``"off"`` (see the module docstring).
        max_consecutive_skips: in ``skip`` mode, stop after this many skipped steps in a row.
    """

    def __init__(self, nonfinite: str = "stop", max_consecutive_skips: int = 25):
        if nonfinite not in MODES:
            raise ValueError(f"guard.nonfinite must be one of {MODES}, got {nonfinite!r}")
        self.mode = nonfinite
        self.max_consecutive_skips = int(max_consecutive_skips)
        self.skipped = 0
        self.consecutive = 0

    @property
    def active(self) -> bool:
        return self.mode != "off"

    # ----------------------------------------------------------------------------- decisions
    def _decide(self, ok: bool, step: int, what: str, parameters) -> bool:
        """True: go on with the step. False: skip it. Raises in ``stop`` mode (or when skipping
        cannot help)."""
        if ok:
            self.consecutive = 0
            return True
        bad_weights = first_non_finite([(n, p.detach()) for n, p in parameters])
        weights = f"; the weights themselves are non-finite ({len(bad_weights)} tensors, first {bad_weights[0]})" if bad_weights else ""
        message = f"step {step}: {what}{weights}"
        if self.mode == "stop" or bad_weights:
            advice = "lower model.optimizer.lr" + ("" if bad_weights else ", or set guard.nonfinite=skip to drop such steps")
            raise NonFiniteError(f"{message}. The run was stopped before this step changed the weights; {advice}")
        self.skipped += 1
        self.consecutive += 1
        if self.consecutive > self.max_consecutive_skips:
            raise NonFiniteError(f"{message}. {self.consecutive} steps in a row were non-finite and skipped "
                                 f"(guard.max_consecutive_skips={self.max_consecutive_skips}); stopping")
        log.warning("%s: step skipped (guard.nonfinite=skip; %d skipped so far)", message, self.skipped)
        return False

    def check_loss(self, loss: Tensor, terms: Mapping[str, Tensor], step: int, parameters, agree=None) -> bool:
        """Before the backward pass: is the loss finite and was every warping grid finite?"""
        if not self.active:
            return True
        flags = [v for k, v in terms.items() if k.startswith("grid_nonfinite/")]
        bad = (~torch.isfinite(loss.detach())).float().reshape(1)
        if flags:
            bad = torch.cat([bad, torch.stack([f.float() for f in flags])])
        ok = not bool(bad.any())
        if agree is not None:
            ok = agree(ok)
        if ok:
            return self._decide(True, step, "", parameters)
        grids = [k.split("/", 1)[1] for k, v in terms.items() if k.startswith("grid_nonfinite/") and bool(v)]
        values = ", ".join(f"{k}={float(v):.4g}" for k, v in terms.items() if not k.startswith(("grid_nonfinite/", "automask_valid/")) and not bool(torch.isfinite(v)))
        parts = [f"the loss is {float(loss):.4g}" if not bool(torch.isfinite(loss)) else "the loss is finite"]
        if values:
            parts.append(f"non-finite terms: {values}")
        if grids:
            parts.append(f"the warping grid was non-finite at scale(s) {', '.join(grids)} (depth or pose diverged; the grid was sanitised before grid_sample)")
        if agree is not None and not parts[1:] and bool(torch.isfinite(loss)):
            parts.append("another rank saw a non-finite value")
        return self._decide(False, step, "; ".join(parts), parameters)

    def check_gradients(self, named_parameters, step: int, agree=None) -> bool:
        """After the backward pass: are all gradients finite? (``False``: skip the update.)"""
        if not self.active:
            return True
        named = [(n, p) for n, p in named_parameters if p.grad is not None]
        if not named:
            return True
        norms = torch._foreach_norm([p.grad for _, p in named])
        ok = bool(torch.isfinite(torch.stack(norms)).all())
        if agree is not None:
            ok = agree(ok)
        if ok:
            return True
        bad = [n for (n, _), v in zip(named, norms) if not bool(torch.isfinite(v))]
        what = f"{len(bad)} gradient tensors are non-finite (first: {bad[0]})" if bad else "another rank's gradients are non-finite"
        return self._decide(False, step, what, named)
