"""DDP inside a Hydra multirun: each job its own DDP world, started with its own overrides."""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

import hydra
import torch


def child_command(overrides: list[str], output_dir: str, local_rank: int, resume: str | None = None) -> list[str]:
    """The command of a multirun job's DDP child: the job's own overrides (no launcher's), its
    directory, and ``resume=`` when the job resumes its run (a requeued job decides that inside the
    job, so its command line does not say it; a child that started afresh beside a resumed rank
    zero would train other steps)."""
    kept = [o for o in overrides if not o.startswith("hydra/launcher=") and not o.startswith("hydra.launcher") and not o.startswith("resume=")]
    command = [sys.executable, "-m", "depthbins.cli.train", *kept]
    if resume:
        command.append(f"resume={resume}")
    return command + [f"hydra.run.dir={output_dir}", f"hydra.job.name=train_ddp_process_{local_rank}", "hydra.output_subdir=null"]


def patch_ddp_for_multirun(resume: str | None = None) -> None:
    """Lightning starts DDP children with the parent's ``sys.argv``; inside a Hydra multirun that is
    the whole sweep (``-m a=1,2``), so every child would start the sweep again. Rebuild the child's
    command from *this job's* overrides and output directory instead (:func:`child_command`)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return
    from lightning.fabric.strategies.launchers import subprocess_script
    from lightning.pytorch.strategies.launchers import subprocess_script as pl_subprocess_script

    def job_command(local_rank: int):
        hc = HydraConfig.get()
        return child_command(list(hc.overrides.task), hc.runtime.output_dir, local_rank, resume), hydra.utils.get_original_cwd()

    # both launchers: Lightning's Trainer uses the pytorch one, which imported the function by name
    subprocess_script._hydra_subprocess_cmd = job_command
    pl_subprocess_script._hydra_subprocess_cmd = job_command


@contextmanager
def multirun_ddp_scope(resume: str | None = None):
    """Make each job of a multirun its own DDP world (a no-op outside multiruns); ``resume``: the
    run directory the job resumes, passed on to its children.

    Patches the children's command (:func:`patch_ddp_for_multirun`); afterwards destroys the
    job's process group and restores the environment. Lightning's launcher leaves ``LOCAL_RANK``,
    ``WORLD_SIZE``, ``MASTER_PORT``… in ``os.environ``; the next job would read them as "launched
    externally", start no children and wait on the previous job's peers.
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        yield
        return
    patch_ddp_for_multirun(resume)
    saved = dict(os.environ)
    try:
        yield
    finally:
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
        os.environ.clear()
        os.environ.update(saved)
