"""Sweeps on a SLURM cluster (``hydra/launcher=slurm``) or through submitit's local executor
(``hydra/launcher=local``), where a time limit or a pre-emption requeues a job *into its own run*.

What happens at a time limit (one requeue mechanism, submitit's):

1. submitit sends the job ``SIGUSR2`` (``SUBMITIT_PREEMPT_SIGNAL`` can name another) ``signal_delay_s``
   before the limit. depthbins records it like SIGTERM (:mod:`depthbins.lightning.preemption`),
   saves the full state at the next step boundary, writes ``status: "requeued"`` with the step,
   and then hands the signal to submitit's own handler, which resubmits the job with the same
   arguments (``max_num_timeout`` times at most) and exits.
2. The requeued job starts in the same job directory. The directory's record (``status.json``: the
   job's submitit/SLURM id and its overrides) says it is the same job, so it resumes from the
   newest intact checkpoint with no flag — as after a ``SIGKILL`` or a node failure that SLURM
   requeues. A different job in that directory is refused, as before.
3. Lightning's own SLURM requeue (``SLURMEnvironment(auto_requeue=True)``, on SIGUSR1) is switched off
   in the training job, so the two never both requeue.

The launchers are Hydra's own submitit launchers (``conf/hydra/launcher/{slurm,local}.yaml``;
the local executor warns 30 s before its limit, which submitit does not let a launcher change). Two things make them requeue
into the same run: the sweep directory's run token is a cached resolver
(:mod:`depthbins.app.rundir`), so a requeued process resolves the directory it was submitted with
(Hydra copies the resolver cache into each job's config; an uncached token gave every requeued
process a new directory, lightning-hydra-template #146); and :func:`check_launch` refuses, in the
submitting process before any job is submitted, a requeue without a time limit and
``trainer=multinode`` under a launcher that is not SLURM's.
"""

from __future__ import annotations

import math

from omegaconf import OmegaConf


def check_launch(config) -> str | None:
    """What would fail only on the cluster (``None``: nothing), checked before any job is submitted."""
    launcher = OmegaConf.select(config, "hydra.launcher", default=None)
    target = str(OmegaConf.select(config, "hydra.launcher._target_", default="") or "")
    if OmegaConf.select(config, "hydra.runtime.choices.trainer", default=None) == "multinode" and not target.endswith("SlurmLauncher"):
        return "trainer=multinode takes its nodes and devices from SLURM: sweep it with hydra/launcher=slurm (this launcher is not SLURM's)"
    if launcher is None or "submitit" not in target:
        return None
    params = OmegaConf.to_container(launcher, resolve=False)
    timeout = params.get("timeout_min")
    requeues = int(params.get("max_num_timeout") or 0)
    if requeues > 0 and (timeout is None or not isinstance(timeout, (int, float)) or not math.isfinite(timeout) or timeout <= 0):
        return (f"hydra.launcher.max_num_timeout={requeues} asks for requeues at the time limit, but hydra.launcher.timeout_min={timeout!r} "
                "sets none: give the job's time limit in minutes")
    if requeues > 0 and target.endswith("SlurmLauncher") and int(params.get("signal_delay_s") or 0) <= 0:
        return ("hydra.launcher.signal_delay_s must be positive when requeues are asked for: it is the warning before the limit "
                "in which the job saves its state")
    return None
