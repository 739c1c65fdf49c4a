"""The velocity loss (PackNet's weak supervision) and how the step adds it."""

from __future__ import annotations

import pytest
import torch

from depthbins.losses.velocity import velocity_loss


def _poses(translations):
    t = torch.as_tensor(translations, dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64).repeat(*t.shape[:2], 1, 1)
    T[..., :3, 3] = t
    return T


def test_the_velocity_loss_is_zero_when_the_translations_have_the_recorded_lengths():
    T = _poses([[[0.6, 0.0, 0.8], [0.0, -0.3, -0.4]], [[1.2, 0.0, 0.0], [0.0, 0.0, 2.0]]])
    distance = torch.tensor([[1.0, 0.5], [1.2, 2.0]], dtype=torch.float64)
    assert velocity_loss(T, distance).item() == 0.0
    # rotating the transforms changes nothing: a translation's length is the distance between the centres
    R = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    T[..., :3, :3] = R
    assert velocity_loss(T, distance).item() == 0.0


def test_the_velocity_loss_is_the_mean_absolute_length_error_and_pulls_the_translations_to_metres():
    T = _poses([[[0.3, 0.0, 0.4], [0.0, 0.0, 3.0]]]).requires_grad_(True)
    distance = torch.tensor([[1.0, 2.0]], dtype=torch.float64)
    loss = velocity_loss(T, distance)
    assert loss.item() == pytest.approx((0.5 + 1.0) / 2)
    loss.backward()
    # too short: pushed outwards along itself; too long: pulled in
    torch.testing.assert_close(T.grad[0, 0, :3, 3], -torch.tensor([0.6, 0.0, 0.8], dtype=torch.float64) / 2)
    torch.testing.assert_close(T.grad[0, 1, :3, 3], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64) / 2)
    assert T.grad[..., :3, :3].abs().sum() == 0


def test_the_velocity_loss_checks_its_shapes():
    with pytest.raises(ValueError, match=r"T must be \(B, S, 4, 4\) and distance \(B, S\)"):
        velocity_loss(_poses([[[1.0, 0, 0]]]), torch.ones(1, 2))


def test_the_step_adds_the_weighted_term_only_with_distances_and_refuses_a_weight_without_them():
    from depthbins.losses.objective import LossOutput, SelfSupervisedObjective

    T = _poses([[[0.3, 0.0, 0.4], [0.0, 0.0, 3.0]], [[1.0, 0, 0], [1.0, 0, 0]]]).float()
    distance = torch.tensor([[1.0, 2.0], [1.0, 1.0]])
    base = lambda: LossOutput(loss=torch.tensor(1.0), terms={}, parts={})  # noqa: E731
    out = SelfSupervisedObjective(velocity_weight=0.05).add_velocity(base(), torch.cat([T, T[:, :1]], 1), distance)  # a stereo source last
    assert out.loss.item() == pytest.approx(1.0 + 0.05 * 0.75 / 2)
    assert out.terms["velocity"].item() == pytest.approx(0.375)
    assert out.terms["translation_ratio"].item() == pytest.approx((0.5 + 3 + 1 + 1) / 4 / 1.25)
    logged = SelfSupervisedObjective(velocity_weight=0.0).add_velocity(base(), T, distance)
    assert logged.loss.item() == 1.0 and "velocity" in logged.terms and "velocity" not in logged.parts
    with pytest.raises(ValueError, match=r"loss.velocity_weight > 0 needs the batches' recorded distances: data.motion=true"):
        SelfSupervisedObjective(velocity_weight=0.05).add_velocity(base(), T, None)
    with pytest.raises(ValueError, match=r"loss.velocity_weight must be >= 0"):
        SelfSupervisedObjective(velocity_weight=-1.0)


