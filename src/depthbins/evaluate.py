"""Evaluating a trained checkpoint on a split with ``gt_depths.npz``."""

from __future__ import annotations

import time
from pathlib import Path

import hydra
import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from depthbins.config import ConfigError
from depthbins.data.errors import DataError
from depthbins.files import load_torch_file
from depthbins.app.results import format_table, write_metrics, write_per_image


def load_module(ckpt_path: str | Path, map_location="cpu"):
    """Rebuild the LightningModule a checkpoint was trained with and load its weights."""
    ckpt_path = Path(ckpt_path)
    if not ckpt_path.is_file():
        raise ConfigError(f"ckpt_path={str(ckpt_path)!r} does not exist")
    try:
        checkpoint = load_torch_file(ckpt_path, "checkpoint", map_location)  # never runs pickled code
    except DataError as err:
        raise ConfigError(str(err)) from None
    if "depthbins_config" not in checkpoint:
        raise ConfigError(f"{ckpt_path} was not written by depthbins-train (no 'depthbins_config' inside)")
    cfg = OmegaConf.create(checkpoint["depthbins_config"])
    OmegaConf.update(cfg, "model.depth_net.pretrained", False)  # the weights come from the checkpoint
    module = hydra.utils.instantiate(cfg.model)
    module.load_state_dict(checkpoint["state_dict"])
    module.hydra_config = checkpoint["depthbins_config"]
    return module.eval(), cfg


def evaluate_checkpoint(cfg: DictConfig) -> dict[str, float]:
    from depthbins.app.logs import single_log

    single_log()
    module, train_cfg = load_module(cfg.ckpt_path)
    overrides = [o.split("=")[0] for o in HydraConfig.get().overrides.task]
    if "data" in {o.lstrip("+~") for o in overrides}:  # data=<group>: that config as given
        data_cfg = cfg.data
    else:  # the checkpoint's data config, with any data.<key>=… overrides on top
        data_cfg = train_cfg.data
        for key in (o.lstrip("+~") for o in overrides if o.lstrip("+~").startswith("data.")):
            OmegaConf.update(data_cfg, key[len("data.") :], OmegaConf.select(cfg, key), force_add=True)
    data_cfg = OmegaConf.merge(data_cfg, {"num_workers": min(int(data_cfg.num_workers), 2), "persistent_workers": False, "synth": None})
    datamodule = hydra.utils.instantiate(data_cfg)
    trained = train_cfg.get("model", {})
    median = cfg.median_scaling if cfg.get("median_scaling") is not None else trained.get("eval_median_scaling", True)
    factor = cfg.scale_factor if cfg.get("scale_factor") is not None else trained.get("eval_scale_factor", 1.0)
    module.test_metric.median_scaling = bool(median)  # stereo-trained models: x5.4, no median scaling
    module.test_metric.scale_factor = float(factor)
    module.post_process = bool(cfg.post_process)
    module.fast_inference = bool(cfg.get("fast_inference", True))
    trainer = L.Trainer(accelerator="auto", devices=1, precision=cfg.get("precision", "32-true"), logger=False, enable_checkpointing=False, enable_progress_bar=True)
    t0 = time.perf_counter()
    trainer.test(module, datamodule=datamodule, verbose=False)
    seconds = time.perf_counter() - t0
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/")}
    print(f"\n{cfg.ckpt_path} on {data_cfg.split_dir} ({seconds:.1f} s):\n" + format_table(metrics))
    ckpt = Path(cfg.ckpt_path)
    out = ckpt.parent / f"{ckpt.stem}.eval"
    if (out / "metrics.json").exists():
        out = ckpt.parent / f"{ckpt.stem}.eval_{time.strftime('%Y%m%d_%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    write_metrics(out, metrics, {"ckpt_path": str(ckpt), "split_dir": str(data_cfg.split_dir), "seconds": seconds})
    write_per_image(out, module.test_per_image)
    print(f"wrote {out / 'metrics.json'} and metrics.csv")
    return metrics
