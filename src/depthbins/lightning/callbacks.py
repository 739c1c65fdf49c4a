"""Callbacks: dashboards (disparity, bins vs UD/SID, histograms, occupancy), fault injection."""

from __future__ import annotations

import os
import signal as signal_module
import time
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import default_collate

from depthbins.discretization import sid_bins, ud_bins
from depthbins.plots import colormap, disparity_histograms, figure_to_array, plot_disparity_histograms


def log_images(trainer: L.Trainer, images: dict[str, np.ndarray], step: int) -> None:
    """Send RGB arrays to every logger that takes images; without one, write PNGs to ``<run>/plots``."""
    from lightning.pytorch.loggers import TensorBoardLogger, WandbLogger

    sent = False
    for logger in trainer.loggers:
        if isinstance(logger, WandbLogger):
            import wandb

            # one panel per picture: frames and figures differ in size, which one list of images
            # cannot hold (wandb warned "Images sizes do not match" at every call)
            logger.log_metrics({key: wandb.Image(img, caption=key) for key, img in images.items()}, step=step)
            sent = True
        elif isinstance(logger, TensorBoardLogger):
            for key, img in images.items():
                logger.experiment.add_image(key, img, step, dataformats="HWC")
            sent = True
    if not sent and trainer.is_global_zero:
        import cv2

        out = Path(trainer.default_root_dir) / "plots"
        out.mkdir(parents=True, exist_ok=True)
        for key, img in images.items():
            cv2.imwrite(str(out / f"{key.replace('/', '_')}_{step:08d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


class DepthVisualizer(L.Callback):
    """Every ``every_n_steps`` training steps (and after each validation), for fixed validation frames:
    input + colour-mapped disparity; for discrete heads the bins against UD and SID (paper Fig. 5a),
    predicted vs ground-truth disparity histograms (Fig. 5b) and the bin occupancy."""

    def __init__(self, every_n_steps: int = 500, num_frames: int = 2):
        self.every_n_steps = every_n_steps
        self.num_frames = num_frames
        self._batch = None

    def _frames(self, trainer):
        if self._batch is None:
            dm = trainer.datamodule
            ds = getattr(dm, "val_set", None)
            if ds is None or len(ds) == 0:
                return None
            idx = np.linspace(0, len(ds) - 1, min(self.num_frames, len(ds))).astype(int)
            self._batch = default_collate([ds[int(i)] for i in idx])
        return self._batch

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.every_n_steps and trainer.global_step % self.every_n_steps == 0 and trainer.is_global_zero:
            self.render(trainer, pl_module)

    def on_validation_end(self, trainer, pl_module) -> None:
        if trainer.is_global_zero and not trainer.sanity_checking:
            self.render(trainer, pl_module)

    @torch.no_grad()
    def render(self, trainer, pl_module) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        batch = self._frames(trainer)
        if batch is None:
            return
        was_training = pl_module.training
        pl_module.eval()
        image = batch["target"][0].to(pl_module.device).float() / 255
        head = pl_module.depth_net(image, scales=(0,))[0]
        if was_training:
            pl_module.train()
        disp = head.disp[:, 0].cpu().numpy()
        images = {}
        for i in range(len(disp)):
            rgb = (image[i].permute(1, 2, 0).cpu().numpy() * 255).astype(np.uint8)
            images[f"disparity/{i}"] = np.concatenate([rgb, colormap(disp[i])], 0)
        scaled, _ = pl_module.depth_net.to_depth(head.disp)
        if "depth_gt" in batch:  # Fig. 5b: the prediction median-scaled to the ground truth, one axis for both
            hist = disparity_histograms(scaled[:, 0].cpu().numpy(), batch["depth_gt"][:, 0].numpy())
            images["histogram/disparity"] = figure_to_array(plot_disparity_histograms(hist))
        if head.bins is not None:
            N = head.bins.shape[1]
            bins = head.bins.flatten(2).mean(2) if head.bins.dim() == 4 else head.bins  # per-pixel bins: their mean over the image
            fig, ax = plt.subplots(figsize=(5, 3))
            n = np.arange(1, N + 1)
            ax.plot(n, ud_bins(N).numpy(), color="green", label="UD")
            ax.plot(n, sid_bins(N, pl_module.depth_net.depth_range).numpy(), color="red", label="SID")
            for i in range(len(disp)):
                ax.plot(n, bins[i].cpu().numpy(), label=f"model, frame {i}")
            ax.set_xlabel("bin n")
            ax.set_ylabel("representative value (normalised disparity)")
            ax.legend(fontsize=6)
            images["bins/representative_values"] = figure_to_array(fig)
            fig, ax = plt.subplots(figsize=(5, 3))
            occupancy = head.prob.mean(dim=(2, 3)).cpu().numpy()
            for i in range(len(disp)):
                ax.bar(n + (i - 0.5) * 0.4, occupancy[i], width=0.4, label=f"frame {i}")
            ax.axhline(1 / N, color="k", linewidth=0.8)
            ax.set_xlabel("bin n")
            ax.set_ylabel("mean probability")
            images["bins/occupancy"] = figure_to_array(fig)
        log_images(trainer, images, trainer.global_step)


class SignalAtStep(L.Callback):
    """Fault injection for the resume tests: send ``signal`` (a name: SIGKILL, SIGTERM, SIGINT,
    SIGUSR1) to this process once ``global_step`` reaches ``step`` — a real signal, delivered by the
    kernel like a scheduler's. After the step, before its checkpoint (checkpoint callbacks run last);
    ``during="validation"``: after the first batch of the first validation from that step on.
    It fires once per run directory (a marker file), so the resumed run, which has the same config,
    runs through. ``rank``: under DDP, only the process of that global rank is signalled (a
    scheduler's signal that reached one node); ``None``: every rank."""

    def __init__(self, step: int, signal: str = "SIGKILL", during: str = "train", rank: int | None = None):
        if during not in ("train", "validation"):
            raise ValueError(f"during={during!r}: must be train or validation")
        self.step = int(step)
        self.signal = getattr(signal_module, str(signal))
        self.during = during
        self.rank = None if rank is None else int(rank)

    def _fire(self, trainer) -> None:
        if self.rank is not None and trainer.global_rank != self.rank:
            return
        marker = Path(trainer.default_root_dir) / f".signalled_at_step_{self.step}"
        if trainer.global_step >= self.step and not marker.exists():
            marker.touch()
            os.kill(os.getpid(), self.signal)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.during == "train":
            self._fire(trainer)

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        if self.during == "validation" and batch_idx == 0 and not trainer.sanity_checking:  # the first of several batches
            self._fire(trainer)


class KillAtStep(SignalAtStep):
    """:class:`SignalAtStep` with SIGKILL."""

    def __init__(self, step: int):
        super().__init__(step, "SIGKILL")


class SlowSteps(L.Callback):
    """Sleeps ``seconds`` after every training step: a run whose steps take a known minimum time
    whatever the machine's load (the tests of time limits that the executor itself enforces)."""

    def __init__(self, seconds: float):
        self.seconds = float(seconds)

    def on_train_batch_end(self, *args) -> None:
        time.sleep(self.seconds)
