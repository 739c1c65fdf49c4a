"""Evaluating a trained checkpoint on a split with ``gt_depths.npz``."""

from __future__ import annotations

import time
from pathlib import Path

import lightning as L
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from depthbins.app.results import format_table, output_dir, format_uncertainty_table, write_metrics, write_per_image, write_predictions, write_sparsification_plot
from depthbins.stack import eval_datamodule, load_module

__all__ = ["evaluate_checkpoint", "load_module"]


def evaluate_checkpoint(cfg: DictConfig) -> dict[str, float]:
    from depthbins.app.logs import single_log

    single_log()
    module, train_cfg = load_module(cfg.ckpt_path, post_process=bool(cfg.post_process), fast_inference=bool(cfg.get("fast_inference", True)),
                                    median_scaling=cfg.get("median_scaling"), scale_factor=cfg.get("scale_factor"),
                                    uncertainty=cfg.get("uncertainty", "auto"), save_predictions=bool(cfg.get("save_predictions", False)))
    overrides = [o.split("=")[0] for o in HydraConfig.get().overrides.task]
    if "data" in {o.lstrip("+~") for o in overrides}:  # data=<group>: that config as given
        data_cfg = cfg.data
    else:  # the checkpoint's data config, with any data.<key>=… overrides on top
        data_cfg = train_cfg.data
        for key in (o.lstrip("+~") for o in overrides if o.lstrip("+~").startswith("data.")):
            OmegaConf.update(data_cfg, key[len("data.") :], OmegaConf.select(cfg, key), force_add=True)
    datamodule = eval_datamodule(train_cfg, data_cfg)
    trainer = L.Trainer(accelerator="auto", devices=1, precision=cfg.get("precision", "32-true"), logger=False, enable_checkpointing=False, enable_progress_bar=True)
    t0 = time.perf_counter()
    trainer.test(module, datamodule=datamodule, verbose=False)
    seconds = time.perf_counter() - t0
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/")}
    sources = module.uncertainty_sources
    print(f"\n{cfg.ckpt_path} on {data_cfg.split_dir} ({seconds:.1f} s):\n" + format_table(metrics)
          + (f"\n\nUncertainty ({', '.join(sources)}):\n" + format_uncertainty_table(metrics, sources) if sources else ""))
    ckpt = Path(cfg.ckpt_path)
    out = output_dir(ckpt, "eval")
    extra = {"ckpt_path": str(ckpt), "split_dir": str(data_cfg.split_dir), "seconds": seconds, "uncertainty": list(sources),
             "post_process": bool(cfg.post_process)}
    write_metrics(out, metrics, extra)
    write_per_image(out, module.test_per_image, module.test_uncertainty, sources)
    written = ["metrics.json", "metrics.csv", "per_image.csv"]
    if sources and module.test_uncertainty is not None:
        written.append(write_sparsification_plot(out, module.test_uncertainty[0], sources, f"{ckpt.name}: sparsification").name)
    if module.test_predictions is not None:
        written += [p.name for p in write_predictions(out, module.test_predictions)]
    print(f"wrote {', '.join(written)} to {out}")
    return metrics
