"""Resuming a run: its own config with the command line's ``key=value`` overrides, and the newest
checkpoint that is intact.

- The run's saved ``.hydra/config.yaml`` is the config. Each override on the resume command line is
  taken *as Hydra parsed it* for this invocation (``model.optimizer.lr=1e-4`` is the float 1e-4,
  ``'trainer.max_epochs=30'`` an int, ``~key`` deletes), so a resume reads values exactly as a new
  run would.
- Overrides that would make it a different run are refused: switching a config group
  (``discretization=ud``), or changing what the trained weights or a step *are* — :data:`IDENTITY_KEYS`
  (the heads, the depth range, the resolution, the seed …). Start a new run from its weights with
  ``ckpt_path=<file>`` instead. Restating the run's own value (``data=kitti`` for a run composed
  with it, ``bins=32`` for a 32-bin run) is accepted, so the original command with ``resume=``
  appended works.
- The overrides of every earlier resume are part of the run: each checkpoint records the list it
  was trained under (``depthbins_resume_overrides``, next to ``depthbins_config``, the config that
  actually trained), and the next resume applies them before its own — a run extended to
  ``trainer.max_steps=8`` and stopped at step 7 continues to 8 on a plain ``resume=``.
- Overrides of the optimiser or the scheduler (``model.optimizer.lr=…``, ``model.scheduler.milestones=…``)
  would be silently undone by the restored optimiser/scheduler state; they are applied *after* the
  restore by :class:`ApplyResumeOverrides` (the learning rate keeps the scheduler's progress: a
  rate already decayed ×0.1 stays ×0.1 of the new base rate), and logged.
- The checkpoint: among ``checkpoints/*.ckpt``, the full-state files (``last.ckpt``, step files —
  not the weights-only epoch files) that load; the one with the highest step (then the newest). A
  truncated or unreadable newer file is skipped and reported.
"""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path
from typing import Any

import lightning as L
from omegaconf import DictConfig, OmegaConf, open_dict

from depthbins.config import ConfigError
from depthbins.errors import DataError
from depthbins.files import load_torch_file

log = logging.getLogger("depthbins")

#: Keys whose change would make a resumed run a different run (model, data geometry, seed).
IDENTITY_KEYS = ("bins", "temperature", "seed", "min_depth", "max_depth", "discretization", "supervision", "model.depth_net",
                 "model.pose_net", "model.frame_offsets", "model.stereo", "model.objective.min_depth", "model.objective.max_depth",
                 "loss.min_depth", "loss.max_depth", "data.frame_offsets", "data.stereo", "data.height", "data.width", "data.batch_size")
#: The key under which a checkpoint records the resume overrides it was trained under.
RECORD_KEY = "depthbins_resume_overrides"
_MISSING = object()
#: Keys restored from the checkpoint's state, applied again after the restore.
RESTORED_PREFIXES = {"model.optimizer.": "optimizer", "model.scheduler.": "scheduler"}


def _is_identity(key: str) -> bool:
    return any(key == k or key.startswith(k + ".") for k in IDENTITY_KEYS)


def _run_choices(run_dir: Path) -> dict[str, Any]:
    """The config-group choices the run was composed with (``.hydra/hydra.yaml``)."""
    path = run_dir / ".hydra" / "hydra.yaml"
    try:
        return dict(OmegaConf.to_container(OmegaConf.load(path).hydra.runtime.choices))
    except Exception:  # an older or damaged record: no group can be restated
        return {}


def _current(config: DictConfig, key: str) -> Any:
    """The run's resolved value of ``key`` (:data:`_MISSING` if it has none or it cannot be resolved)."""
    try:
        value = OmegaConf.select(config, key, default=_MISSING, throw_on_missing=True)
        return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
    except Exception:
        return _MISSING


def _apply(config: DictConfig, key: str, value: Any = None, delete: bool = False) -> None:
    if delete:
        node, _, leaf = key.rpartition(".")
        parent = OmegaConf.select(config, node) if node else config
        if isinstance(parent, DictConfig) and leaf in parent:
            with open_dict(parent):
                parent.pop(leaf)
        return
    OmegaConf.update(config, key, value, force_add=True)


