"""Pre-emption: SIGTERM, SIGINT, SIGUSR1 and SIGUSR2 end a run with a checkpoint, never with lost
work; in a submitit job, its SIGUSR2 saves and requeues the run (:mod:`depthbins.app.launchers`).

Schedulers stop jobs with a signal: SLURM and cloud preemption send SIGTERM (SLURM's
``--signal=USR1@90`` sends SIGUSR1 first), a terminal sends SIGINT (Ctrl-C). On any of them
depthbins

1. records the signal (the handler does nothing else: a signal can arrive in the middle of a CUDA
   call or a checkpoint write);
2. at the next step boundary — the end of the current training step, or of the current validation
   when the signal comes during one (a validation stopped half-way would lose its metrics: a
   resumed run does not repeat it), or of the current test batch — saves the full state to
   ``last.ckpt`` (:class:`~depthbins.lightning.checkpointing.LastCheckpoint`);
3. raises :class:`Preempted`, which records ``status: "interrupted"`` in ``status.json`` and exits
   with ``128 + signal`` (143 for SIGTERM, 130 for SIGINT, 138 for SIGUSR1, 140 for SIGUSR2), the status shells
   and schedulers expect from a process that a signal ended.

``resume=<run dir>`` then continues exactly where it stopped. A second Ctrl-C aborts at once without a
checkpoint. Under DDP the ranks agree at every step boundary (one tiny all-reduce), so all of them
save and stop together whichever received the signal.

:func:`install` is called by the training job before anything heavy starts, so a signal during
set-up (dataset checks, model building) ends the job cleanly too; the callback installs the handlers
again at ``on_train_start``, after Lightning has put its own in place (Lightning's SIGTERM handling
would otherwise stop only at the end of the epoch and exit with status 0).
"""

from __future__ import annotations

import logging
import signal
import threading

import lightning as L

log = logging.getLogger("depthbins")

#: Signals that save and stop a run; SIGUSR2 is submitit's warning in a submitit job (it requeues the
#: job, :func:`requeue_signal`) and a stop like SIGTERM anywhere else.
SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGUSR1", "SIGUSR2") if hasattr(signal, name))


def requeue_signal() -> int | None:
    """The signal by which submitit warns of a time limit or pre-emption (``SIGUSR2``, or what
    ``SUBMITIT_PREEMPT_SIGNAL`` names) when this process is a submitit job, else ``None``."""
    import os

    if not os.environ.get("SUBMITIT_EXECUTOR"):
        return None
    name = os.environ.get("SUBMITIT_PREEMPT_SIGNAL", "USR2")
    return getattr(signal, name if name.startswith("SIG") else f"SIG{name}", None)


class Preempted(SystemExit):
    """The run was stopped by a signal (after saving a checkpoint when it could). Its exit status is
    ``128 + signum``. ``requeue``: submitit's handler of that signal, which the job calls once its
    records are written (it resubmits the job and exits)."""

    def __init__(self, signum: int, checkpoint: str | None = None, step: int | None = None, requeue=None):
        super().__init__(128 + int(signum))
        self.signum = int(signum)
        self.checkpoint = checkpoint
        self.step = step
        self.requeue = requeue

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name

    def __str__(self) -> str:
        where = f"; the full state at step {self.step} is in {self.checkpoint}" if self.checkpoint else "; no checkpoint was written"
        return f"stopped by {self.signal_name}{where}"


class SignalFlag:
    """The handler's only job: remember the first signal (a second SIGINT aborts at once)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        #: submitit's handler of its requeue signal (kept when ours replaces it)
        self.submitit_handler = None

    def __call__(self, signum, frame) -> None:
        if self.signum is not None and signum == getattr(signal, "SIGINT", None):
            raise KeyboardInterrupt
        if self.signum is None:
            self.signum = signum
            hint = " (Ctrl-C again aborts without saving)" if signum == getattr(signal, "SIGINT", None) else ""
            log.warning("received %s: saving a checkpoint at the end of this step, then stopping%s", signal.Signals(signum).name, hint)

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signal handlers can only be set from the main thread
        requeue = requeue_signal()
        if requeue is not None:  # submitit's handler, kept before ours replaces it
            previous = signal.getsignal(requeue)
            if previous is not self and callable(previous):
                self.submitit_handler = previous
        for s in {*SIGNALS, *([requeue] if requeue is not None else [])}:
            signal.signal(s, self)


#: The process's flag (shared by :func:`install`, the callback and the job's status record).
FLAG = SignalFlag()


def install() -> SignalFlag:
    FLAG.signum = None
    FLAG.install()
    return FLAG


class Preemption(L.Callback):
    """Checks :data:`FLAG` at every step boundary; saves and raises :class:`Preempted`."""

    def __init__(self, flag: SignalFlag | None = None):
        self.flag = flag or FLAG

    def _requested(self, trainer: L.Trainer) -> bool:
        wanted = self.flag.signum is not None
        if trainer.world_size > 1:
            wanted = trainer.strategy.reduce_boolean_decision(wanted, all=False)
        return bool(wanted)

    def _stop(self, trainer: L.Trainer, save: bool) -> None:
        from depthbins.lightning.checkpointing import LastCheckpoint

        signum = self.flag.signum if self.flag.signum is not None else signal.SIGTERM
        path = None
        if save:
            owner = next((c for c in trainer.callbacks if isinstance(c, LastCheckpoint)), None)
            if owner is not None:
                path = str(owner.save(trainer))
        requeue = self.flag.submitit_handler if signum == requeue_signal() else None
        raise Preempted(signum, path, trainer.global_step, requeue=requeue)

    def on_train_start(self, trainer, pl_module) -> None:
        self.flag.install()  # over Lightning's own SIGTERM handler (see the module docstring)
        # a requeue warning leaves signal_delay_s: train to the next step boundary first, so that
        # every attempt makes progress even when the warning came during set-up
        if self._requested(trainer) and self.flag.signum != requeue_signal():
            self._stop(trainer, save=False)  # nothing new to save yet

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self._requested(trainer):
            self._stop(trainer, save=True)

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        # inside fit, a validation runs to its end (below): stopped half-way, its metrics would be
        # lost, since a resumed run does not repeat a validation it finds under way
        if trainer.state.fn != "fit" and not trainer.sanity_checking and self._requested(trainer):
            self._stop(trainer, save=False)

    def on_validation_end(self, trainer, pl_module) -> None:
        # after the validation's metrics reached the loggers and the callback metrics
        if trainer.state.fn == "fit" and not trainer.sanity_checking and self._requested(trainer):
            self._stop(trainer, save=True)

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        if self._requested(trainer):
            self._stop(trainer, save=False)
