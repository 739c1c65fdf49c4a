"""Checkpoints a long run can trust: written atomically, never non-finite, one owner of ``last.ckpt``.

- :class:`AtomicCheckpointIO` (a Lightning ``CheckpointIO`` plugin) writes a temporary file in the
  same folder and ``os.replace``-s it, so a run killed while saving (SIGKILL, pre-emption, full disk)
  leaves the previous checkpoint intact instead of a truncated file named like a good one. It refuses
  to write a checkpoint whose weights or optimiser state hold NaN/Inf (the previous good file
  stays), and reports a full disk as one.
- :class:`LastCheckpoint` is the only writer of ``checkpoints/last.ckpt``: the full state (weights,
  optimiser, schedulers, loops, DataModule position) every ``every_n_train_steps`` steps, at the
  end of every epoch, at the end of training and when :mod:`~depthbins.lightning.preemption` asks.
  So ``last.ckpt`` is always the newest state, and no ``last-v1.ckpt`` ever appears. (The step and
  epoch ``ModelCheckpoint`` callbacks keep ``save_last: false``.) Before the first step it checks
  that the checkpoints' disk has room for one (:func:`check_room`).
"""

from __future__ import annotations

import errno
import logging
import os
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Checkpoint
from lightning.pytorch.plugins.io import TorchCheckpointIO

from depthbins.files import WriteError, describe_write_failure, free_bytes

LAST = "last.ckpt"
log = logging.getLogger("depthbins")


class NonFiniteCheckpoint(RuntimeError):
    """A checkpoint would hold NaN/Inf values; it was not written."""


