"""Validation of a composed run configuration, before anything expensive starts.

Every error names the offending key and says what is allowed.
"""

from __future__ import annotations

import math
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from depthbins.discretization import STRATEGIES
from depthbins.discretization.base import LOGITS_KERNELS


class ConfigError(ValueError):
    """A configuration value is invalid."""


_KNOWN_TARGETS = {f"{cls.__module__}.{cls.__name__}" for cls in STRATEGIES.values()} | {
    f"depthbins.discretization.{cls.__name__}" for cls in STRATEGIES.values()
}


#: Keys that configs of earlier versions carry and that choose nothing any more (how the step once
#: executed; conf/accel/ holds what is left of it): dropped when a checkpoint's or a run folder's config
#: is read back, so that their models rebuild.
RETIRED_KEYS = ("model.objective.staged_backward", "model.objective.keep_volumes",
                "model.objective.stage_images", "loss.staged_backward", "loss.keep_volumes", "loss.stage_images",
                "model.product_weight_grad", "accel.product_weight_grad")


def drop_retired(cfg: DictConfig) -> DictConfig:
    """``cfg`` without :data:`RETIRED_KEYS` (in place; returned)."""
    from omegaconf import open_dict

    for key in RETIRED_KEYS:
        node, _, leaf = key.rpartition(".")
        parent = OmegaConf.select(cfg, node, default=None)
        if isinstance(parent, DictConfig) and leaf in parent:
            with open_dict(parent):
                parent.pop(leaf)
    return cfg


def frame_offsets_problem(offsets, stereo: bool = False, sources_needed: bool = True) -> str | None:
    """The one rule for ``data.frame_offsets`` (Monodepth2's ``frame_ids``): distinct integers, 0
    (the target) first, and — for training (``sources_needed``) — at least one source frame unless
    stereo supplies it (``[0]`` with ``data.stereo=true`` is stereo-only training); a dataset that
    only reads frames may be asked for ``[0]`` alone. ``None`` when the offsets are fine."""
    offsets = list(offsets)
    if not all(isinstance(f, int) and not isinstance(f, bool) for f in offsets):
        return "must be integers"
    if not offsets or offsets[0] != 0:
        return "must start with 0 (the target frame), e.g. [0, -1, 1]"
    if len(set(offsets)) != len(offsets):
        return "must be distinct"
    if sources_needed and len(offsets) < 2 and not stereo:
        return "needs at least one source frame besides 0 (or data.stereo=true for stereo-only training)"
    return None


def validate(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` for the first invalid value of a training configuration."""
    seed = cfg.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed={seed!r}: the seed must be a non-negative integer")
    bins = cfg.get("bins")
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 2:
        raise ConfigError(f"bins={bins!r}: the number of bins must be an integer >= 2")
    tau = cfg.get("temperature")
    if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not 0 < float(tau) <= 1:
        raise ConfigError(f"temperature={tau!r}: tau must lie in (0, 1] (1 = no sharpening)")
    target = OmegaConf.select(cfg, "discretization._target_")
    if target not in _KNOWN_TARGETS:
        names = ", ".join(STRATEGIES)
        raise ConfigError(f"discretization._target_={target!r} is not a known strategy (choose discretization= one of {names})")
    kernel = OmegaConf.select(cfg, "discretization.logits_kernel", default=3)
    if kernel not in LOGITS_KERNELS or isinstance(kernel, bool):
        raise ConfigError(f"discretization.logits_kernel={kernel!r}: the logits convolution's kernel must be one of {LOGITS_KERNELS}")
    data = cfg.data
    for key in ("height", "width"):
        value = data.get(key)
        if not isinstance(value, int) or value <= 0 or value % 32:
            raise ConfigError(f"data.{key}={value!r}: the resolution must be a positive multiple of 32 (the encoder downsamples 5 times)")
    offsets = list(data.get("frame_offsets") or [])
    problem = frame_offsets_problem(offsets, bool(data.get("stereo", False)))
    if problem:
        raise ConfigError(f"data.frame_offsets={offsets!r}: {problem}")
    if not data.get("synth"):
        optional = ("split_dir",) if str(data.get("_target_", "")).endswith("FolderDataModule") else ()  # data=folder splits by sequence
        for key in ("root", "split_dir"):
            value = OmegaConf.select(data, key)
            if value is None and key in optional:
                continue
            if value is None or not Path(str(value)).exists():
                raise ConfigError(f"data.{key}={value!r} does not exist")
    layers = OmegaConf.select(cfg, "model.depth_net.num_layers")
    if layers not in (18, 34, 50):
        raise ConfigError(f"model.depth_net.num_layers={layers!r}: ResNet depth must be 18, 34 or 50")
    lr = OmegaConf.select(cfg, "model.optimizer.lr", default=None)
    if lr is not None and (isinstance(lr, bool) or not isinstance(lr, (int, float)) or not math.isfinite(lr) or lr <= 0):
        raise ConfigError(f"model.optimizer.lr={lr!r}: the learning rate must be a finite positive number")
    mode = OmegaConf.select(cfg, "guard.nonfinite", default="stop")
    if mode not in ("stop", "skip", "off"):
        raise ConfigError(f"guard.nonfinite={mode!r}: must be stop, skip or off")
    health = OmegaConf.select(cfg, "health.on_failure", default="warn")
    if health not in ("warn", "stop", "off"):
        raise ConfigError(f"health.on_failure={health!r}: must be warn, stop or off")
    batch = data.get("batch_size")
    if not isinstance(batch, int) or batch < 1:
        raise ConfigError(f"data.batch_size={batch!r}: must be a positive integer")
