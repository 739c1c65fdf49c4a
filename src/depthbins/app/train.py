"""One training job: build everything from the config, fit, test, record the result.

The console entry point (:mod:`depthbins.cli.train`) hands the composed config to :func:`train`.
What keeps a long run safe lives in its own modules: the run-directory lock
(:mod:`depthbins.app.rundir`), resume (:mod:`depthbins.app.resume`), the result files
(:mod:`depthbins.app.results`), pre-emption (:mod:`depthbins.lightning.preemption`), the
non-finite guard (:mod:`depthbins.lightning.guard`) and the checkpoints
(:mod:`depthbins.lightning.checkpointing`).
"""

from __future__ import annotations

import functools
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
from omegaconf import DictConfig, OmegaConf, open_dict

from depthbins.app.ddp import multirun_ddp_scope
from depthbins.app.logs import single_log
from depthbins.app.results import (METRICS_FILE, Status, format_table, format_uncertainty_table, read_json, write_metrics, write_per_image,
                                   write_reliability_plot, write_sparsification_plot)
from depthbins.app.resume import ApplyResumeOverrides, find_resume_checkpoint, resume_config, resume_record
from depthbins.app.rundir import RunLocked, lock_job_dir, run_member
from depthbins.config import ConfigError, drop_retired, validate
from depthbins.errors import DataError
from depthbins.files import WriteError, load_torch_file
from depthbins.lightning import preemption
from depthbins.lightning.health import HealthError
from depthbins.lightning.checkpointing import AtomicCheckpointIO, remove_stale_temporaries
from depthbins.metrics.depth_errors import METRIC_NAMES
from depthbins.safe_config import checked, confine_writes

log = logging.getLogger("depthbins")

# Resumption mid-epoch goes through the DataModule's state (sampler position), which this warning of
# Lightning's does not know about.
warnings.filterwarnings("ignore", message=".*your dataloader is not resumable.*")

WANDB_ID_FILE = "wandb_run_id.txt"
WANDB_TIMEOUT_S = 3.0


