"""One run per directory: the run lock, unique default directories, and the checks a directory must
pass before Hydra writes anything into it.

**The lock.** ``<dir>/.depthbins.lock`` holds the holder's pid, host, start time and command, and is
held with ``fcntl.flock`` for the life of the process. The kernel releases a flock when its process
ends, however it ends (SIGKILL, OOM killer, a crashed node's lease on NFSv4), so a stale lock
recovers by itself: the next run simply acquires it. The file is never deleted (deleting a lock
file other processes may have opened is the classic lock race); whether it is *held* is the truth.
A second process that finds it held is refused with a message naming the holder.

DDP children of a run (Lightning starts them with the parent's run directory) inherit
``DEPTHBINS_RUN_LOCK`` from the parent and are let in: they are the same run. So are the non-zero
ranks of a world that ``srun`` or ``torchrun`` started, one process per task, each with the same
command (:func:`launched_rank`; multi-node DDP, ``trainer=multinode``): rank zero locks, checks and
records the run, the others write none of its records (not even ``.hydra/``).

**When.** :class:`RunDirCallback` is a Hydra callback (``conf/hydra/default.yaml``). For a single
run it acts in ``on_run_start`` — after composition, before Hydra creates the directory, opens the
log file or writes ``.hydra/`` — and refuses (exit 1, nothing written):

- a directory another live process holds;
- a new run into a directory that already holds a depthbins run (its ``.hydra/config.yaml``,
  checkpoints or status), which would overwrite its config and results; ``resume=<dir>`` continues it;
- ``resume=<dir>`` where ``<dir>`` is not a run directory.

A multirun locks its sweep directory in ``on_multirun_start`` (and refuses a sweep directory that
already holds a sweep); each job locks its own directory when it starts (:func:`lock_job_dir`, from
the job itself, so that a conflict fails that job and the sweep goes on).

**Unique defaults.** ``${depthbins_run_token:}`` is four random hex digits drawn once per process;
the default directories are ``<time>_<token>``, so two launches in the same second (a job array,
two terminals) get two directories. The tasks of one multi-task ``srun`` share one default run
directory instead, named for the job and step (:func:`run_stamp`).
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import socket
import sys
import time
import weakref
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("depthbins")

LOCK_FILE = ".depthbins.lock"
LOCK_ENV = "DEPTHBINS_RUN_LOCK"
_TOKEN = secrets.token_hex(2)


def _redraw_token() -> None:
    global _TOKEN
    _TOKEN = secrets.token_hex(2)


os.register_at_fork(after_in_child=_redraw_token)  # a forked launcher's jobs are launches of their own


def run_token() -> str:
    """Four hex digits, the same for the whole process (so every reference to the run directory
    agrees), drawn again in a forked child."""
    return _TOKEN


def run_stamp() -> str:
    """The default run directory's name: ``<time>_<token>``; in a world that ``srun`` started with
    several tasks, ``slurm-<job id>.<step id>``, the same in every task, so that all ranks of one
    ``srun depthbins-train trainer=multinode`` find one directory (their clocks and tokens differ)."""
    if int(os.environ.get("SLURM_NTASKS", "1") or 1) > 1 and os.environ.get("SLURM_JOB_ID") and os.environ.get("SLURM_STEP_ID"):
        return f"slurm-{os.environ['SLURM_JOB_ID']}.{os.environ['SLURM_STEP_ID']}"  # srun sets the step; a batch script's own lines do not
    return f"{time.strftime('%Y-%m-%d_%H-%M-%S')}_{_TOKEN}"


if not OmegaConf.has_resolver("depthbins_run_stamp"):
    OmegaConf.register_new_resolver("depthbins_run_stamp", run_stamp, use_cache=True)
if not OmegaConf.has_resolver("depthbins_run_token"):
    # cached: the value lives in the config (and Hydra copies the cache into every sweep job's
    # config), so a submitit job, and the same job requeued in a new process, resolve the sweep
    # directory it was submitted with (app/launchers.py)
    OmegaConf.register_new_resolver("depthbins_run_token", run_token, use_cache=True)


class RunLocked(RuntimeError):
    """Another live process holds the directory."""


#: The locks this process holds; a forked child (a DataLoader worker) closes its copies at once.
_HELD: weakref.WeakSet = weakref.WeakSet()


def _drop_inherited_locks() -> None:
    """In a forked child: close the inherited lock descriptors. A flock belongs to the open file
    description that fork shares, so a worker that kept its copy would hold the lock after the
    trainer died (SIGKILL) until the worker noticed; closing (never unlocking) leaves the parent's
    lock as it is."""
    for lock in list(_HELD):
        if lock._fd is not None:
            try:
                os.close(lock._fd)
            except OSError:
                pass
            lock._fd = None


os.register_at_fork(after_in_child=_drop_inherited_locks)


class RunLock:
    """An exclusive, process-lifetime lock on a run (or sweep) directory; see the module docstring.
    The lock stays with this process: forked children drop their copy (``_drop_inherited_locks``)
    and exec'd ones never get it (the descriptor is not inheritable)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder).resolve()
        self.path = self.folder / LOCK_FILE
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self, claim: bool = True) -> RunLock:
        """Take the lock (:class:`RunLocked` if another process holds it). ``claim=False`` leaves
        the file's holder record alone until :meth:`claim` (so a refusal after further checks writes
        nothing)."""
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = describe_holder(read_holder(self.path))
            os.close(fd)
            raise RunLocked(f"{self.folder} is in use by another depthbins process ({holder}); wait for it to end, "
                            "or choose another directory (hydra.run.dir=… / hydra.sweep.dir=…)") from None
        self._fd = fd
        _HELD.add(self)
        if claim:
            self.claim()
        return self

    def claim(self) -> None:
        """Record this process as the holder (pid, host, start, command) and export the token for
        DDP children."""
        fd = self._fd
        info = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time(), "token": _TOKEN,
                "command": " ".join(Path(sys.argv[0]).name.split() + sys.argv[1:])[:500]}
        data = (json.dumps(info) + "\n").encode()
        os.pwrite(fd, data, 0)  # written first, so that a full disk says ENOSPC here
        os.ftruncate(fd, len(data))
        os.environ[LOCK_ENV] = f"{self.folder}|{_TOKEN}"

    def release(self) -> None:
        if self._fd is None:
            return
        import fcntl

        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None
        if os.environ.get(LOCK_ENV, "").startswith(f"{self.folder}|"):
            os.environ.pop(LOCK_ENV, None)

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def read_holder(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text() or "{}")
    except (OSError, ValueError):
        return {}


