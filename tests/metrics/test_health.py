"""Health numbers (metrics/health.py) on constructed outputs, and the stall/collapse guard
(lightning/health.py): healthy, constant, pinned, uniform and collapsed models."""

from __future__ import annotations

import functools
import logging

import pytest
import torch

from depthbins.discretization import AdaptiveBinsHead
from depthbins.lightning.health import HealthError, HealthMonitor
from depthbins.metrics.health import PIN_EPS, disparity_health, head_health, volume_health


def test_disparity_spread_and_pinned_have_their_known_values():
    d = torch.tensor([0.2, 0.6]).repeat(8).reshape(1, 1, 4, 4).expand(2, 1, 4, 4).contiguous()  # mean 0.4, std 0.2
    assert disparity_health(d) == pytest.approx({"disp_spread": 0.5, "pinned": 0.0}, abs=1e-6)
    assert disparity_health(torch.full((3, 1, 5, 7), 0.3))["disp_spread"] == pytest.approx(0.0, abs=1e-7)
    pinned = torch.full((1, 1, 2, 5), 0.5)
    pinned[0, 0, 0, :2] = PIN_EPS / 2  # floor (infinite depth)
    pinned[0, 0, 1, :1] = 1 - PIN_EPS / 2  # ceiling
    pinned[0, 0, 1, 1] = 2 * PIN_EPS  # near the floor, not on it
    assert disparity_health(pinned)["pinned"] == pytest.approx(0.3)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.bfloat16])
def test_volume_statistics_of_uniform_and_one_hot_volumes(dtype):
    B, N, H, W = 2, 8, 3, 4
    uniform = volume_health(torch.full((B, N, H, W), 1 / N, dtype=dtype))
    assert uniform["max_prob"] == pytest.approx(1 / N, rel=1e-2) and uniform["entropy"] == pytest.approx(1.0, rel=1e-2)
    assert uniform["occupancy_dev"] == pytest.approx(0.0, abs=1e-2) and uniform["top_bin_share"] == pytest.approx(1 / N, rel=1e-2)
    one_bin = torch.zeros(B, N, H, W, dtype=dtype)
    one_bin[:, 3] = 1
    collapsed = volume_health(one_bin, bins=torch.linspace(0, 1, N).expand(B, N))
    assert collapsed["max_prob"] == pytest.approx(1.0) and collapsed["entropy"] == pytest.approx(0.0, abs=1e-6)
    assert collapsed["occupancy_dev"] == pytest.approx(1 - 1 / N) and collapsed["top_bin_share"] == pytest.approx(1.0)
    assert collapsed["bins_range"] == pytest.approx(1.0)
    # one-hot but spread evenly over the bins: confident and balanced
    balanced = torch.nn.functional.one_hot(torch.arange(H * W) % N, N).T.reshape(1, N, H, W).to(dtype).expand(B, -1, -1, -1)
    stats = volume_health(balanced)
    assert stats["max_prob"] == pytest.approx(1.0) and stats["occupancy_dev"] == pytest.approx(0.5 * (4 * abs(2 / 12 - 1 / 8) + 4 * abs(1 / 12 - 1 / 8)))


def test_the_health_of_a_volume_in_chunks_equals_the_whole_volumes():
    """The staged step sums each stage's volume (:func:`volume_sums`): the same figures as the whole volume."""
    from depthbins.metrics.health import volume_sums

    torch.manual_seed(0)
    head = AdaptiveBinsHead(16, num_bins=8, temperature=0.5)
    with torch.no_grad():
        out = head(torch.randn(3, 16, 12, 20))
    whole = head_health(out)
    chunks = volume_health(bins=out.bins, sums=[volume_sums(out.prob[i : i + 1]) for i in range(3)])
    assert set(whole) == {"disp_spread", "pinned", "max_prob", "entropy", "occupancy_dev", "top_bin_share", "bins_range"}
    for key, value in chunks.items():
        assert whole[key] == pytest.approx(value, rel=1e-6, abs=1e-9), key
    assert 1 / 8 < whole["max_prob"] < 1 and 0 < whole["entropy"] < 1


