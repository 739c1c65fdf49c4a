"""Running one training job: build everything from the config, fit, test, record the result.

The console entry point (:mod:`depthbins.cli.train`) only hands the composed config to :func:`train`.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import sys
import time
import traceback
import warnings
from contextlib import contextmanager
from pathlib import Path

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf, open_dict

from depthbins.config import ConfigError, validate
from depthbins.lightning.checkpoint_io import AtomicCheckpointIO
from depthbins.metrics.depth_errors import METRIC_NAMES

log = logging.getLogger("depthbins")

# Resumption mid-epoch goes through the DataModule's state (sampler position), which this warning of
# Lightning's does not know about.
warnings.filterwarnings("ignore", message=".*your dataloader is not resumable.*")

WANDB_ID_FILE = "wandb_run_id.txt"
STATUS_FILE = "status.json"
METRICS_FILE = "metrics.json"


# ---------------------------------------------------------------------------- resume
def resume_config(cfg: DictConfig, run_dir: Path, overrides: list[str]) -> DictConfig:
    """The resumed run's own config, with simple ``key=value`` command-line overrides applied.

    Switching a config group (``discretization=ud``) would make it a different run, so it is refused.
    """
    import yaml

    saved = run_dir / ".hydra" / "config.yaml"
    if not saved.is_file():
        raise ConfigError(f"resume={run_dir}: {saved} is missing, so this is not a depthbins run directory")
    original = OmegaConf.load(saved)
    for item in overrides:
        key, _, value = item.lstrip("+~").partition("=")
        if key == "resume" or key.startswith("hydra"):
            continue
        if "/" in key or isinstance(OmegaConf.select(original, key, default=None), DictConfig):
            raise ConfigError(f"resume: cannot switch the config group {key!r} of an existing run; only key=value overrides")
        OmegaConf.update(original, key, yaml.safe_load(value) if value else None, force_add=True)
    with open_dict(original):
        original.resume = str(run_dir)
    return original


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run (``last.ckpt``, step or epoch files)."""
    files = [p for p in (run_dir / "checkpoints").glob("*.ckpt") if not p.name.startswith(".")]
    return max(files, key=lambda p: p.stat().st_mtime_ns) if files else None


# ---------------------------------------------------------------------------- loggers
def build_loggers(cfg: DictConfig, run_dir: Path) -> list:
    loggers = []
    for name, conf in (cfg.get("logger") or {}).items():
        if conf is None or "_target_" not in conf:
            continue
        if conf._target_.endswith("WandbLogger"):
            id_file = run_dir / WANDB_ID_FILE
            if id_file.is_file():
                run_id = id_file.read_text().strip()
            else:
                import uuid

                run_id = uuid.uuid4().hex[:8]  # wandb run ids: short lowercase alphanumerics
                id_file.write_text(run_id + "\n")
            loggers.append(hydra.utils.instantiate(conf, id=run_id, resume="allow"))
        elif conf._target_.endswith("CSVLogger") and cfg.get("resume"):
            # Lightning's CSVLogger would delete the earlier metrics.csv: a resumed run writes its own
            loggers.append(hydra.utils.instantiate(conf, version=f"resumed_{time.strftime('%Y-%m-%d_%H-%M-%S')}"))
        else:
            loggers.append(hydra.utils.instantiate(conf))
    return loggers


def close_loggers() -> None:
    """Finish the wandb run (if any) so the next job of a sweep starts its own."""
    if "wandb" in sys.modules:
        import wandb

        if wandb.run is not None:
            wandb.finish()


@contextmanager
def task_wrapper(run_dir: Path):
    """Record the job's status (and error) in ``status.json``; always close the trackers."""
    started = time.time()
    status = {"status": "running", "started": started}
    (run_dir / STATUS_FILE).write_text(json.dumps(status))
    try:
        yield status
        status.update(status="completed")
    except BaseException as err:
        status.update(status="failed", error=f"{type(err).__name__}: {err}", traceback=traceback.format_exc())
        log.error("job failed: %s", status["error"])
        raise
    finally:
        status["seconds"] = round(time.time() - started, 1)
        (run_dir / STATUS_FILE).write_text(json.dumps(status, indent=2))
        close_loggers()