def test_the_velocity_term_reaches_the_pose_net_through_the_real_step():
    from depthbins.stack import build_model

    torch.manual_seed(0)
    model = build_model(["supervision=mv", "loss.velocity_weight=1.0", "loss.velocity_scale=network", "discretization=addv", "bins=8",
                         "accel.staging=images"])
    B, H, W = 2, 64, 96
    target = [torch.rand(B, 3, H // 2**s, W // 2**s) for s in range(4)]
    sources = [torch.rand(B, 2, 3, H, W)]
    K = torch.eye(4).repeat(B, 1, 1)
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = 0.58 * W, 1.92 * H, W / 2, H / 2
    Ks = [K.clone() for _ in range(4)]
    distance = torch.full((B, 2), 1.0)
    with_term = model(target, sources, Ks, target[0], sources[0], distance=distance)
    assert "velocity" in with_term.losses.terms and with_term.losses.terms["velocity"] > 0.5  # an untrained pose net moves ~cm
    pose_param = next(model.pose_net.parameters())
    with_term.losses.parts["velocity"].backward()
    assert pose_param.grad is not None and pose_param.grad.abs().sum() > 0
    assert all(p.grad is None for p in model.depth_net.parameters())  # the term reads only the poses


def test_the_tracked_scale_turns_proportional_translations_into_metres_and_follows_training_only():
    from depthbins.losses.objective import LossOutput, SelfSupervisedObjective

    objective = SelfSupervisedObjective(velocity_weight=0.05, velocity_scale="tracked", velocity_momentum=0.5)
    base = lambda: LossOutput(loss=torch.tensor(1.0), terms={}, parts={})  # noqa: E731
    T = _poses([[[0.02, 0.0, 0.0], [0.0, 0.0, 0.04]]]).float()  # network units: 1/50 of the metres below
    distance = torch.tensor([[1.0, 2.0]])
    out = objective.add_velocity(base(), T, distance)
    assert objective.metres_per_unit() == pytest.approx(50.0, rel=1e-6)  # the first batch sets it
    assert out.terms["velocity"].item() == pytest.approx(0.0, abs=1e-5) and out.terms["translation_ratio"].item() == pytest.approx(1.0, rel=1e-5)
    assert out.terms["metres_per_unit"].item() == pytest.approx(50.0, rel=1e-6)
    # a batch whose translations are twice as long: the log-average moves half-way (momentum 0.5), and L_v sees the mismatch
    out = objective.add_velocity(base(), _poses([[[0.04, 0, 0], [0, 0, 0.08]]]).float(), distance)
    assert objective.metres_per_unit() == pytest.approx(50.0 / 2**0.5, rel=1e-6)
    s = 50.0 / 2**0.5
    assert out.terms["velocity"].item() == pytest.approx(((0.04 * s - 1) + (0.08 * s - 2)) / 2, rel=1e-5)  # logged in metres
    assert out.parts["velocity"].item() == pytest.approx(0.05 * ((0.04 - 1 / s) + (0.08 - 2 / s)) / 2, rel=1e-5)  # optimised in network units
    # evaluation (and no_grad) does not move it until the validation settles; the state dict carries it
    objective.eval()
    objective.add_velocity(base(), _poses([[[1.0, 0, 0], [1.0, 0, 0]]]).float(), distance)
    assert objective.metres_per_unit() == pytest.approx(50.0 / 2**0.5, rel=1e-6)
    assert objective.motion_scale.settle() == pytest.approx(3.0 / 2.0)  # the end of a validation: the pairs it saw, no moving average
    assert objective.motion_scale.settle() is None and objective.metres_per_unit() == pytest.approx(1.5)  # nothing new observed: kept
    fresh = SelfSupervisedObjective(velocity_weight=0.05, velocity_scale="tracked")
    fresh.load_state_dict(objective.state_dict())
    assert fresh.metres_per_unit() == objective.metres_per_unit()
    assert "motion_scale.log_scale" not in SelfSupervisedObjective().state_dict()  # untracked models (and older checkpoints) have none
    with pytest.raises(ValueError, match=r"loss.velocity_scale must be one of \('network', 'tracked'\)"):
        SelfSupervisedObjective(velocity_scale="learned")
