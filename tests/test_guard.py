"""The non-finite guard: constructed losses, gradients and grids; then real diverging runs."""

from __future__ import annotations

import json

import pytest
import torch

from depthbins.geometry.view_synthesis import sanitize_grid, synthesize, synthesize_checked
from depthbins.lightning.guard import NonFiniteError, NonFiniteGuard


def _params(finite=True):
    w = torch.nn.Parameter(torch.ones(3) if finite else torch.tensor([1.0, float("inf"), 0.0]))
    return [("depth_net.w", w)]


def _terms(**bad):
    terms = {"photometric/0": torch.tensor(0.1), "smoothness/0": torch.tensor(0.2), "grid_nonfinite/0": torch.tensor(False), "grid_nonfinite/1": torch.tensor(False)}
    terms.update(bad)
    return terms


def test_a_finite_step_passes():
    assert NonFiniteGuard().check_loss(torch.tensor(0.3), _terms(), 5, _params())


def test_stop_names_the_step_and_the_term():
    with pytest.raises(NonFiniteError, match=r"step 12: the loss is nan; non-finite terms: photometric/0=nan.*guard.nonfinite=skip"):
        NonFiniteGuard().check_loss(torch.tensor(float("nan")), _terms(**{"photometric/0": torch.tensor(float("nan"))}), 12, _params())
    with pytest.raises(NonFiniteError, match=r"step 3: the loss is finite; the warping grid was non-finite at scale\(s\) 1"):
        NonFiniteGuard().check_loss(torch.tensor(0.3), _terms(**{"grid_nonfinite/1": torch.tensor(True)}), 3, _params())


def test_skip_counts_and_gives_up_after_too_many_in_a_row():
    guard = NonFiniteGuard("skip", max_consecutive_skips=2)
    nan = torch.tensor(float("nan"))
    assert not guard.check_loss(nan, _terms(), 1, _params())
    assert guard.check_loss(torch.tensor(0.1), _terms(), 2, _params())  # a good step resets the run of skips
    assert not guard.check_loss(nan, _terms(), 3, _params()) and not guard.check_loss(nan, _terms(), 4, _params())
    assert guard.skipped == 3
    with pytest.raises(NonFiniteError, match="3 steps in a row were non-finite"):
        guard.check_loss(nan, _terms(), 5, _params())


def test_skip_cannot_rescue_non_finite_weights():
    with pytest.raises(NonFiniteError, match=r"the weights themselves are non-finite \(1 tensors, first depth_net.w\)"):
        NonFiniteGuard("skip").check_loss(torch.tensor(float("nan")), _terms(), 9, _params(finite=False))


def test_gradients_are_checked_and_named():
    guard = NonFiniteGuard()
    (name, w), = _params()
    w.grad = torch.tensor([0.0, 1.0, 2.0])
    assert guard.check_gradients([(name, w)], 4)
    w.grad = torch.tensor([0.0, float("inf"), 2.0])
    with pytest.raises(NonFiniteError, match=r"step 4: 1 gradient tensors are non-finite \(first: depth_net.w\)"):
        guard.check_gradients([(name, w)], 4)
    assert not NonFiniteGuard("skip").check_gradients([(name, w)], 4)
    assert NonFiniteGuard("off").check_gradients([(name, w)], 4)


def test_ranks_decide_together():
    guard = NonFiniteGuard()
    with pytest.raises(NonFiniteError, match="another rank saw a non-finite value"):
        guard.check_loss(torch.tensor(0.1), _terms(), 2, _params(), agree=lambda ok: False)


def test_sanitized_grid_is_unchanged_when_finite_and_safe_when_not():
    grid = torch.rand(2, 4, 5, 2) * 2 - 1
    clean, bad = sanitize_grid(grid)
    assert torch.equal(clean, grid) and not bool(bad)
    grid[0, 1, 2, 0] = float("nan")
    grid[1, 0, 0, 1] = float("inf")
    clean, bad = sanitize_grid(grid)
    assert bool(bad) and torch.isfinite(clean).all() and clean[0, 1, 2, 0] == 2.0


def test_a_nan_depth_warps_without_crashing_and_is_flagged():
    from depthbins.geometry.camera import DEFAULT_NORMALISED_K, scale_intrinsics
    from depthbins.geometry.view_synthesis import pixel_rays

    B, H, W = 1, 8, 12
    K = torch.from_numpy(scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 1)[0][0])[None].float()
    src = torch.rand(B, 2, 3, H, W)
    depth = torch.ones(B, 1, H, W, requires_grad=True)
    T = torch.eye(4).expand(B, 2, 4, 4).clone()
    warped, bad = synthesize_checked(src, depth, T, K, pixel_rays(K, H, W))
    assert torch.equal(warped, synthesize(src, depth, T, K, pixel_rays(K, H, W))) and not bool(bad)
    nan_depth = torch.full((B, 1, H, W), float("nan"), requires_grad=True)
    warped, bad = synthesize_checked(src, nan_depth, T, K, pixel_rays(K, H, W))
    assert bool(bad)
    warped.sum().backward()  # the CPU grid_sample backward would segfault on the raw NaN grid