def describe_holder(info: dict) -> str:
    if not info:
        return "holder unknown"
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(info["started"])) if "started" in info else "?"
    command = f": {info['command']}" if info.get("command") else ""
    return f"pid {info.get('pid', '?')} on {info.get('host', '?')}, since {when}{command}"


def inherited_lock(folder: Path) -> bool:
    """True in a DDP child whose parent holds ``folder``'s lock (the same run); False in the
    holder itself and in unrelated processes."""
    value = os.environ.get(LOCK_ENV, "")
    held_folder, _, token = value.rpartition("|")
    if not held_folder or Path(held_folder) != Path(folder).resolve():
        return False
    holder = read_holder(Path(held_folder) / LOCK_FILE)
    return holder.get("token") == token and holder.get("pid") != os.getpid()


def launched_rank() -> int:
    """This process's global rank in a DDP world that a launcher outside Lightning started, one
    process per task (``srun`` under SLURM: ``SLURM_PROCID`` of ``SLURM_NTASKS`` > 1; ``torchrun``:
    ``RANK``); ``0`` for rank zero and for a process no such launcher started. Lightning's own DDP
    children are told apart by the lock they inherit (:func:`inherited_lock`)."""
    from lightning.pytorch.plugins.environments import SLURMEnvironment

    try:
        if SLURMEnvironment.detect() and int(os.environ.get("SLURM_NTASKS", "1")) > 1:
            return int(os.environ.get("SLURM_PROCID", "0"))
        if "RANK" in os.environ and int(os.environ.get("WORLD_SIZE", "1")) > 1:
            return int(os.environ["RANK"])
    except ValueError:
        return 0
    return 0


def run_member(folder: Path) -> bool:
    """True in a process that joins the run rank zero holds in ``folder`` (a DDP child Lightning
    started, or a non-zero rank of an ``srun``/``torchrun`` world): it takes no lock and writes none
    of the run's records (config, ``status.json``, results), which are rank zero's."""
    return inherited_lock(folder) or launched_rank() > 0


def holds_a_run(folder: Path) -> str | None:
    """What in ``folder`` shows that a depthbins run already lives there (``None`` if nothing).

    A start that failed before its first step (a bad ``ckpt_path=``, an empty data root, a missing
    calibration file: ``status.json`` says ``failed`` at no step, with no checkpoint and no metrics)
    left only depthbins' own records of that failure: it is no run, and the corrected command may
    take the folder."""
    checkpoints = folder / "checkpoints"
    has_checkpoints = checkpoints.is_dir() and any(checkpoints.glob("*.ckpt"))
    if not has_checkpoints and not (folder / "metrics.json").is_file() and _failed_before_training(folder / "status.json"):
        return None
    for marker in (".hydra/config.yaml", "status.json", "metrics.json"):
        if (folder / marker).is_file():
            return marker
    return "checkpoints/" if has_checkpoints else None