HEALTHY = {"disp_spread": 0.5, "pinned": 0.0, "max_prob": 0.4, "top_bin_share": 0.1, "num_bins": 32}
CASES = {
    "healthy": ({}, []),
    "constant": ({"disp_spread": 0.005}, ["constant"]),
    "pinned": ({"pinned": 0.97}, ["pinned"]),
    "uniform": ({"max_prob": 1 / 32 + 1e-3}, ["uniform"]),
    "collapsed": ({"top_bin_share": 0.95, "max_prob": 0.99}, ["collapsed"]),
    "stalled literal ADDV": ({"disp_spread": 0.004, "max_prob": 0.0346}, ["constant", "uniform"]),
}


@pytest.mark.parametrize("case", CASES)
def test_diagnose_names_what_is_wrong(case):
    change, kinds = CASES[case]
    found = HealthMonitor().diagnose({**HEALTHY, **change}, step=250)
    assert [f["kind"] for f in found] == kinds
    assert all(f["step"] == 250 and f["message"] for f in found)


def test_continuous_heads_are_not_judged_on_volume_numbers():
    assert HealthMonitor().diagnose({"disp_spread": 0.5, "pinned": 0.0, "num_bins": None}, step=300) == []


class _Module:
    def __init__(self):
        self.last_health = None


def _feed(monitor, module, step, **change):
    module.last_health = {"step": step, **HEALTHY, **change}
    monitor.on_train_batch_end(None, module, None, None, 0)


def test_the_guard_waits_for_the_warmup_warns_once_and_records_recovery(caplog):
    reports = []
    monitor = HealthMonitor(warmup_steps=200)
    monitor.report = lambda findings: reports.append([dict(f) for f in findings])
    module = _Module()
    with caplog.at_level(logging.INFO, logger="depthbins"):
        _feed(monitor, module, 149, disp_spread=0.001)  # inside the warm-up: nothing
        assert monitor.findings == [] and reports == []
        _feed(monitor, module, 199, disp_spread=0.001)  # the 200th step
        _feed(monitor, module, 249, disp_spread=0.001)  # still constant: not reported again
        assert [f["kind"] for f in monitor.findings] == ["constant"] and len(reports) == 1
        _feed(monitor, module, 299)  # learned after a slow start
        assert monitor.findings[0]["recovered_step"] == 299 and monitor.active() == [] and len(reports) == 2
        _feed(monitor, module, 349, disp_spread=0.001)  # and stalled again: a new finding
    assert [(f["kind"], f.get("recovered_step")) for f in monitor.findings] == [("constant", 299), ("constant", None)]
    text = caplog.text
    assert text.count("(near-)constant") == 2 and "constant no longer holds (flagged at step 199)" in text
    assert "docs/uniformizing.md" in text


def test_the_same_logging_step_is_read_once():
    monitor, module = HealthMonitor(warmup_steps=0), _Module()
    _feed(monitor, module, 49, pinned=0.9)
    monitor.findings.clear()
    monitor.on_train_batch_end(None, module, None, None, 1)  # the next batch, before a new logging step
    assert monitor.findings == []


def test_stop_raises_a_health_error_naming_step_and_cause_and_off_checks_nothing():
    module = _Module()
    with pytest.raises(HealthError, match=r"step 199: the volume is still uniform.*Stopped \(health.on_failure=stop\)"):
        _feed(HealthMonitor(on_failure="stop"), module, 199, max_prob=0.033)
    off = HealthMonitor(on_failure="off")
    _feed(off, module, 999, disp_spread=0.0, pinned=1.0)
    assert off.findings == []
    with pytest.raises(ValueError, match="health.on_failure must be one of"):
        HealthMonitor(on_failure="panic")


def test_findings_survive_a_resume():
    monitor, module = HealthMonitor(warmup_steps=0), _Module()
    _feed(monitor, module, 49, disp_spread=0.001)
    restored = HealthMonitor(warmup_steps=0)
    restored.load_state_dict(monitor.state_dict())
    _feed(restored, module, 99, disp_spread=0.001)
    assert [f["step"] for f in restored.findings] == [49]  # known, not reported twice