@pytest.mark.slow
@pytest.mark.parametrize("lr, error", [("1e6", "NonFiniteError: step "), ("inf", "ConfigError: model.optimizer.lr=inf")])
def test_a_diverging_run_stops_with_a_clear_error_and_no_bad_checkpoint(lr, error, kitti_tree, tmp_path):
    from tests.app.helpers import data_args, status, train

    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "test=false", "trainer.max_steps=6", f"model.optimizer.lr={lr}", f"hydra.run.dir={run_dir}",
                "callbacks.last_checkpoint.every_n_train_steps=1")
    assert out.returncode == 1, (out.returncode, out.stderr[-3000:])  # an error, not a segfault (-11), not "completed"
    if error.startswith("ConfigError"):  # refused before the run directory is written: the corrected command may use it
        assert "model.optimizer.lr=inf: the learning rate must be a finite positive number; nothing was written" in out.stderr
        assert not (run_dir / "status.json").exists() and not (run_dir / ".hydra").exists()
        return
    record = status(run_dir)
    assert record["status"] == "failed" and error in record["error"]
    assert "lower model.optimizer.lr" in record["error"] or "finite positive" in record["error"]
    for ckpt in (run_dir / "checkpoints").glob("*.ckpt"):  # whatever was written is finite
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
        assert all(torch.isfinite(v).all() for v in state["state_dict"].values() if v.is_floating_point()), ckpt
    assert json.loads((run_dir / "status.json").read_text())["status"] == "failed"


def test_zeroed_intrinsics_are_a_calibration_error(kitti_copy):
    from depthbins.data.check import check_dataset
    from depthbins.data.errors import DataError
    from depthbins.data.kitti.calibration import CAM_TO_CAM, load_calibration, read_calib_file, write_calib_file

    root, split_dir = kitti_copy
    date = next(p for p in root.iterdir() if (p / CAM_TO_CAM).is_file())
    calib = read_calib_file(date / CAM_TO_CAM)
    calib["P_rect_02"] = calib["P_rect_02"] * 0
    write_calib_file(date / CAM_TO_CAM, calib)
    load_calibration.cache_clear()
    with pytest.raises(DataError, match=r"calib_cam_to_cam.txt: calibration key 'P_rect_02' has focal lengths fx=0, fy=0"):
        load_calibration(str(date))
    problems = [str(p) for p in check_dataset(root, split_dir, workers=1, decode=False)]
    assert any("'P_rect_02' has focal lengths" in p for p in problems)
    load_calibration.cache_clear()


@pytest.mark.slow
def test_the_health_guard_stops_a_stalled_run_with_its_reason(kitti_tree, tmp_path):
    """The guard end to end: with a 3-step warm-up, a threshold every volume fails
    (``uniform_max_prob=N``: max prob < 1) and ``on_failure=stop``, the run ends at its third step
    with an error naming the step and the cause, recorded in status.json."""
    from tests.app.helpers import data_args, status, train

    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "test=false", "discretization=addv", "bins=8", "trainer.max_steps=8", "trainer.log_every_n_steps=1",
                "health.warmup_steps=3", "health.uniform_max_prob=8", "health.on_failure=stop", f"hydra.run.dir={run_dir}")
    assert out.returncode == 1, (out.returncode, out.stderr[-3000:])
    record = status(run_dir)
    assert record["status"] == "failed" and "HealthError: step 2: " in record["error"] and "the volume is still uniform" in record["error"], record
    assert "depthbins-train: HealthError: step 2: " in out.stderr and "Traceback" not in out.stderr  # the reason, not Hydra's traceback
    assert "uniform" in [f["kind"] for f in record["health"]]
    assert record["global_step"] < 8


@pytest.mark.slow
def test_the_health_guard_stops_a_run_that_validates_no_better_than_a_constant(kitti_tree, tmp_path):
    """The validation check end to end: with ``max_const_ratio=0`` every model is "no better than a
    constant", so the first validation after the warm-up (the end of epoch 1, step 2) ends the run
    with the validation AbsRel and the constant predictor's named in the error and status.json."""
    from tests.app.helpers import data_args, status, train

    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "test=false", "discretization=continuous", "trainer.max_steps=6", "trainer.max_epochs=3",
                "+trainer.limit_train_batches=2", "health.warmup_steps=1", "health.min_spread=0", "health.max_pinned=1", "health.max_const_ratio=0", "health.on_failure=stop", f"hydra.run.dir={run_dir}")
    assert out.returncode == 1, (out.returncode, out.stderr[-3000:])
    record = status(run_dir)
    assert record["status"] == "failed" and "HealthError: step 2: the model is not learning depth: validation AbsRel" in record["error"], record
    assert [f["kind"] for f in record["health"]] == ["not_learning"] and record["global_step"] == 2