# ---------------------------------------------------------------------------- results
def write_metrics(run_dir: Path, metrics: dict[str, float], extra: dict) -> None:
    data = {**extra, "metrics": metrics}
    tmp = run_dir / f".{METRICS_FILE}.tmp"
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, run_dir / METRICS_FILE)
    with open(run_dir / "metrics.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(list(metrics))
        writer.writerow([f"{v:.6f}" for v in metrics.values()])


def format_table(metrics: dict[str, float], prefix: str = "test/") -> str:
    names = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]
    heads = ["AbsRel", "SqRel", "RMSE", "RMSElog", "d<1.25", "d<1.25^2", "d<1.25^3"]
    row = [f"{metrics.get(prefix + n, float('nan')):.3f}" for n in names]
    widths = [max(len(h), len(r)) for h, r in zip(heads, row)]
    lines = [" | ".join(h.rjust(w) for h, w in zip(heads, widths)), " | ".join(r.rjust(w) for r, w in zip(row, widths))]
    extra = []
    if prefix + "ratio_mean" in metrics:
        extra.append(f"median ratio {metrics[prefix + 'ratio_mean']:.3f} ± {metrics[prefix + 'ratio_std']:.3f}")
    if prefix + "const_abs_rel" in metrics:
        extra.append(f"constant-depth AbsRel {metrics[prefix + 'const_abs_rel']:.3f}")
    if prefix + "count" in metrics:
        extra.append(f"{int(metrics[prefix + 'count'])} images")
    return "\n".join(lines + (["(" + "; ".join(extra) + ")"] if extra else []))


# ---------------------------------------------------------------------------- DDP inside multirun
def patch_ddp_for_multirun() -> None:
    """Lightning starts DDP children with the parent's ``sys.argv``; inside a Hydra multirun that is
    the whole sweep (``-m a=1,2``), so every child would start the sweep again. Rebuild the child's
    command from *this job's* overrides and output directory instead."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return
    from lightning.fabric.strategies.launchers import subprocess_script
    from lightning.pytorch.strategies.launchers import subprocess_script as pl_subprocess_script

    def job_command(local_rank: int):
        hc = HydraConfig.get()
        overrides = [o for o in hc.overrides.task if not o.startswith("hydra/launcher=") and not o.startswith("hydra.launcher")]
        command = [sys.executable, "-m", "depthbins.cli.train", *overrides]
        command += [f"hydra.run.dir={hc.runtime.output_dir}", f"hydra.job.name=train_ddp_process_{local_rank}", "hydra.output_subdir=null"]
        return command, hydra.utils.get_original_cwd()

    # both launchers: Lightning's Trainer uses the pytorch one, which imported the function by name
    subprocess_script._hydra_subprocess_cmd = job_command
    pl_subprocess_script._hydra_subprocess_cmd = job_command


@contextmanager
def multirun_ddp_scope():
    """Make each job of a multirun its own DDP world (a no-op outside multiruns).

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
    patch_ddp_for_multirun()
    saved = dict(os.environ)
    try:
        yield
    finally:
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
        os.environ.clear()
        os.environ.update(saved)


# ---------------------------------------------------------------------------- the job
def train(cfg: DictConfig) -> float | None:
    """Fit (and test) one configuration; returns ``cfg.optimized_metric`` for sweepers."""
    from hydra.core.hydra_config import HydraConfig

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    if cfg.get("resume"):
        cfg = resume_config(cfg, Path(cfg.resume), list(HydraConfig.get().overrides.task))
    with task_wrapper(run_dir) as status, multirun_ddp_scope():
        validate(cfg)
        ckpt_path = None
        if cfg.get("resume"):
            ckpt_path = latest_checkpoint(run_dir)
            log.info("resuming %s from %s", run_dir, ckpt_path)
        elif (run_dir / "checkpoints").is_dir() and any((run_dir / "checkpoints").iterdir()):
            raise ConfigError(f"{run_dir / 'checkpoints'} already holds checkpoints of another run; continue it with resume={run_dir} or choose another hydra.run.dir")
        L.seed_everything(cfg.seed, workers=True)
        datamodule = hydra.utils.instantiate(cfg.data)
        model = hydra.utils.instantiate(cfg.model)
        model.hydra_config = OmegaConf.to_container(cfg, resolve=True)
        loggers = build_loggers(cfg, run_dir)
        callbacks = [
            hydra.utils.instantiate(c)
            for c in (cfg.get("callbacks") or {}).values()
            if c is not None and "_target_" in c and (loggers or not c._target_.endswith("LearningRateMonitor"))
        ]
        trainer: L.Trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False, plugins=[AtomicCheckpointIO()])
        if cfg.get("ckpt_path") and not ckpt_path:
            weights = torch.load(cfg.ckpt_path, map_location="cpu", weights_only=False)["state_dict"]
            model.load_state_dict(weights)
        if cfg.get("train", True):
            trainer.fit(model, datamodule=datamodule, ckpt_path=str(ckpt_path) if ckpt_path else None)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith(("val/", "train/loss"))}
        if cfg.get("test") and (Path(cfg.data.split_dir) / "test_files.txt").is_file():
            trainer.test(model, datamodule=datamodule)
            metrics.update({k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/")})
            if trainer.is_global_zero:
                print("\nEigen evaluation (test split):\n" + format_table(metrics))
        if trainer.is_global_zero:
            write_metrics(run_dir, metrics, {"overrides": list(HydraConfig.get().overrides.task), "global_step": trainer.global_step})
        status["metrics"] = {k: metrics[k] for k in metrics if k.startswith("test/") and k[5:] in METRIC_NAMES}
    value = metrics.get(cfg.get("optimized_metric") or "")
    return value