def _failed_before_training(status: Path) -> bool:
    """``status.json`` records a start that failed before its first step."""
    try:
        record = json.loads(status.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(record, dict) and record.get("status") == "failed" and not record.get("global_step")


def _fail(message: str) -> None:
    """Refuse before anything is written: the message on stderr, exit status 1."""
    print(f"depthbins: {message}", file=sys.stderr)
    sys.exit(1)


def _validate_first(config: DictConfig) -> None:
    """A new training run's config is validated before Hydra writes the directory, so a rejected
    value (``bins=0``) leaves no half-made run behind that would refuse the corrected command.
    Values that only resolve inside the job are validated there (``app/train.py``)."""
    from depthbins.config import ConfigError, validate

    try:
        validate(config)
    except ConfigError as err:
        _fail(f"{err}; nothing was written")
    except Exception:  # noqa: BLE001 - an interpolation that needs the running job: checked there
        return


def _take(folder: Path, occupied, advice: str) -> RunLock:
    """Lock ``folder`` or exit: held by a live process (named), or ``occupied()`` names what is
    already there. The holder record is written only once both checks pass."""
    from depthbins.files import describe_write_failure

    try:  # first the lock: a live holder is the more useful thing to name
        lock = RunLock(folder).acquire(claim=False)
    except RunLocked as err:
        _fail(str(err))
    except OSError as err:  # the first write of the run: a full disk or a read-only mount is said here, in words
        _fail(describe_write_failure(Path(folder) / LOCK_FILE, err) + "; nothing was written")
    marker = occupied()
    if marker is not None:
        lock.release()
        _fail(f"{folder} already holds a {'sweep' if marker == 'multirun.yaml' else 'run'} ({marker}); {advice}")
    try:
        lock.claim()
    except OSError as err:
        lock.release()
        _fail(describe_write_failure(lock.path, err) + "; nothing else was written")
    return lock


try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra < 1.1
    _HydraCallback = object


class RunDirCallback(_HydraCallback):
    """The Hydra side of the lock (see the module docstring)."""

    def __init__(self) -> None:
        self.run_lock: RunLock | None = None
        self.sweep_lock: RunLock | None = None
        self.job_lock: RunLock | None = None

    # single runs ---------------------------------------------------------------------------
    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        run_dir = Path(str(config.hydra.run.dir)).resolve()
        if OmegaConf.select(config, "hydra.runtime.choices.trainer", default=None) == "multinode" and not _under_slurm():
            _fail("trainer=multinode takes its nodes and devices from SLURM's environment (SLURM_NNODES, SLURM_NTASKS_PER_NODE): "
                  "start it with srun inside an allocation, or sweep with hydra/launcher=slurm; nothing was written")
        if inherited_lock(run_dir):
            return
        if launched_rank() > 0:  # rank zero of this srun/torchrun world checks, locks and records the run
            from omegaconf import read_write

            with read_write(config.hydra):
                config.hydra.output_subdir = None  # rank zero writes .hydra/; a second writer could tear the file it reads
            return
        resume = OmegaConf.select(config, "resume", default=None)
        if resume not in (None, "", "None", "null"):
            if not (Path(str(resume)) / ".hydra" / "config.yaml").is_file():
                _fail(f"resume={resume}: {Path(str(resume)) / '.hydra' / 'config.yaml'} is missing, so this is not a depthbins run "
                      "directory (resume= takes the folder that holds .hydra/, checkpoints/ and status.json); nothing was written")
            if Path(str(resume)).resolve() != run_dir:
                _fail(f"resume={resume} continues that run in its own directory, but hydra.run.dir={run_dir} names another; "
                      "drop hydra.run.dir (a resumed run keeps its directory, checkpoints and records); nothing was written")
        new_run = resume in (None, "", "None", "null") and OmegaConf.select(config, "task_name", default=None) == "train"
        if new_run:
            _validate_first(config)
        self.run_lock = _take(run_dir, lambda: holds_a_run(run_dir) if new_run else None,
                              f"a new run would overwrite its config and results. Continue it with resume={run_dir}, or choose another hydra.run.dir")

    def on_run_end(self, config: DictConfig, **kwargs) -> None:
        if self.run_lock is not None:
            self.run_lock.release()
            self.run_lock = None

    # multiruns -----------------------------------------------------------------------------
    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        from depthbins.app.launchers import check_launch

        problem = check_launch(config)
        if problem:
            _fail(f"{problem}; nothing was submitted")
        sweep_dir = Path(str(config.hydra.sweep.dir)).resolve()
        self.sweep_lock = _take(sweep_dir, lambda: "multirun.yaml" if (sweep_dir / "multirun.yaml").is_file() else None,
                                "a new sweep would overwrite its jobs. Choose another hydra.sweep.dir")

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        if self.sweep_lock is not None:
            self.sweep_lock.release()
            self.sweep_lock = None


def _under_slurm() -> bool:
    return all(os.environ.get(k) for k in ("SLURM_NNODES", "SLURM_NTASKS_PER_NODE"))


def lock_job_dir(job_dir: Path) -> RunLock | None:
    """The lock of a multirun job's directory (``None`` in a process that joins rank zero's run)."""
    if run_member(job_dir):
        return None
    return RunLock(job_dir).acquire()