def resume_config(cfg: DictConfig, run_dir: Path, overrides: list[str], earlier: list[dict] | None = None
                  ) -> tuple[DictConfig, dict[str, dict[str, Any]], list[dict]]:
    """``(config, restored overrides, the run's override record)`` of a resumed run.

    Args:
        cfg: this invocation's composed config (it holds every override's parsed value).
        run_dir: the run directory (``resume=``).
        overrides: this invocation's task overrides (``HydraConfig.get().overrides.task``).
        earlier: the record of the earlier resumes (:func:`resume_record` of the checkpoint resumed
            from), applied first.

    Returns:
        The run's config with the earlier and these overrides applied; the optimiser and scheduler
        keys of *these* overrides for :class:`ApplyResumeOverrides`, as
        ``{"optimizer": {...}, "scheduler": {...}}`` (earlier ones are in the restored state
        already); and the record to store in the next checkpoints, earlier ones first, as
        ``[{"key": …, "value": …} | {"key": …, "delete": True}, …]``.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    saved = run_dir / ".hydra" / "config.yaml"
    if not saved.is_file():
        raise ConfigError(f"resume={run_dir}: {saved} is missing, so this is not a depthbins run directory")
    original = OmegaConf.load(saved)
    record = [dict(item) for item in (earlier or []) if isinstance(item, dict) and isinstance(item.get("key"), str)]
    for item in record:
        _apply(original, item["key"], item.get("value"), bool(item.get("delete")))
    choices = _run_choices(run_dir)
    restored: dict[str, dict[str, Any]] = {"optimizer": {}, "scheduler": {}}
    for override in OverridesParser.create().parse_overrides(list(overrides)):
        key = override.key_or_group
        if key == "resume" or key.startswith("hydra") or key.startswith("hydra/"):
            continue
        if "/" in key or override.package is not None or key in choices or isinstance(OmegaConf.select(original, key, default=None), DictConfig):
            if key in choices and override.package is None and not override.is_delete() and str(override.value()) == str(choices[key]):
                continue  # the run's own group choice, restated
            raise ConfigError(f"resume: cannot switch the config group {key!r} of an existing run (it was composed with "
                              f"{key}={choices.get(key, '?')}); only key=value overrides "
                              "(start a new run from its weights with ckpt_path=<checkpoint> instead)")
        value = None
        if not override.is_delete():
            value = OmegaConf.select(cfg, key, throw_on_missing=False)
            value = OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
        if _is_identity(key):
            if not override.is_delete() and _current(original, key) == value:
                continue  # the run's own value, restated
            raise ConfigError(f"resume: {key} is part of what the run is (its model, data or seed; the run has "
                              f"{key}={_current(original, key) if _current(original, key) is not _MISSING else '<unset>'}) and cannot "
                              "change on resume; start a new run from its weights with ckpt_path=<checkpoint> instead")
        if override.is_delete():
            _apply(original, key, delete=True)
            record.append({"key": key, "delete": True})
            continue
        for prefix, section in RESTORED_PREFIXES.items():
            if key.startswith(prefix):
                name = key[len(prefix):]
                if name.startswith("_") or "." in name:
                    raise ConfigError(f"resume: {key} cannot change on resume (the {section} is restored from the checkpoint)")
                restored[section][name] = value
        _apply(original, key, value)
        record.append({"key": key, "value": value})
    with open_dict(original):
        original.resume = str(run_dir)
    return original, restored, record


def resume_record(ckpt_path: Path | None) -> list[dict]:
    """The override record a checkpoint was trained under (empty for a run never resumed)."""
    if ckpt_path is None:
        return []
    try:
        record = load_torch_file(ckpt_path, "checkpoint", mmap=True).get(RECORD_KEY) or []
    except DataError:
        return []
    return [item for item in record if isinstance(item, dict)] if isinstance(record, list) else []


def is_full_state(checkpoint: dict) -> bool:
    return "loops" in checkpoint and "optimizer_states" in checkpoint and "state_dict" in checkpoint


def find_resume_checkpoint(run_dir: Path) -> tuple[Path | None, list[str]]:
    """The newest intact full-state checkpoint of a run and notes on every file passed over."""
    folder = Path(run_dir) / "checkpoints"
    files = sorted((p for p in folder.glob("*.ckpt") if not p.name.startswith(".")), key=lambda p: p.stat().st_mtime_ns, reverse=True) if folder.is_dir() else []
    notes, best = [], None
    for path in files:
        try:
            ckpt = load_torch_file(path, "checkpoint", mmap=True)
        except DataError as err:
            notes.append(f"skipped {path.name}: {str(err).split(': ', 1)[-1]}")
            continue
        if not is_full_state(ckpt):
            continue  # weights-only epoch files are for evaluation
        key = (int(ckpt.get("global_step", -1)), path.stat().st_mtime_ns)
        if best is None or key > best[0]:
            best = (key, path)
    return (best[1] if best else None), notes


class ApplyResumeOverrides(L.Callback):
    """Re-applies optimiser/scheduler overrides after Lightning restored their state."""

    def __init__(self, optimizer: dict[str, Any] | None = None, scheduler: dict[str, Any] | None = None):
        self.optimizer = dict(optimizer or {})
        self.scheduler = dict(scheduler or {})

    def on_train_start(self, trainer, pl_module) -> None:
        if not (self.optimizer or self.scheduler):
            return
        optimizer = trainer.optimizers[0]
        schedulers = [c.scheduler for c in trainer.lr_scheduler_configs]
        for name, value in self.optimizer.items():
            for group in optimizer.param_groups:
                if name not in group:
                    raise ConfigError(f"resume: model.optimizer.{name} is not a setting of {type(optimizer).__name__}")
                if name == "lr":
                    base = group.get("initial_lr", group["lr"])
                    factor = group["lr"] / base if base else 1.0
                    group["initial_lr"] = float(value)
                    group["lr"] = float(value) * factor
                else:
                    group[name] = tuple(value) if isinstance(group[name], tuple) else value
            if name == "lr":
                for s in schedulers:
                    if hasattr(s, "base_lrs"):
                        s.base_lrs = [float(value)] * len(s.base_lrs)
                        s._last_lr = [g["lr"] for g in optimizer.param_groups]
            log.info("resume: model.optimizer.%s=%s applied to the restored optimiser (lr now %s)", name, value, [g["lr"] for g in optimizer.param_groups])
        for name, value in self.scheduler.items():
            for s in schedulers:
                if not hasattr(s, name):
                    raise ConfigError(f"resume: model.scheduler.{name} is not a setting of {type(s).__name__}")
                setattr(s, name, Counter(value) if name == "milestones" else value)
            log.info("resume: model.scheduler.%s=%s applied to the restored scheduler", name, value)
