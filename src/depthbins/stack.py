"""The one way to rebuild what a checkpoint was trained with: the LightningModule and its data.

``depthbins-eval``, ``depthbins-eval-pose``, ``depthbins-predict`` and the notebooks all start here::

    module, cfg = load_module("…/checkpoints/last.ckpt", post_process=True)
    datamodule = eval_datamodule(cfg)            # the checkpoint's data config, loader workers capped
    trainer.test(module, datamodule=datamodule)

Evaluation options are constructor arguments of the module (nothing is patched onto it afterwards);
``None`` means "what the checkpoint was trained with" (a stereo-trained model evaluates with
x5.4 and no median scaling).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from depthbins.config import ConfigError, drop_retired
from depthbins.errors import DataError
from depthbins.files import load_torch_file
from depthbins.safe_config import checked, for_evaluation


def load_module(ckpt_path: str | Path, map_location: Any = "cpu", *, post_process: bool = False, fast_inference: bool = True,
                median_scaling: bool | None = None, scale_factor: float | None = None, uncertainty: Any = "auto", save_predictions: bool = False,
                ensemble: Any = None, drop_samples: int | None = None):
    """Rebuild the LightningModule a checkpoint was trained with and load its weights.

    Args:
        ckpt_path: a ``depthbins-train`` checkpoint (full or weights-only); loaded with
            ``weights_only=True``, so a pickled object inside is refused, never run; its config is
            data (:mod:`depthbins.safe_config`): a ``_target_`` that is not depthbins' own is refused.
        post_process: Monodepth2's flip post-processing in ``test_step``.
        fast_inference: test and predict on a BatchNorm-folded, channels-last copy (same outputs
            to ~1e-6); ``False`` runs the plain network.
        median_scaling, scale_factor: the Eigen protocol's scaling; ``None`` keeps the trained values.
        uncertainty: the sources the test scores with AUSE/AURG (``auto``: the volume's, for a
            discrete head; ``none``; names, e.g. ``[entropy, post]``); see
            :mod:`depthbins.uncertainty.sources`.
        save_predictions: keep the test's disparities and uncertainty maps (``module.test_predictions``).
        ensemble: the other members of an ensemble (checkpoint paths; this one is the first) for the
            ``boot`` / ``snap`` sources; each loaded the same way and refused unless it has this
            checkpoint's head, bins, depth range, σ and resolution. ``None``: no ensemble.
        drop_samples: the ``drop`` source's passes (``None``: 8).

    Returns:
        ``(module in eval mode, the training config as a DictConfig)``.

    Example::

        module, cfg = load_module("logs/train/runs/<run>/checkpoints/last.ckpt")
        head = module.depth_net(images)[0]        # images (B, 3, H, W) in [0, 1]: scale 0's HeadOutput
        scaled, depth = module.depth_net.to_depth(head.disp)   # in the network's 0.1-100 range (scale-free when monocular)

    Raises:
        ConfigError: the file is missing, unsafe, corrupt or not written by ``depthbins-train``.
    """
    ckpt_path = Path(ckpt_path)
    if not ckpt_path.is_file():
        raise ConfigError(f"ckpt_path={str(ckpt_path)!r} does not exist")
    if ckpt_path.suffix.lower() == ".onnx":
        drop = "drop" in str(uncertainty)
        raise ConfigError(f"ckpt_path={str(ckpt_path)!r} is an exported ONNX model: evaluation and prediction read the depthbins-train checkpoint it "
                          "was exported from" + ("; and uncertainty=drop needs that checkpoint in any case: an exported graph runs without "
                                                  "dropout, so its passes cannot differ" if drop else ""))
    try:
        checkpoint = load_torch_file(ckpt_path, "checkpoint", map_location)  # never runs pickled code
    except DataError as err:
        raise ConfigError(str(err)) from None
    if "depthbins_config" not in checkpoint:
        raise ConfigError(f"{ckpt_path} was not written by depthbins-train (no 'depthbins_config' inside)")
    # data all the way down: no interpolation, no untrusted class, only the keys a rebuild needs, no folder to write
    cfg = drop_retired(for_evaluation(checked(checkpoint["depthbins_config"], str(ckpt_path), interpolations=False)))
    OmegaConf.update(cfg, "model.depth_net.pretrained", False)  # the weights come from the checkpoint
    options: dict[str, Any] = {"post_process": bool(post_process), "fast_inference": bool(fast_inference)}
    if median_scaling is not None:
        options["eval_median_scaling"] = bool(median_scaling)
    if scale_factor is not None:
        options["eval_scale_factor"] = float(scale_factor)
    if drop_samples is not None:
        options["drop_samples"] = int(drop_samples)
    module = hydra.utils.instantiate(cfg.model, **options, save_predictions=bool(save_predictions))
    if ensemble is not None:
        members = []
        for path in (OmegaConf.to_container(ensemble) if OmegaConf.is_config(ensemble) else list(ensemble)):
            member, member_cfg = load_module(path, map_location, fast_inference=False, uncertainty="none")
            size, own = (member_cfg.data.get("height"), member_cfg.data.get("width")), (cfg.data.get("height"), cfg.data.get("width"))
            if size != own:
                raise ConfigError(f"ensemble member {path} was trained at {size[0]}x{size[1]}, {ckpt_path} at {own[0]}x{own[1]}: an ensemble is of one model")
            members.append(member.depth_net)
        try:
            module.set_ensemble(members)
        except ValueError as err:
            raise ConfigError(f"{err} (ckpt_path={ckpt_path}, ensemble={[str(p) for p in ensemble]})") from None
    try:
        module.set_uncertainty(OmegaConf.to_container(uncertainty) if OmegaConf.is_config(uncertainty) else uncertainty)
    except ValueError as err:
        raise ConfigError(f"{err} ({ckpt_path})") from None
    load_weights(module, checkpoint, ckpt_path)
    module.hydra_config = OmegaConf.to_container(cfg)
    return module.eval(), cfg


def load_weights(module, checkpoint: Any, source: str | Path) -> None:
    """``module.load_state_dict(checkpoint["state_dict"])`` with an error that names the file and says
    what does not fit (missing, unexpected or differently shaped weights, a few of each named).

    Raises:
        ConfigError: no ``state_dict`` in the checkpoint, or weights that do not fit the module.
    """
    state = checkpoint.get("state_dict") if isinstance(checkpoint, dict) else None
    if not isinstance(state, dict):
        raise ConfigError(f"{source} holds no 'state_dict' (the weights): not a depthbins-train checkpoint, or a damaged one")

    def few(keys) -> str:
        keys = list(keys)
        return ", ".join(keys[:3]) + (f" and {len(keys) - 3} more" if len(keys) > 3 else "")

    own = module.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    shaped = [f"{k} {tuple(state[k].shape)} (the model's: {tuple(own[k].shape)})" for k in own
              if k in state and hasattr(state[k], "shape") and tuple(state[k].shape) != tuple(own[k].shape)]
    problems = [f"{len(missing)} missing ({few(missing)})" if missing else "", f"{len(unexpected)} unexpected ({few(unexpected)})" if unexpected else "",
                f"{len(shaped)} of another shape ({few(shaped)})" if shaped else ""]
    if any(problems):
        raise ConfigError(f"{source}: its weights do not fit the model its config builds: " + "; ".join(p for p in problems if p)
                          + ". Was it written by another version of depthbins, or edited?")
    module.load_state_dict(state)


def resolve_device(name: str):
    """``device=auto`` → CUDA when there is one, else the CPU; any other name as given."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def eval_datamodule(cfg: DictConfig, data: DictConfig | dict | None = None, max_workers: int = 2, source: str = "the checkpoint"):
    """The DataModule of ``data`` (default: the checkpoint config's ``cfg.data``) for evaluation:
    at most ``max_workers`` loader workers, none persistent, and no synthetic-data generation.
    The data config is checked like the model's (:func:`~depthbins.safe_config.checked`)."""
    data_cfg = checked(cfg.data if data is None else data, source, "data")  # a resolved copy
    workers = min(int(data_cfg.get("num_workers", 0)), max_workers)
    data_cfg = OmegaConf.merge(data_cfg, {"num_workers": workers, "persistent_workers": False, "synth": None})
    return hydra.utils.instantiate(data_cfg)