def _tensors(obj, prefix: str = ""):
    if isinstance(obj, torch.Tensor):
        yield prefix, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _tensors(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _tensors(v, f"{prefix}[{i}]")


def non_finite_entries(checkpoint: dict) -> tuple[list[str], int]:
    """Names of the floating-point tensors of the weights and optimiser states that hold NaN/Inf,
    and how many such tensors were checked."""
    bad, count = [], 0
    for section in ("state_dict", "optimizer_states"):
        for name, t in _tensors(checkpoint.get(section, {}), section):
            if t.is_floating_point():
                count += 1
                if not bool(torch.isfinite(t).all()):
                    bad.append(name)
    return bad, count


def checkpoint_bytes(checkpoint: dict) -> int:
    return sum(t.numel() * t.element_size() for _, t in _tensors(checkpoint))


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Delete the ``.<name>.tmp-<pid>`` files that a save killed mid-write (SIGKILL, a dead node) left
    in ``folder``. The run holds its directory's lock (:mod:`depthbins.app.rundir`), so a temporary
    of any other pid belongs to a dead writer. Returns what was removed."""
    removed = []
    for tmp in Path(folder).glob(".*.tmp-*"):
        pid = tmp.name.rpartition(".tmp-")[2]
        if pid.isdigit() and int(pid) != os.getpid() and tmp.is_file():
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:
                pass
    return removed


#: How many full checkpoints a run holds at once with the shipped callbacks (``last.ckpt``, the
#: 3 newest ``step_*.ckpt``), under which :func:`check_room` warns.
KEPT = 4


def state_bytes(module: torch.nn.Module, moments: int = 2) -> int:
    """About the bytes of a full checkpoint of ``module`` trained by an optimiser holding ``moments``
    tensors per parameter (Adam's two), before any step has made that state."""
    params = sum(p.numel() * p.element_size() for p in module.parameters())
    return params * (1 + moments) + sum(b.numel() * b.element_size() for b in module.buffers())


def check_room(folder: Path, needed: int) -> None:
    """Refuse to start a run whose first checkpoint cannot fit in ``folder``'s disk (it would fail
    there after minutes or hours of training), and warn when fewer than :data:`KEPT` fit."""
    free = free_bytes(folder)
    if free is None:
        return
    if free < needed:
        raise WriteError(errno.ENOSPC, f"no room for a checkpoint in {folder}: one is about {needed / 2**20:.0f} MB, and "
                         f"{free / 2**20:.0f} MB is free there; free some space or write elsewhere (paths.log_dir=…)")
    if free < KEPT * needed:
        log.warning("%s has room for %d checkpoint(s) of about %.0f MB; the run keeps up to %d: it may stop at a full disk",
                    folder, free // needed, needed / 2**20, KEPT)


class AtomicCheckpointIO(TorchCheckpointIO):
    """See the module docstring. The first save into a folder also clears the temporaries a killed
    save left there (:func:`remove_stale_temporaries`)."""

    def __init__(self) -> None:
        super().__init__()
        self._swept: set[Path] = set()

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options: Any | None = None) -> None:
        path = Path(path)
        if path.parent not in self._swept and path.parent.is_dir():
            self._swept.add(path.parent)
            for stale in remove_stale_temporaries(path.parent):
                log.warning("removed %s, a partial checkpoint that a killed save left behind", stale)
        bad, count = non_finite_entries(checkpoint)
        if bad:
            step = checkpoint.get("global_step", "?")
            raise NonFiniteCheckpoint(
                f"refused to write {path} at step {step}: {len(bad)} of {count} tensors hold NaN/Inf (first: {bad[0]}); "
                "the previous checkpoints are kept. The run diverged: lower model.optimizer.lr, or see guard.nonfinite"
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:
            with open(tmp, "wb") as f:  # through a Python file, so a full disk raises ENOSPC (not "enforce fail")
                torch.save(checkpoint, f)
            os.replace(tmp, path)
        except (OSError, RuntimeError) as err:
            raise WriteError(getattr(err, "errno", None) or 0, describe_write_failure(path, err, checkpoint_bytes(checkpoint))) from None
        finally:
            if tmp.exists():
                tmp.unlink()


class LastCheckpoint(Checkpoint):
    """Owner of ``<dirpath>/last.ckpt`` (full state); see the module docstring.

    Args:
        dirpath: the run's ``checkpoints/`` folder.
        every_n_train_steps: also save every n optimiser steps (0: only at epoch and training end).
    """

    def __init__(self, dirpath: str, every_n_train_steps: int = 500):
        self.dirpath = Path(dirpath)
        self.every_n_train_steps = int(every_n_train_steps or 0)
        self.last_saved_step: int | None = None

    @property
    def path(self) -> Path:
        return self.dirpath / LAST

    @property
    def state_key(self) -> str:
        return "LastCheckpoint"

    def save(self, trainer: L.Trainer) -> Path:
        """Write the full state now (all ranks must call it; rank 0 writes)."""
        previous, self.last_saved_step = self.last_saved_step, trainer.global_step  # the saved state records itself
        try:
            trainer.save_checkpoint(self.path, weights_only=False)
        except BaseException:
            self.last_saved_step = previous
            raise
        return self.path

    @staticmethod
    def epoch_complete(trainer: L.Trainer) -> bool:
        """Whether the current epoch ran all its batches (not cut short by ``max_steps`` or a stop)."""
        loop = trainer.fit_loop.epoch_loop
        reached = getattr(loop, "_num_ready_batches_reached", None)
        return bool(reached()) if callable(reached) else bool(loop.batch_progress.is_last_batch)

    def on_fit_start(self, trainer, pl_module) -> None:
        check_room(self.dirpath, state_bytes(pl_module))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.epoch_complete(trainer):
            return  # the epoch's last batch: on_train_epoch_end saves the epoch-end state
        n = self.every_n_train_steps
        periodic = n and trainer.global_step % n == 0
        final = 0 < trainer.max_steps <= trainer.global_step or trainer.should_stop
        if (periodic or final) and trainer.global_step != self.last_saved_step:
            # a run cut short mid-epoch is saved here, in the mid-epoch state it resumes exactly from
            # (Lightning still calls on_train_epoch_end for the cut epoch, whose state would resume
            # at the *next* epoch and skip the rest of this one)
            self.save(trainer)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        if self.epoch_complete(trainer):
            self.save(trainer)

    def on_train_end(self, trainer, pl_module) -> None:
        if trainer.global_step != self.last_saved_step:
            self.save(trainer)

    def state_dict(self) -> dict:
        return {"last_saved_step": self.last_saved_step}

    def load_state_dict(self, state_dict: dict) -> None:
        self.last_saved_step = state_dict.get("last_saved_step")