# ---------------------------------------------------------------------------- loggers
def wandb_unreachable(timeout: float = WANDB_TIMEOUT_S) -> str | None:
    """Why an online wandb run could not start here (``None``: it can): no API key, or the server
    (``WANDB_BASE_URL``, default api.wandb.ai) does not answer within ``timeout`` seconds."""
    import socket
    from urllib.parse import urlparse

    url = urlparse(os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai"))
    host, port = url.hostname or "api.wandb.ai", url.port or (443 if url.scheme == "https" else 80)
    if not os.environ.get("WANDB_API_KEY"):
        try:
            import netrc

            if netrc.netrc().authenticators(host) is None:
                return f"no wandb API key for {host} (WANDB_API_KEY or `wandb login`)"
        except (FileNotFoundError, netrc.NetrcParseError, OSError):
            return f"no wandb API key for {host} (WANDB_API_KEY or `wandb login`)"
    deadline = time.monotonic() + timeout
    left = lambda: max(deadline - time.monotonic(), 0.05)  # noqa: E731 - one budget for connect, TLS and the answer
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except OSError as err:
        return f"{host}:{port} is unreachable ({err or 'timed out'} within {timeout:.0f} s)"
    # a server (or a proxy, a firewall) that accepts connections and never answers would pass a bare
    # connect, and wandb would then hang for minutes: wait for the first byte of an HTTP answer
    try:
        if url.scheme == "https":
            import ssl

            sock.settimeout(left())
            try:
                sock = ssl.create_default_context().wrap_socket(sock, server_hostname=host)
            except ssl.SSLCertVerificationError:
                return None  # it answers; its certificate is wandb's business (REQUESTS_CA_BUNDLE, …)
        sock.settimeout(left())
        sock.sendall(f"HEAD / HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n".encode())
        if not sock.recv(1):
            return f"{host}:{port} closed the connection without answering"
    except (socket.timeout, TimeoutError):
        return f"{host}:{port} accepts connections but does not answer within {timeout:.0f} s"
    except OSError as err:
        return f"{host}:{port} does not answer ({err})"
    finally:
        sock.close()
    return None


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
            extra = {}
            if str(conf.get("mode", "online")) == "online":
                why = wandb_unreachable()
                if why is not None:
                    log.warning("wandb: %s; logging offline instead (upload later with `wandb sync %s/wandb/offline-run-*`)", why, run_dir)
                    extra["mode"] = "offline"
            loggers.append(hydra.utils.instantiate(conf, id=run_id, resume="allow", **extra))
        elif conf._target_.endswith("CSVLogger") and cfg.get("resume"):
            # Lightning's CSVLogger would delete the earlier metrics.csv: a resumed run writes its own
            loggers.append(hydra.utils.instantiate(conf, version=f"resumed_{time.strftime('%Y-%m-%d_%H-%M-%S')}"))
        else:
            loggers.append(hydra.utils.instantiate(conf))
    return loggers


def close_loggers(exit_code: int = 0) -> None:
    """Finish the wandb run (if any) so the next job of a sweep starts its own."""
    if "wandb" in sys.modules:
        import wandb

        if wandb.run is not None:
            wandb.finish(exit_code=exit_code)


# ---------------------------------------------------------------------------- the job's record
@contextmanager
def task_wrapper(status: Status | None):
    """Record the job's end in ``status.json`` (``completed``, ``failed`` with the error, or
    ``interrupted`` by a signal); always close the trackers. ``status=None`` (a DDP child) records
    nothing."""
    if status is not None:
        status.start_heartbeat()
    code = 0
    requeue = None
    try:
        yield status
        if status is not None:
            status.update(status="completed")
    except preemption.Preempted as err:
        code = err.code
        if err.requeue is not None:  # submitit's time-limit / pre-emption warning: saved; it resubmits the job
            requeue = functools.partial(err.requeue, err.signum, None)
            if status is not None:
                requeues = list(status.data.get("requeues") or []) + [{"step": err.step, "signal": err.signal_name, "time": time.time()}]
                status.update(status="requeued", signal=err.signal_name, checkpoint=err.checkpoint, global_step=err.step, requeues=requeues)
            log.warning("job %s: the full state is saved; handing over to submitit, which requeues this job into %s", err.signal_name,
                        status.path.parent if status else "its directory")
            raise
        if status is not None:
            status.update(status="interrupted", signal=err.signal_name, error=str(err), checkpoint=err.checkpoint, global_step=err.step)
        log.error("job interrupted: %s; continue it with resume=%s", err, status.path.parent if status else "<run dir>")
        raise
    except BaseException as err:
        code = 1
        if preemption.FLAG.signum is not None:  # Lightning's SIGTERMException, a KeyboardInterrupt…
            wrapped = preemption.Preempted(preemption.FLAG.signum)
            if status is not None:
                status.update(status="interrupted", signal=wrapped.signal_name, error=str(wrapped))
            log.error("job interrupted: %s", wrapped)
            raise wrapped from err
        if status is not None:
            status.update(status="failed", error=f"{type(err).__name__}: {err}", traceback=traceback.format_exc())
        log.error("job failed: %s: %s", type(err).__name__, err)
        raise
    finally:
        if status is not None:
            status.stop_heartbeat()
            status.data["seconds"] = round(time.time() - status.data["started"], 1)
            try:
                status.update()
            except OSError as err:
                log.error("%s", err)
        close_loggers(code)
        if requeue is not None:
            try:
                requeue()  # submitit checkpoints the submission, requeues it and exits
            except Exception as err:  # it does not: out of requeues (max_num_timeout)
                if status is not None:
                    status.update(status="interrupted", error=f"not requeued: {err}")
                log.error("job not requeued (%s); the full state is saved: continue it with resume=%s", err,
                          status.path.parent if status else "<run dir>")
                raise


# ---------------------------------------------------------------------------- the job
#: Failures whose message says everything (a bad config value or data file, a health stop, a full
#: disk) — a single run ends with that message and exit status 1, without a traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (ConfigError, DataError, HealthError, WriteError)


def train(cfg: DictConfig) -> float | None:
    """Fit (and test) one configuration; returns ``cfg.optimized_metric`` for sweepers."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    single_log()
    flag = preemption.install()  # a signal from now on ends the job cleanly
    child = run_member(run_dir)  # a DDP child, or a non-zero srun/torchrun rank: rank 0 keeps the records
    job_lock = None
    if hc.mode == RunMode.MULTIRUN and not child:
        try:
            job_lock = lock_job_dir(run_dir)
        except RunLocked as err:
            raise ConfigError(str(err)) from None
    earlier = None if child else read_json(run_dir / "status.json")[0]  # read once: the requeue check and the requeue count
    if hc.mode == RunMode.MULTIRUN:
        job_id = OmegaConf.select(hc, "job.id", default=None, throw_on_missing=False)
        cfg = follow_rank_zero(cfg, run_dir) if child else requeued_into(cfg, run_dir, list(hc.overrides.task), job_id, earlier)
    try:
        return _train(cfg, run_dir, list(hc.overrides.task), child, flag, earlier)
    except USER_ERRORS as err:
        if hc.mode != RunMode.RUN:
            raise  # a sweep's launcher records the failed job
        # a single run ends with the message, not with Hydra's traceback of a known failure
        print(f"depthbins-train: {type(err).__name__}: {err}", file=sys.stderr)
        raise SystemExit(1) from None
    finally:
        if job_lock is not None:
            job_lock.release()


def requeued_into(cfg: DictConfig, run_dir: Path, overrides: list[str], job_id: str | None, earlier: dict | None) -> DictConfig:
    """A sweep job that starts in a directory holding a run: the same job requeued by the scheduler
    (``earlier``, the directory's ``status.json``, names this job id and these overrides) resumes
    that run, as with ``resume=<its directory>``; any other job there is refused. Returns the config
    to train with."""
    has_checkpoints = (run_dir / "checkpoints").is_dir() and any((run_dir / "checkpoints").glob("*.ckpt"))
    if cfg.get("resume") or (earlier is None and not has_checkpoints):
        return cfg
    same = earlier is not None and job_id not in (None, "", "???") and str(earlier.get("job_id")) == str(job_id) and earlier.get("overrides") == overrides
    if not same:
        raise ConfigError(f"{run_dir} already holds a run of another job ({'job ' + str(earlier.get('job_id')) if earlier else 'its checkpoints'}, "
                          f"overrides {earlier.get('overrides') if earlier else '?'}); a new job would overwrite it. Continue it with resume={run_dir}, "
                          "or choose another hydra.sweep.dir")
    log.warning("requeued: %s is this job's run (job %s, %s at step %s); resuming it", run_dir, job_id, earlier.get("status"), earlier.get("global_step"))
    cfg = cfg.copy()
    with open_dict(cfg):
        cfg.resume = str(run_dir)
    return cfg


def follow_rank_zero(cfg: DictConfig, run_dir: Path) -> DictConfig:
    """A non-zero rank of a multi-node sweep job (every ``srun`` task runs the job): it resumes when
    the job's directory holds checkpoints, as rank zero does after a requeue (rank zero alone checks
    the directory's record and refuses another job's; a rank that went on alone would wait for it
    at the first collective). No checkpoint is written before the first step, so every rank sees the
    same ones when the attempt starts."""
    checkpoints = run_dir / "checkpoints"
    if cfg.get("resume") or not (checkpoints.is_dir() and any(checkpoints.glob("*.ckpt"))):
        return cfg
    cfg = cfg.copy()
    with open_dict(cfg):
        cfg.resume = str(run_dir)
    return cfg


def command_line_data_writes(cfg: DictConfig, composed: DictConfig) -> DictConfig:
    """A resumed run's config with the data's write locations from this invocation's command line,
    never from the run's saved file: ``data.cache_dir`` as composed now (``data.cache_dir=…`` on the
    resume command line, else the config group's default), and the synthetic-data generator only
    where the data root is the one this invocation composed."""
    data = OmegaConf.select(cfg, "data")
    if not isinstance(data, DictConfig):
        return cfg
    cfg = cfg.copy()
    with open_dict(cfg):
        if "cache_dir" in data:
            cache = OmegaConf.select(composed, "data.cache_dir", default=None)
            if cache != data.get("cache_dir"):
                log.warning("resume: data.cache_dir=%s from the command line, not the run's saved %s (a folder a file names is never "
                            "written; pass data.cache_dir=… to choose it)", cache, data.get("cache_dir"))
            cfg.data.cache_dir = cache
        if data.get("synth") is not None:
            same_root = str(OmegaConf.select(composed, "data.root", default=None)) == str(data.get("root"))
            cfg.data.synth = OmegaConf.select(composed, "data.synth", default=None) if same_root else None
    return cfg


def _train(cfg: DictConfig, run_dir: Path, overrides: list[str], child: bool, flag, earlier_status: dict | None = None) -> float | None:
    resuming = bool(cfg.get("resume"))
    restored: dict = {}
    record: list[dict] = []
    ckpt_path = start_step = None
    if resuming:  # refused resumes leave the run's own status and results untouched
        resume_dir = Path(str(cfg.resume))
        if resume_dir.resolve() != run_dir.resolve():
            raise ConfigError(f"resume={resume_dir} continues that run in its own directory, but this job's directory is {run_dir}; "
                              "drop hydra.run.dir (a resumed run keeps its directory, checkpoints and records)")
        ckpt_path, notes = find_resume_checkpoint(run_dir)
        if ckpt_path is None and notes:  # checkpoints there, none usable: starting over would overwrite them
            raise ConfigError(f"resume={resume_dir}: none of its checkpoints can continue the run ({'; '.join(notes)}); nothing was changed. "
                              f"Restore an intact one, or move the damaged ones out of {run_dir / 'checkpoints'} to start the run again from step 0")
        composed = cfg  # this invocation's: the trusted conf/ and the command line
        cfg, restored, record = resume_config(cfg, resume_dir, overrides, resume_record(ckpt_path))
        source = f"resume={resume_dir} ({resume_dir / '.hydra' / 'config.yaml'})"
        cfg = drop_retired(checked(cfg, source))  # a run folder from outside chooses no code
        confine_writes(cfg, run_dir, source)  # and writes nowhere but its own directory
        cfg = command_line_data_writes(cfg, composed)
        validate(cfg)
    from hydra.core.hydra_config import HydraConfig

    job_id = OmegaConf.select(HydraConfig.get(), "job.id", default=None, throw_on_missing=False)
    identity = {}
    if job_id not in (None, "???"):  # a submitit / SLURM job: its id is the run's identity across requeues, which it counts
        identity = {"job_id": str(job_id), "requeues": list(((earlier_status or {}) if resuming else {}).get("requeues") or [])}
    status = None if child else Status(run_dir, resumed=resuming or None, overrides=overrides, **identity)
    with task_wrapper(status), multirun_ddp_scope(str(cfg.resume) if resuming else None):
        if not resuming:
            validate(cfg)
        if resuming:
            for note in notes:
                log.warning("resume: %s", note)
            for stale in ([] if child else remove_stale_temporaries(run_dir / "checkpoints")):  # rank zero's files
                log.warning("resume: removed %s, a partial checkpoint that a killed save left behind", stale.name)
            if ckpt_path is None:
                log.warning("resume: %s has no intact full-state checkpoint; the run starts again from step 0", run_dir / "checkpoints")
            else:
                start_step = int(load_torch_file(ckpt_path, mmap=True).get("global_step", 0))
                log.info("resuming %s from %s (step %d)", run_dir, ckpt_path.name, start_step)
            if status is not None:
                status.update(resumed_from=str(ckpt_path) if ckpt_path else None, resumed_at_step=start_step)
        L.seed_everything(cfg.seed, workers=True)
        datamodule = hydra.utils.instantiate(cfg.data)
        model = hydra.utils.instantiate(cfg.model)
        if cfg.get("train", True) and model.model.teaching:  # trained_uncertainty=self: the teacher read and checked before any step
            from depthbins.stack import load_teacher

            load_teacher(model.model.objective, model.depth_net.depth_range, cfg.data.get("height"), cfg.data.get("width"))
        model.hydra_config = OmegaConf.to_container(cfg, resolve=True)  # the config that trains, resume overrides included
        model.resume_overrides = record
        loggers = build_loggers(cfg, run_dir)
        callbacks = [
            hydra.utils.instantiate(c)
            for c in (cfg.get("callbacks") or {}).values()
            if c is not None and "_target_" in c and (loggers or not c._target_.endswith("LearningRateMonitor"))
        ]
        if cfg.get("health") and cfg.health.get("_target_"):
            health = hydra.utils.instantiate(cfg.health)
            if status is not None:
                health.report = lambda findings: status.update(health=findings)
            callbacks.append(health)
        callbacks.append(preemption.Preemption(flag))
        if any(restored.values()):
            callbacks.append(ApplyResumeOverrides(**restored))
        plugins: list = [AtomicCheckpointIO()]
        from lightning.pytorch.plugins.environments import SLURMEnvironment

        if SLURMEnvironment.detect():  # one requeue mechanism: submitit's (app/launchers.py), not Lightning's SIGUSR1 one
            plugins.append(SLURMEnvironment(auto_requeue=False))
        trainer: L.Trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False, plugins=plugins)
        if status is not None:
            status.step_source = lambda: trainer.global_step
        if cfg.get("ckpt_path") and not ckpt_path:
            from depthbins.stack import load_weights

            load_weights(model, load_torch_file(cfg.ckpt_path, "checkpoint"), f"ckpt_path={cfg.ckpt_path}")
        if cfg.get("train", True):
            trainer.fit(model, datamodule=datamodule, ckpt_path=str(ckpt_path) if ckpt_path else None)
        trained = start_step is None or trainer.global_step > start_step
        if not trained:
            log.warning("resume: nothing to train — the run is at step %d and trainer.max_epochs=%s / trainer.max_steps=%s are reached; "
                        "pass larger ones to extend it", trainer.global_step, cfg.trainer.max_epochs, cfg.trainer.max_steps)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith(("val/", "train/loss"))} if trained else {}
        earlier, _ = read_json(run_dir / METRICS_FILE)
        has_test = bool(earlier and any(k.startswith("test/") for k in earlier.get("metrics", {})))
        if cfg.get("test") and getattr(datamodule, "has_test_split", True) and (Path(cfg.data.split_dir) / "test_files.txt").is_file() and (trained or not has_test):
            trainer.test(model, datamodule=datamodule)
            metrics.update({k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/")})
            if trainer.is_global_zero:
                sources = model.uncertainty_sources
                print("\nEigen evaluation (test split):\n" + format_table(metrics)
                      + (f"\n\nUncertainty ({', '.join(sources)}):\n" + format_uncertainty_table(metrics, sources) if sources else ""))
                write_per_image(run_dir, model.test_per_image, model.test_uncertainty, sources)
                if sources and model.test_uncertainty is not None:
                    write_sparsification_plot(run_dir, model.test_uncertainty[0], sources, "test split: sparsification")
                    write_reliability_plot(run_dir, metrics, sources, "test split: calibration in metres")
        if trainer.is_global_zero and metrics:
            extra = {"overrides": overrides, "global_step": trainer.global_step}
            metrics = write_metrics(run_dir, metrics, extra, merge=resuming)
        elif earlier:
            metrics = earlier.get("metrics", {})
        if status is not None:
            status["metrics"] = {k: metrics[k] for k in metrics if k.startswith("test/") and k[5:] in METRIC_NAMES}
    return metrics.get(cfg.get("optimized_metric") or "")
