"""The stall/collapse guard: after a warm-up, a model that is not learning depth says so — in the
log, in ``status.json`` and, with ``health.on_failure=stop``, by ending the run with a clear error.

It reads the health numbers the LightningModule computes at every logging step
(:mod:`depthbins.metrics.health`, scale 0) and flags, from ``warmup_steps`` on:

- **constant**: ``disp_spread < min_spread`` — one depth per image (the stalled literal ADDV, or a
  collapsed continuous head);
- **pinned**: ``pinned > max_pinned`` — most pixels at the range's floor or ceiling (a saturated
  sigmoid: the infinite-depth solution);
- **uniform volume** (discrete heads): ``max_prob < uniform_max_prob / N`` — the volume has not left
  its uniform start;
- **collapsed volume** (discrete heads): ``top_bin_share > max_top_bin_share`` — nearly all pixels
  in one bin (the "model collapse" the paper's uniformizing loss is for);
- **not learning, without ground truth** (``data=folder``): ``val/photometric >
  max_const_photometric_ratio × val/const_photometric`` — the warped images are no closer to the
  target than with one depth per image (the median of the prediction) and the same poses;
- **not learning** (at each validation with depth ground truth, ``data.val_depth_gt``):
  ``val/abs_rel > max_const_ratio × val/const_abs_rel`` — the model is no better than predicting one
  (median-scaled) depth for every pixel. This one sees what the others cannot: a model whose output
  varies and is not saturated, yet whose depths are no better than a constant (a continuous head on
  an unseen set at seed 0 ended at 1.02× the constant predictor with a healthy spread; see
  ``docs/uniformizing.md``). Checked only at validations, so only a later validation clears it.

Each kind is reported once while it holds (with the step and the value); a finding that stops
holding at a later check gets ``recovered_step`` (a slow start, not a stall: a stereo ADDV-32 run
from scratch was still uniform at step 200 and learned by step 500), and is reported again if it
comes back. ``on_failure=stop`` raises :class:`HealthError` at the first finding. The thresholds
are defaults measured on healthy and stalled runs (``docs/uniformizing.md``); every one is a
config key under ``health``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import lightning as L

log = logging.getLogger("depthbins")

ON_FAILURE = ("warn", "stop", "off")


class HealthError(RuntimeError):
    """The model stalled or collapsed (the message says how, at which step, and what to try)."""


ADVICE = "see docs/uniformizing.md for what stalls a volume and what lets it learn"


class HealthMonitor(L.Callback):
    """Args: see the module docstring; ``report(list_of_findings)`` (set by the training job) records
    the findings in ``status.json``."""

    TRAIN_KINDS = ("constant", "pinned", "uniform", "collapsed")
    VAL_KINDS = ("not_learning",)

    def __init__(self, warmup_steps: int = 200, on_failure: str = "warn", min_spread: float = 0.02, max_pinned: float = 0.5,
                 uniform_max_prob: float = 1.5, max_top_bin_share: float = 0.9, max_const_ratio: float = 0.9,
                 max_const_photometric_ratio: float = 1.0):
        if on_failure not in ON_FAILURE:
            raise ValueError(f"health.on_failure must be one of {ON_FAILURE}, got {on_failure!r}")
        self.warmup_steps = int(warmup_steps)
        self.on_failure = on_failure
        self.min_spread, self.max_pinned = float(min_spread), float(max_pinned)
        self.uniform_max_prob, self.max_top_bin_share = float(uniform_max_prob), float(max_top_bin_share)
        self.max_const_ratio = float(max_const_ratio)
        self.max_const_photometric_ratio = float(max_const_photometric_ratio)
        self.findings: list[dict] = []
        self.report: Callable[[list[dict]], None] | None = None
        self._seen_step: int | None = None

    def diagnose(self, stats: dict, step: int) -> list[dict]:
        """What is wrong with these health numbers (empty: nothing)."""
        found = []
        if stats.get("disp_spread", 1.0) < self.min_spread:
            found.append({"kind": "constant", "value": stats["disp_spread"],
                          "message": f"the disparity is (near-)constant within each image: relative spread {stats['disp_spread']:.3g} < health.min_spread={self.min_spread}"})
        if stats.get("pinned", 0.0) > self.max_pinned:
            found.append({"kind": "pinned", "value": stats["pinned"],
                          "message": f"{stats['pinned']:.0%} of the pixels are pinned at the disparity range's floor or ceiling (> health.max_pinned={self.max_pinned}): "
                                     "a saturated output, e.g. the infinite-depth solution"})
        N = stats.get("num_bins")
        if N and stats.get("max_prob", 1.0) < self.uniform_max_prob / N:
            found.append({"kind": "uniform", "value": stats["max_prob"],
                          "message": f"the volume is still uniform: mean max probability {stats['max_prob']:.4f} < {self.uniform_max_prob}/N = {self.uniform_max_prob / N:.4f}"})
        if N and stats.get("top_bin_share", 0.0) > self.max_top_bin_share:
            found.append({"kind": "collapsed", "value": stats["top_bin_share"],
                          "message": f"the volume collapsed onto one bin: {stats['top_bin_share']:.0%} of the mass (> health.max_top_bin_share={self.max_top_bin_share})"})
        for f in found:
            f["step"] = step
        return found

    def diagnose_validation(self, metrics: dict, step: int) -> list[dict]:
        """What a validation's Eigen metrics say (empty: nothing, or no ground truth to judge by);
        without depth ground truth, what its photometric loss says against a constant depth's."""
        if "val/abs_rel" not in metrics and "val/photometric" in metrics and "val/const_photometric" in metrics:
            loss, const = float(metrics["val/photometric"]), float(metrics["val/const_photometric"])
            if not const > 0 or loss <= self.max_const_photometric_ratio * const:
                return []
            return [{"kind": "not_learning", "value": loss / const, "step": step,
                     "message": f"the model is not learning depth: validation photometric loss {loss:.4f} is {loss / const:.3f}x the "
                                f"constant-depth predictor's {const:.4f} (> health.max_const_photometric_ratio={self.max_const_photometric_ratio}; "
                                "no depth ground truth here)"}]
        if "val/abs_rel" not in metrics or "val/const_abs_rel" not in metrics:
            return []
        abs_rel, const = float(metrics["val/abs_rel"]), float(metrics["val/const_abs_rel"])
        if not const > 0 or abs_rel <= self.max_const_ratio * const:
            return []
        return [{"kind": "not_learning", "value": abs_rel / const, "step": step,
                 "message": f"the model is not learning depth: validation AbsRel {abs_rel:.3f} is {abs_rel / const:.2f}x the constant-depth "
                            f"predictor's {const:.3f} (> health.max_const_ratio={self.max_const_ratio})"}]

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        stats = getattr(pl_module, "last_health", None)
        if self.on_failure == "off" or not stats or stats.get("step") == self._seen_step:
            return
        self._seen_step = step = stats["step"]
        if step + 1 < self.warmup_steps:  # checked from the warmup_steps-th step on
            return
        self._update(self.diagnose(stats, step), self.TRAIN_KINDS, step)

    def on_validation_end(self, trainer, pl_module) -> None:
        if self.on_failure == "off" or trainer.sanity_checking or trainer.global_step < self.warmup_steps:
            return
        self._update(self.diagnose_validation(trainer.callback_metrics, trainer.global_step), self.VAL_KINDS, trainer.global_step)

    def _update(self, found: list[dict], checked: tuple[str, ...], step: int) -> None:
        """Record ``found`` (the findings among the ``checked`` kinds at ``step``): new ones are
        logged (and stop the run with ``on_failure=stop``), checked kinds that no longer hold recover."""
        now = {f["kind"] for f in found}
        cleared = [f for f in self.active() if f["kind"] in checked and f["kind"] not in now]
        for f in cleared:  # a slow start that came good: say so rather than leave a stale warning
            f["recovered_step"] = step
            log.info("health: step %d: %s no longer holds (flagged at step %d)", step, f["kind"], f["step"])
        active = {f["kind"] for f in self.active()}
        new = [f for f in found if f["kind"] not in active]
        self.findings += new
        for f in new:
            log.warning("health: step %d: %s; %s", step, f["message"], ADVICE)
        if (new or cleared) and self.report is not None:
            self.report(self.findings)
        if new and self.on_failure == "stop":
            raise HealthError(f"step {step}: " + "; ".join(f["message"] for f in new) + f". Stopped (health.on_failure=stop); {ADVICE}")

    def active(self) -> list[dict]:
        """The findings that still held at the last check (``recovered_step`` marks the others)."""
        return [f for f in self.findings if "recovered_step" not in f]

    def state_dict(self) -> dict:
        return {"findings": self.findings}

    def load_state_dict(self, state_dict: dict) -> None:
        self.findings = list(state_dict.get("findings", []))