def test_module_monitors_on_the_steps_lightning_writes():
    """The health numbers and L_u^(i) are computed on the steps whose logs Lightning writes
    ((step + 1) % log_every_n_steps == 0, its logger connector's rule), not n - 1 steps before."""
    from depthbins.discretization import ContinuousHead
    from depthbins.lightning.module import DepthModule
    from depthbins.losses import SelfSupervisedObjective
    from depthbins.networks import DepthNet, PoseNet

    module = DepthModule(DepthNet(ContinuousHead, pretrained=False), PoseNet(pretrained=False), SelfSupervisedObjective(), functools.partial(torch.optim.Adam, lr=1e-4),
                         monitor_every_n_steps=5)
    assert [s for s in range(12) if module.monitors_at(s)] == [4, 9]
    module.monitor_every_n_steps = 0
    assert not any(module.monitors_at(s) for s in range(12))


class _Trainer:
    def __init__(self, step, metrics, sanity=False):
        self.global_step, self.callback_metrics, self.sanity_checking = step, metrics, sanity


def _validate(monitor, step, abs_rel, const=0.5, sanity=False):
    metrics = {"val/abs_rel": torch.tensor(abs_rel), "val/const_abs_rel": torch.tensor(const), "val/loss": torch.tensor(0.1)}
    monitor.on_validation_end(_Trainer(step, metrics, sanity), None)


def test_a_model_no_better_than_a_constant_depth_is_not_learning():
    """The validation check: AbsRel above max_const_ratio x the constant-depth predictor's (the
    unseen-set continuous run at seed 0 ended at 1.02x with a healthy spread) is flagged; a
    validation that learned clears it; no ground truth, the sanity pass and the warm-up judge nothing."""
    monitor = HealthMonitor(warmup_steps=200, max_const_ratio=0.9)
    assert monitor.diagnose_validation({"val/loss": torch.tensor(0.1)}, step=300) == []  # data.val_depth_gt=false
    found = monitor.diagnose_validation({"val/abs_rel": 0.503, "val/const_abs_rel": 0.494}, step=300)
    assert [f["kind"] for f in found] == ["not_learning"] and found[0]["value"] == pytest.approx(0.503 / 0.494)
    assert "1.02x the constant-depth predictor's 0.494" in found[0]["message"]
    assert monitor.diagnose_validation({"val/abs_rel": 0.44, "val/const_abs_rel": 0.494}, step=300) == []  # 0.89x
    _validate(monitor, 0, 0.6, sanity=True)
    _validate(monitor, 150, 0.6)  # inside the warm-up
    assert monitor.findings == []
    _validate(monitor, 343, 0.5)
    assert [(f["kind"], f["step"]) for f in monitor.active()] == [("not_learning", 343)]
    _feed(monitor, _Module(), 399)  # a healthy training step does not clear a validation finding
    assert [f["kind"] for f in monitor.active()] == ["not_learning"]
    _validate(monitor, 515, 0.2)
    assert monitor.active() == [] and monitor.findings[0]["recovered_step"] == 515


def test_a_validation_finding_stops_the_run_and_keeps_the_training_findings_apart():
    monitor = HealthMonitor(warmup_steps=0, on_failure="stop")
    with pytest.raises(HealthError, match=r"step 200: the model is not learning depth: validation AbsRel 0.495 is 0.99x"):
        _validate(monitor, 200, 0.495)
    warn = HealthMonitor(warmup_steps=0)
    _feed(warn, _Module(), 49, disp_spread=0.001)
    _validate(warn, 50, 0.1)  # a good validation does not clear the training-step finding
    assert [f["kind"] for f in warn.active()] == ["constant"]
    off = HealthMonitor(on_failure="off")
    _validate(off, 999, 1.0)
    assert off.findings == []


def test_without_depth_ground_truth_not_learning_is_judged_by_the_photometric_loss_of_a_constant_depth():
    monitor = HealthMonitor(max_const_photometric_ratio=1.0)
    learning = {"val/photometric": 0.047, "val/const_photometric": 0.059}
    assert monitor.diagnose_validation(learning, step=300) == []
    (found,) = monitor.diagnose_validation({"val/photometric": 0.0864, "val/const_photometric": 0.0863}, step=300)
    assert found["kind"] == "not_learning" and found["value"] == pytest.approx(0.0864 / 0.0863)
    assert "photometric loss 0.0864 is 1.001x the constant-depth predictor's 0.0863" in found["message"]
    # with depth ground truth the Eigen metrics decide, whatever the photometric numbers say
    with_gt = {"val/abs_rel": 0.2, "val/const_abs_rel": 0.5, "val/photometric": 0.09, "val/const_photometric": 0.05}
    assert monitor.diagnose_validation(with_gt, step=300) == []
