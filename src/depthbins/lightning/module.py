"""The LightningModule: wires depth net, pose net and the objective; logs; builds optimisers.

It computes nothing the paper names — the step is :class:`~depthbins.model.DepthPoseModel`, the
losses live in :mod:`depthbins.losses`, the metric in :mod:`depthbins.metrics`.

Reproducibility: every random draw of a training step (colour jitter, the auto-mask's tie-breaking
noise) comes from a generator seeded by ``(seed, rank, global_step)``, so a run resumed from a
checkpoint draws exactly what the uninterrupted run drew, independently of what ran before.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence

import lightning as L
import numpy as np
import torch
from torch import Tensor

from depthbins.data.augment import FrameColorJitter
from depthbins.uncertainty.sources import (Trained, UncertaintyInputs, calibrated, compute_sources, distributions, needs_flip, needs_samples,
                                                  resolve_sources)
from depthbins.lightning.guard import NonFiniteGuard
from depthbins.losses.objective import SelfSupervisedObjective
from depthbins.metrics.depth_errors import batch_post_process_disparity
from depthbins.metrics.eigen_metric import EigenDepthMetric
from depthbins.model import DepthPoseModel
from depthbins.networks.depth_net import DepthNet, PoseNet
from depthbins.networks.inference import inference_copy


def step_seed(seed: int, rank: int, step: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(rank), int(step)]).generate_state(1)[0])


class DepthModule(L.LightningModule):
    """The LightningModule: depth and pose networks, the objective, the optimiser, and the val/test/predict steps.

    Args:
        depth_net, pose_net, objective: the networks and the loss (built by Hydra).
        optimizer: ``params -> Optimizer`` (Adam, lr 1e-4); scheduler: ``optimizer -> LRScheduler`` or
            ``None`` (MultiStepLR at epoch 15, ×0.1).
        step_lr_at_epoch_start: reproduce Monodepth2 on current torch, which calls ``scheduler.step()``
            at the start of each epoch and so drops the LR one epoch early (after 14 of 20).
        augment: colour jitter for the networks' inputs (``None`` disables it).
        frame_offsets: ``[0, -1, 1]``.
        monitor_every_n_steps: how often the gradient-free monitors (L_u^(i)) are computed.
        guard: the non-finite guard (:mod:`depthbins.lightning.guard`); ``None`` checks nothing.
        channels_last: train both networks on channels-last tensors (see :class:`~depthbins.model.DepthPoseModel`).
        staging: how the training step's backward is scheduled (:mod:`depthbins.staging`, ``accel.staging``).
        compile: the discrete heads' softmax and soft-argmax through ``torch.compile`` in training (``accel.compile``).
        stereo: the batches carry the other camera's frame as the last source (``data.stereo``).
        eval_median_scaling, eval_scale_factor: the Eigen protocol's scaling of val/test predictions.
        metric: the depth is in metres (trained with velocity supervision, ``supervision=mv``): stored
            in the checkpoint's hyper-parameters; ``depthbins-eval`` then evaluates without median
            scaling and ``depthbins-predict`` writes metres.
        post_process: Monodepth2's flip post-processing in ``test_step`` (``depthbins-eval post_process=true``).
        fast_inference: test/predict on an :func:`~depthbins.networks.inference.inference_copy`
            (``depthbins-eval fast_inference=false`` runs the plain network).
        uncertainty: the uncertainty sources the test scores with AUSE/AURG
            (:mod:`~depthbins.uncertainty.sources`): ``auto`` (the volume's sources for a
            discrete head, none for the continuous one), ``none``, or names; see :meth:`set_uncertainty`.
        save_predictions: keep the test's scaled disparities and uncertainty maps in
            ``test_predictions`` (``depthbins-eval save_predictions=true`` writes them).
        drop_samples: the passes of the ``drop`` source (Monte Carlo dropout; Poggi et al. take 8),
            their masks seeded by ``(seed, the batch's position in the run)``: an evaluation repeats.

    An ensemble (the ``boot`` / ``snap`` sources) is given after construction, :meth:`set_ensemble`.
    """

    def __init__(
        self,
        depth_net: DepthNet,
        pose_net: PoseNet,
        objective: SelfSupervisedObjective,
        optimizer: Callable,
        scheduler: Callable | None = None,
        step_lr_at_epoch_start: bool = False,
        augment: FrameColorJitter | None = None,
        frame_offsets: Sequence[int] = (0, -1, 1),
        seed: int = 0,
        monitor_every_n_steps: int = 50,
        eval_median_scaling: bool = True,
        eval_scale_factor: float = 1.0,
        guard: NonFiniteGuard | None = None,
        channels_last: bool = False,
        staging: str = "off",
        compile: bool = False,
        stereo: bool = False,
        post_process: bool = False,
        fast_inference: bool = True,
        uncertainty: str | Sequence[str] | None = "auto",
        save_predictions: bool = False,
        metric: bool = False,
        drop_samples: int = 8,
    ):
        super().__init__()
        if int(drop_samples) < 1:
            raise ValueError(f"drop_samples must be >= 1, got {drop_samples}")
        self.drop_samples = int(drop_samples)
        self.ensemble: list | None = None  # the other members' depth nets (set_ensemble); not submodules
        self._drop_calls = 0  # the drop source's batches so far in this test run: its masks' seeds
        self.metric = bool(metric)
        # plain Python values only: checkpoints must load with torch.load(weights_only=True)
        frame_offsets = [int(f) for f in frame_offsets]
        self.model = DepthPoseModel(depth_net, pose_net, objective, frame_offsets, channels_last=channels_last, stereo=stereo, staging=staging,
                                    compile=compile)
        self.augment = augment
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.step_lr_at_epoch_start = step_lr_at_epoch_start
        self.seed = seed
        self.monitor_every_n_steps = monitor_every_n_steps
        self.guard = guard
        self._skip_update = False
        self.last_health: dict | None = None  # health numbers of the last logging step
        self.val_metric = EigenDepthMetric(eval_median_scaling, eval_scale_factor, also_median=metric)
        self._eval_scaling = (eval_median_scaling, eval_scale_factor)
        self.save_predictions = bool(save_predictions)
        self.test_predictions: tuple[Tensor, Tensor, dict[str, Tensor]] | None = None  # (indices, disps, {source: maps})
        self._kept: list = []
        self.test_per_image: tuple[Tensor, Tensor] | None = None  # (indices, errors) of the last test run
        self.test_uncertainty: tuple | None = None  # (mean curves, indices, per-image AUSE/AURG) of the last test run
        self.hydra_config: dict | None = None  # set by the entry point; stored in checkpoints
        self.resume_overrides: list[dict] = []  # the resume overrides the run trains under (app/resume.py)
        self.post_process = post_process
        self.fast_inference = fast_inference
        self.set_uncertainty(uncertainty)
        self.save_hyperparameters(ignore=["depth_net", "pose_net", "objective", "optimizer", "scheduler", "augment", "guard", "uncertainty", "save_predictions"])

    def set_uncertainty(self, requested: str | Sequence[str] | None) -> tuple[str, ...]:
        """Choose the sources the test scores (``ValueError`` names an unknown one, or a volume
        source asked of the continuous head with the sources it has) and rebuild the test metric."""
        head = self.depth_net.decoder.head(0)
        names = resolve_sources(requested, getattr(head, "num_bins", None) is not None, f"the {type(head).__name__}", self.trained_uncertainty())
        if needs_samples(names) == "dropout" and not self.depth_net.decoder.dropout:
            import logging

            logging.getLogger(__name__).warning("uncertainty=drop on a model trained without dropout (model.depth_net.dropout=0): its passes agree, the source is 0")
        self.uncertainty_sources = names
        self.test_metric = EigenDepthMetric(*self._eval_scaling, per_image=True, uncertainty_sources=names, also_median=True,
                                            calibration_sources=calibrated(names))
        return names

    def trained_uncertainty(self) -> Trained:
        """What this model offers beyond its head's volume: the σ it was trained with (``log``:
        ``loss.log_likelihood``; ``self``: a Self-Teaching student), its dropout, the ensemble given."""
        sigma = None
        if self.depth_net.decoder.sigma is not None:
            sigma = "self" if self.model.teaching else "log" if getattr(self.model.objective, "log_likelihood", False) else None
        return Trained(sigma=sigma, dropout=self.depth_net.decoder.dropout, ensemble=None if self.ensemble is None else 1 + len(self.ensemble))

    def set_ensemble(self, members: Sequence[DepthNet] | None) -> None:
        """The ensemble's other members (their depth nets; this module's own is the first), or
        ``None``; call :meth:`set_uncertainty` afterwards. Each must match this net's head, bin
        count, depth range and σ (``ValueError`` naming the member's position otherwise)."""
        if members is not None:
            own = self._signature(self.depth_net)
            for i, net in enumerate(members, start=2):
                if self._signature(net) != own:
                    raise ValueError(f"ensemble member {i} is {self._describe(net)}, the first {self._describe(self.depth_net)}: "
                                     "an ensemble is of one model (seeds or snapshots)")
            members = [inference_copy(net) if self.fast_inference else net.eval() for net in members]
        self.ensemble = None if members is None else list(members)

    @staticmethod
    def _signature(net: DepthNet) -> tuple:
        head = net.decoder.head(0)
        return type(head).__name__, getattr(head, "num_bins", None), net.min_depth, net.max_depth, net.decoder.sigma

    @classmethod
    def _describe(cls, net: DepthNet) -> str:
        name, bins, lo, hi, sigma = cls._signature(net)
        return f"a {name}" + (f" of {bins} bins" if bins else "") + f" over {lo:g}-{hi:g} m" + (f" with σ ({sigma})" if sigma else "")

    # ------------------------------------------------------------------ helpers
    @property
    def depth_net(self) -> DepthNet:
        return self.model.depth_net

    @property
    def temperature(self) -> float | None:
        return getattr(self.depth_net.decoder.head(0), "temperature", None)

    @contextlib.contextmanager
    def step_rng(self):
        """Seed every random draw of this step by (seed, rank, global_step); restore afterwards."""
        devices = [self.device] if self.device.type == "cuda" else []
        with torch.random.fork_rng(devices=devices):
            torch.manual_seed(step_seed(self.seed, self.global_rank, self.global_step))
            yield

    @staticmethod
    def unpack(batch: dict) -> tuple[list[Tensor], list[Tensor], list[Tensor]]:
        target = [t.float().div_(255) for t in batch["target"]]
        sources = [s.float().div_(255) for s in batch["sources"]]
        K = [batch["K"][:, s] for s in range(batch["K"].shape[1])]
        return target, sources, K

    def inference_net(self) -> DepthNet:
        """The depth net that tests and predictions run: with ``fast_inference`` an
        :func:`~depthbins.networks.inference.inference_copy` (same outputs, BatchNorm folded,
        channels-last), made on first use and dropped at the start and end of each test/predict run
        so that it never outlives the weights it was copied from; otherwise the net itself."""
        if not self.fast_inference:
            return self.depth_net
        net = self.__dict__.get("_inference_net")
        if net is None:
            net = inference_copy(self.depth_net)
            object.__setattr__(self, "_inference_net", net)  # not a submodule: not in the state dict
        return net

    def drop_inference_net(self) -> None:
        self.__dict__.pop("_inference_net", None)

    def predict_disp(self, image: Tensor) -> Tensor:
        """Normalised disparity at scale 0, ``(B, 1, H, W)``, for a float image in [0, 1]."""
        return self.inference_net()(image, scales=(0,))[0].disp

    # ------------------------------------------------------------------ steps
    def _agree(self, ok: bool) -> bool:
        """All ranks go on only if every rank may (a no-op on one device)."""
        return bool(self.trainer.strategy.reduce_boolean_decision(ok, all=True)) if self.trainer.world_size > 1 else ok

    def _skip_step(self) -> Tensor | None:
        """Drop this step's update: no backward at all on one device; under DDP (where every rank
        must run the backward) a zero loss, whose gradients are then discarded before the update."""
        if self.trainer.world_size == 1:
            return None
        self._skip_update = True
        return sum(p.sum() for p in self.model.parameters() if p.requires_grad) * 0.0

    def monitors_at(self, step: int) -> bool:
        """Whether the step computes the monitors: on the steps whose logs Lightning writes (it writes
        when ``(step + 1) % log_every_n_steps == 0``; computed at ``step % n == 0`` they reached the
        dashboard n − 1 steps stale)."""
        return self.monitor_every_n_steps > 0 and (int(step) + 1) % self.monitor_every_n_steps == 0

    def training_step(self, batch: dict, batch_idx: int) -> Tensor | None:
        target, sources, K = self.unpack(batch)
        monitors = self.monitors_at(self.global_step)
        with self.step_rng():
            frames = torch.cat([target[0][:, None], sources[0]], 1)
            seen = self.augment(frames) if self.augment is not None else frames
            out = self.model(target, sources, K, seen[:, 0], seen[:, 1:], monitors=monitors, step=self.global_step, stereo_T=batch.get("stereo_T"),
                             distance=batch.get("distance"))
        terms = {k: v for k, v in out.losses.terms.items() if not k.startswith("grid_nonfinite/")}
        if self.guard is not None and not self.guard.check_loss(out.losses.loss, out.losses.terms, self.global_step, self.model.named_parameters(), self._agree):
            return self._skip_step()
        B = target[0].shape[0]
        self.log("train/loss", out.losses.loss, prog_bar=True, batch_size=B)
        self.log_dict({f"train/{k}": v for k, v in terms.items()}, batch_size=B)
        if self.guard is not None and self.guard.skipped:
            self.log("train/skipped_steps", float(self.guard.skipped), batch_size=B)
        if self.temperature is not None:
            self.log("train/temperature", float(self.temperature), batch_size=B)
        if monitors:  # volume and disparity health (depthbins.metrics.health), read by the HealthMonitor
            stats = out.health
            self.last_health = {"step": self.global_step, "num_bins": getattr(self.depth_net.decoder.head(0), "num_bins", None), **stats}
            self.log_dict({f"health/{k}": v for k, v in stats.items()}, batch_size=B)
        return out.losses.loss

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        target, sources, K = self.unpack(batch)
        with self.step_rng():
            out = self.model(target, sources, K, target[0], sources[0], stereo_T=batch.get("stereo_T"), distance=batch.get("distance"))
        B = target[0].shape[0]
        self.log("val/loss", out.losses.loss, prog_bar=True, batch_size=B, sync_dist=True)
        # the photometric loss and a constant-depth predictor's: what validation says without depth ground truth
        # (a Self-Teaching student has no photometric term: its val/loss is the teacher's log-likelihood)
        photometric = "photometric/0" in out.losses.terms
        if photometric:
            self.log("val/photometric", out.losses.terms["photometric/0"], batch_size=B, sync_dist=True)
        for name in ("velocity", "translation_ratio", "metres_per_unit"):  # with recorded motion (data.motion): how metric the poses are
            if name in out.losses.terms:
                self.log(f"val/{name}", out.losses.terms[name], batch_size=B, sync_dist=True)
        if "depth_gt" not in batch and photometric:
            const = self.model.objective.constant_depth_photometric(out.heads[0].disp, target, sources, out.T, K)
            self.log("val/const_photometric", const, batch_size=B, sync_dist=True)
        if "depth_gt" in batch:
            scaled, _ = self.depth_net.to_depth(out.heads[0].disp)
            self.val_metric.update(scaled, batch["depth_gt"])

    def on_validation_epoch_end(self) -> None:
        if self.val_metric.update_count:
            # compute() has already reduced across ranks, so every rank holds the same values;
            # sync_dist=True averages equal numbers (a no-op) and keeps Lightning's DDP warning quiet.
            self.log_dict({f"val/{k}": v.float() for k, v in self.val_metric.compute().items()}, sync_dist=True)
        self.val_metric.reset()
        tracked = self.model.objective.motion_scale
        if tracked is not None and tracked.settle() is not None:  # the scale of the weights as they are (losses/velocity.py)
            self.log("val/metres_per_unit_settled", tracked.scale, sync_dist=True)

    @torch.no_grad()
    def predict_with_uncertainty(self, image: Tensor, names: Sequence[str], post_process: bool = False) -> tuple[Tensor, dict[str, Tensor], dict]:
        """What evaluation and prediction read of one batch ``image (B, 3, H, W)`` in [0, 1]:
        ``(scaled disparity (B, 1, h, w) as scored, {source: (B, 1, h, w)}, {source: Distribution}``
        for the calibrated ones). With ``drop`` or an ensemble the scored disparity is the passes'
        mean; with ``post_process`` Monodepth2's blend with the mirrored pass."""
        net = self.inference_net()
        out = net(image, scales=(0,))[0]
        scaled, _ = self.depth_net.to_depth(out.disp)
        flipped = None
        if post_process or needs_flip(names):  # one mirrored pass serves both
            flipped = self.depth_net.to_depth(self.predict_disp(image.flip(-1)))[0].flip(-1)
        samples = sigmas = None
        kind = needs_samples(names)
        if kind:  # the dropout passes or the ensemble's members; their mean is the depth scored (Poggi's)
            from depthbins.networks.depth_decoder import sampling_dropout

            if kind == "dropout":  # the masks seeded per call: an evaluation repeats to the bit
                self._drop_calls += 1
                devices = [image.device] if image.device.type == "cuda" else []
                with sampling_dropout(net), torch.random.fork_rng(devices=devices):
                    torch.manual_seed(step_seed(self.seed, 0, self._drop_calls))
                    passes = [net(image, scales=(0,))[0] for _ in range(self.drop_samples)]
            else:
                passes = [out] + [member.to(image.device)(image, scales=(0,))[0] for member in self.ensemble]
            samples = torch.cat([self.depth_net.to_depth(p.disp)[0] for p in passes], 1)
            if all(p.sigma is not None for p in passes):
                sigmas = torch.cat([p.sigma for p in passes], 1)
        inputs = UncertaintyInputs(scaled, out.prob, out.bins, self.depth_net.to_depth, flipped, sigma=out.sigma, samples=samples, sigmas=sigmas)
        maps = compute_sources(names, inputs) if names else {}
        if samples is not None:
            scaled = samples.mean(1, keepdim=True)
        if post_process:  # Monodepth2's flip post-processing, on the scaled disparity
            scaled = batch_post_process_disparity(scaled[:, 0], flipped[:, 0])[:, None]
        return scaled, maps, distributions(names, inputs, scaled) if names else {}

    def test_step(self, batch: dict, batch_idx: int) -> None:
        image = batch["image"].float().div_(255)
        names = self.uncertainty_sources
        scaled, maps, dists = self.predict_with_uncertainty(image, names, post_process=self.post_process)
        gts = self.trainer.datamodule.gt_depths
        self.test_metric.update(scaled, [torch.from_numpy(np.asarray(gts[int(i)], dtype=np.float32)) for i in batch["index"]], batch["index"], maps or None, dists)
        if self.save_predictions:
            self._kept.append((torch.as_tensor(batch["index"]).cpu(), scaled[:, 0].float().cpu(), {k: v[:, 0].float().cpu() for k, v in (maps or {}).items()}))

    @property
    def eval_scaling(self) -> tuple[bool, float]:
        """``(median scaling, scale factor)`` of the Eigen protocol this module evaluates with."""
        return self._eval_scaling

    def metres_per_unit(self) -> float:
        """What the network's depth is multiplied by for metres beyond ``eval_scale_factor``: the
        scale tracked from the recorded motion (``loss.velocity_scale=tracked``), else 1."""
        return self.model.objective.metres_per_unit()

    def on_validation_start(self) -> None:
        self.val_metric.scale_factor = self._eval_scaling[1] * self.metres_per_unit()

    def on_test_start(self) -> None:
        self.test_metric.scale_factor = self._eval_scaling[1] * self.metres_per_unit()
        self.drop_inference_net()
        self._drop_calls = 0  # the drop source's masks: the same draws at every test run

    def on_test_end(self) -> None:
        self.drop_inference_net()

    def on_predict_start(self) -> None:
        self.drop_inference_net()

    def on_predict_end(self) -> None:
        self.drop_inference_net()

    def on_test_epoch_end(self) -> None:
        self.log_dict({f"test/{k}": v.float() for k, v in self.test_metric.compute().items()}, sync_dist=True)
        self.test_per_image = self.test_metric.per_image()
        sparsification = self.test_metric.sparsification
        self.test_uncertainty = None if sparsification is None else (sparsification.curves(), *sparsification.per_image())
        if self.test_uncertainty is not None and self.trainer.loggers and self.trainer.is_global_zero:  # the curves on the dashboard
            from depthbins.lightning.callbacks import log_images
            from depthbins.plots import figure_to_array, plot_sparsification

            log_images(self.trainer, {"test/sparsification": figure_to_array(plot_sparsification(self.test_uncertainty[0], self.uncertainty_sources))},
                       self.global_step)
        if self._kept:
            index = torch.cat([k[0] for k in self._kept])
            order = index.argsort()
            self.test_predictions = (index[order], torch.cat([k[1] for k in self._kept])[order],
                                     {n: torch.cat([k[2][n] for k in self._kept])[order] for n in self._kept[0][2]})
            self._kept = []
        self.test_metric.reset()

    # ------------------------------------------------------------------ optimisation
    def on_before_optimizer_step(self, optimizer) -> None:
        skip = self._skip_update
        self._skip_update = False
        if not skip and self.guard is not None:
            skip = not self.guard.check_gradients(self.model.named_parameters(), self.global_step, self._agree)
        if skip:
            optimizer.zero_grad(set_to_none=True)  # Adam leaves parameters without gradients untouched

    def configure_optimizers(self):
        optimizer = self.optimizer_factory(self.model.parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer)
        if self.step_lr_at_epoch_start and hasattr(scheduler, "milestones"):
            scheduler.milestones = type(scheduler.milestones)({max(0, m - 1): c for m, c in scheduler.milestones.items()})
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"}}

    # ------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        if self.hydra_config is not None:
            checkpoint["depthbins_config"] = self.hydra_config
        if self.resume_overrides:
            checkpoint["depthbins_resume_overrides"] = self.resume_overrides

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # the entry point's config wins: a resumed run records the config it trains with (its
        # overrides merged), not the one the checkpoint was written under
        if self.hydra_config is None:
            self.hydra_config = checkpoint.get("depthbins_config")
        if not self.resume_overrides:
            self.resume_overrides = list(checkpoint.get("depthbins_resume_overrides") or [])
