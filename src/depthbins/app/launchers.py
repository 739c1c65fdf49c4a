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

The launchers are Hydra's submitit launchers with three changes (:class:`SubmititSweep`, shipped as
the Hydra plugins ``hydra_plugins.depthbins_launcher.{LocalLauncher,SlurmLauncher}``, which
``conf/hydra/launcher/{local,slurm}.yaml`` name):

- the sweep waits for *every* job before it reports: a job that ends without a result (killed,
  out of requeues) is named with its overrides once all the others have finished, instead of
  ending the sweep at once and leaving them running without it;
- the local executor's controller restarts a requeued job as often as ``max_num_timeout`` allows
  (submitit's own stops after 6 attempts, whatever ``max_num_timeout`` says): its limit is still
  the executor's, with the SIGUSR2 warning ``signal_delay_s`` before it (as on SLURM; submitit's
  local executor has no such key and always warns 30 s before);
- the local executor's jobs share the machine's cores (``OMP_NUM_THREADS`` = cores / jobs, unless
  set): its jobs all run at once, and two torch processes that each take every core run several
  times slower than one.

Two things make them requeue into the same run: the sweep directory's run token is a cached resolver
(:mod:`depthbins.app.rundir`), so a requeued process resolves the directory it was submitted with
(Hydra copies the resolver cache into each job's config; an uncached token gave every requeued
process a new directory, lightning-hydra-template #146); and :func:`check_launch` refuses, in the
submitting process before any job is submitted, a requeue without a time limit and
``trainer=multinode`` under a launcher that is not SLURM's.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

from omegaconf import OmegaConf

log = logging.getLogger("depthbins")

#: The environment variable that tells depthbins' local controller how many attempts a job may have.
ATTEMPTS_ENV = "DEPTHBINS_LOCAL_ATTEMPTS"


def check_launch(config) -> str | None:
    """What would fail only on the cluster (``None``: nothing), checked before any job is submitted."""
    launcher = OmegaConf.select(config, "hydra.launcher", default=None)
    target = str(OmegaConf.select(config, "hydra.launcher._target_", default="") or "")
    if OmegaConf.select(config, "hydra.runtime.choices.trainer", default=None) == "multinode" and not target.endswith("SlurmLauncher"):
        return "trainer=multinode takes its nodes and devices from SLURM: sweep it with hydra/launcher=slurm (this launcher is not SLURM's)"
    if launcher is None or not ("submitit" in target or target.startswith("hydra_plugins.depthbins_launcher.")):
        return None
    params = OmegaConf.to_container(launcher, resolve=False)
    timeout = params.get("timeout_min")
    requeues = int(params.get("max_num_timeout") or 0)
    if requeues > 0 and (timeout is None or not isinstance(timeout, (int, float)) or not math.isfinite(timeout) or timeout <= 0):
        return (f"hydra.launcher.max_num_timeout={requeues} asks for requeues at the time limit, but hydra.launcher.timeout_min={timeout!r} "
                "sets none: give the job's time limit in minutes")
    delay = params.get("signal_delay_s", 30)
    if requeues > 0 and not (isinstance(delay, (int, float)) and 0 < delay < 60 * timeout):
        return (f"hydra.launcher.signal_delay_s={delay!r} must be positive and shorter than the time limit ({60 * timeout:g} s) when "
                "requeues are asked for: it is the warning before the limit in which the job saves its state")
    return None


class SweepIncomplete(RuntimeError):
    """Jobs of a sweep that ended without a result (killed, or out of requeues); raised once every
    job of the sweep has ended."""


def collect_results(jobs: Sequence[Any], job_overrides: Sequence[Sequence[str]], sweep_dir: Path) -> list:
    """Every job's ``JobReturn``, waiting for all of them; :class:`SweepIncomplete` naming each job
    that produced none (after the others finished, so none is left running without the sweep)."""
    from hydra.core.utils import filter_overrides

    results, missing = [], []
    for job, overrides in zip(jobs, job_overrides):
        try:
            results.append(job.results()[0])
        except Exception as err:  # submitit's UncompletedJobError: the process ended without writing its result
            reason = next((line for line in str(err).splitlines() if line.strip()), type(err).__name__)
            missing.append(f"job {job.job_id} ({' '.join(filter_overrides(overrides))}): {reason}")
    if missing:
        raise SweepIncomplete(f"{len(missing)} of {len(jobs)} jobs of the sweep in {sweep_dir} ended without a result (the others "
                              "finished): " + "; ".join(missing) + ". Each job's status.json and train.log say how far it got; "
                              "its .submitit/<job id>/ logs say how it ended. Continue one with resume=<its job folder>.")
    return results


def _start_local_controller(attempts: int, threads: int, warning_s: int | None = None):
    """submitit's ``start_controller`` with depthbins' controller (this module run as a program):
    the same environment, plus the number of attempts, a share of the cores per job and the
    warning's lead (``hydra.launcher.signal_delay_s``, as on SLURM; submitit's local default 30 s)."""

    def start(folder: Path, command: str, tasks_per_node: int = 1, cuda_devices: str = "", timeout_min: float = 5.0,
              signal_delay_s: int = 30, stderr_to_stdout: bool = False, setup: Sequence[str] = ()) -> subprocess.Popen:
        if warning_s is not None:
            signal_delay_s = int(warning_s)
        env = dict(os.environ)
        env.update(SUBMITIT_LOCAL_NTASKS=str(tasks_per_node), SUBMITIT_LOCAL_COMMAND=command, SUBMITIT_LOCAL_TIMEOUT_S=str(int(60 * timeout_min)),
                   SUBMITIT_LOCAL_SIGNAL_DELAY_S=str(int(signal_delay_s)), SUBMITIT_LOCAL_NODEID="0", SUBMITIT_LOCAL_JOB_NUM_NODES="1",
                   SUBMITIT_STDERR_TO_STDOUT="1" if stderr_to_stdout else "", SUBMITIT_EXECUTOR="local", CUDA_VISIBLE_DEVICES=cuda_devices,
                   SUBMITIT_LOCAL_WITH_SHELL="1" if setup else "")
        env[ATTEMPTS_ENV] = str(attempts)
        env.setdefault("OMP_NUM_THREADS", str(threads))
        cmd = [sys.executable, "-m", "depthbins.app.launchers", str(folder)]
        if setup:
            return subprocess.Popen(" && ".join([*setup, shlex.join(cmd)]), shell=True, env=env)
        return subprocess.Popen(cmd, env=env)

    return start


class SubmititSweep:
    """What depthbins changes in Hydra's submitit launchers (the module docstring): mixed in before
    Hydra's ``LocalLauncher`` / ``SlurmLauncher`` by ``hydra_plugins.depthbins_launcher``."""

    _EXECUTOR: str

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> list:
        import submitit
        from hydra.core.singleton import Singleton
        from hydra.core.utils import filter_overrides
        from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf

        params = dict(self.params)
        warning_s = params.pop("signal_delay_s", None) if self._EXECUTOR == "local" else None  # submitit's local executor has no such key
        init = {"folder": params.pop("submitit_folder")}
        if "max_num_timeout" in params:
            init[f"{self._EXECUTOR}_max_num_timeout"] = params.pop("max_num_timeout")
        executor = submitit.AutoExecutor(cluster=self._EXECUTOR, **init)
        generic = set(OmegaConf.structured(BaseQueueConf).keys())
        executor.update_parameters(**{k if k in generic else f"{self._EXECUTOR}_{k}": v for k, v in params.items()})
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        sweep_dir.mkdir(parents=True, exist_ok=True)
        if "mode" in self.config.hydra.sweep:
            os.chmod(sweep_dir, mode=int(str(self.config.hydra.sweep.mode), 8))
        log.info("submitit '%s' sweep in %s", self._EXECUTOR, sweep_dir)
        rows = []
        for i, overrides in enumerate(job_overrides):
            idx = initial_job_idx + i
            log.info("\t#%d : %s", idx, " ".join(filter_overrides(overrides)))
            rows.append((list(overrides), "hydra.sweep.dir", idx, f"job_id_for_{idx}", Singleton.get_state()))
        with self._controller(len(rows), warning_s):
            jobs = executor.map_array(self, *zip(*rows))
        return collect_results(jobs, job_overrides, sweep_dir)

    def _controller(self, num_jobs: int, warning_s: int | None):
        if self._EXECUTOR != "local":
            return contextlib.nullcontext()
        from unittest import mock

        import submitit.local.local as local

        cores = os.cpu_count() or 1
        threads = max(1, cores // max(1, min(num_jobs, cores)))
        attempts = int(self.params.get("max_num_timeout") or 0) + 1
        return mock.patch.object(local, "start_controller", _start_local_controller(attempts, threads, warning_s))


def run_local_controller(folder: str) -> None:
    """The local executor's controller (``python -m depthbins.app.launchers <folder>``): submitit's,
    restarting a requeued job up to ``$DEPTHBINS_LOCAL_ATTEMPTS`` times."""
    from submitit.local.local import Controller

    Controller(Path(folder)).run(max_retry=int(os.environ.get(ATTEMPTS_ENV, "6")))


if __name__ == "__main__":
    run_local_controller(sys.argv[1])