def compose_config(overrides=(), config_name: str = "train") -> DictConfig:
    """The config ``depthbins-train`` composes from ``conf/`` with these command-line overrides
    (``["discretization=addv", "bins=128", "accel.compile=true"]``), through Hydra's compose API —
    for benchmarks and studies, which set their models up as the jobs do rather than by hand."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from depthbins.safe_config import find_config_dir

    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(find_config_dir()), version_base=None):
        return compose(config_name=config_name, overrides=list(overrides))


def build_model(overrides=()):
    """The :class:`~depthbins.model.DepthPoseModel` (depth net, pose net, objective) of the
    training job's config with ``overrides`` (see :func:`compose_config`)."""
    cfg = compose_config(overrides)
    return hydra.utils.instantiate(cfg.model).model


def load_teacher(objective, student_range=None, height: int | None = None, width: int | None = None):
    """Read a Self-Teaching objective's teacher (``loss.teacher``, ``trained_uncertainty=self``)
    through :func:`load_module` — a pickle or a foreign ``_target_`` in it is refused, never run —
    and hand its frozen depth net to the objective, which checks it against the student's depth
    range and resolution (:meth:`~depthbins.losses.likelihood.SelfTeachingObjective.set_teacher`).
    ``ConfigError`` naming ``loss.teacher`` for a missing or unusable file."""
    from depthbins.networks.inference import inference_copy

    path = Path(objective.teacher_path)
    if not path.is_file():
        raise ConfigError(f"loss.teacher={str(path)!r} does not exist")
    try:
        module, cfg = load_module(path, uncertainty="none")
    except ConfigError as err:
        raise ConfigError(f"loss.teacher: {err}") from None
    objective.set_teacher(inference_copy(module.depth_net, channels_last=False), (cfg.data.height, cfg.data.width), student_range, height, width)
    return objective
