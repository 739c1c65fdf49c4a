"""Composing the configuration: every experiment, the sweepable values, validation errors."""

from __future__ import annotations

import hydra
import pytest
from hydra import compose, initialize_config_dir

from depthbins.cli._hydra import CONFIG_DIR
from depthbins.config import ConfigError, validate
from depthbins.geometry import DepthRange

EXPERIMENTS = sorted(p.stem for p in (CONFIG_DIR / "experiment").glob("t*.yaml"))


def _compose(*overrides):
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        return compose("train", overrides=list(overrides))


def _kitti(tmp_path):
    (tmp_path / "raw").mkdir(exist_ok=True)
    (tmp_path / "split").mkdir(exist_ok=True)
    return ["data=kitti", f"data.root={tmp_path / 'raw'}", f"data.split_dir={tmp_path / 'split'}"]


T1 = ["t1_addv128", "t1_addv32", "t1_monodepth2", "t1_sid128", "t1_sid32", "t1_ud128", "t1_ud32"]


def test_tables_have_their_rows():
    assert [e for e in EXPERIMENTS if e.startswith("t1_") and not e.endswith(("_s", "_ms"))] == T1
    assert len([e for e in EXPERIMENTS if e.startswith("t2_")]) == 7


@pytest.mark.parametrize("row", T1)
def test_every_table1_row_has_stereo_and_mono_stereo_variants(row):
    m, s, ms = _compose(f"experiment={row}"), _compose(f"experiment={row}_s"), _compose(f"experiment={row}_ms")
    assert (m.data.stereo, list(m.data.frame_offsets), m.model.eval_median_scaling) == (False, [0, -1, 1], True)
    assert (s.data.stereo, list(s.data.frame_offsets), s.model.eval_median_scaling, s.model.eval_scale_factor) == (True, [0], False, 5.4)
    assert (ms.data.stereo, list(ms.data.frame_offsets), ms.model.eval_median_scaling, ms.model.eval_scale_factor) == (True, [0, -1, 1], False, 5.4)
    for c in (s, ms):  # the row's own settings are kept
        assert (c.bins, c.temperature, c.discretization._target_) == (m.bins, m.temperature, m.discretization._target_)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_validates_and_instantiates(experiment, tmp_path):
    cfg = _compose(*_kitti(tmp_path), f"experiment={experiment}", "model.depth_net.pretrained=false")
    validate(cfg)
    assert (cfg.data.height, cfg.data.width, cfg.trainer.max_epochs) == (128, 416, 20)
    assert list(cfg.model.scheduler.milestones) == [15] and cfg.model.optimizer.lr == 1e-4
    module = hydra.utils.instantiate(cfg.model)
    head = module.depth_net.decoder.head(0)
    if "monodepth2" in experiment:
        assert head.num_bins is None
    else:
        assert head.num_bins == cfg.bins and head.temperature == cfg.temperature


@pytest.mark.parametrize(
    "experiment, strategy, bins, tau, alpha3",
    [
        ("t1_ud32", "UniformHead", 32, 1.0, 0.0),
        ("t1_sid128", "SpacingIncreasingHead", 128, 1.0, 0.0),
        ("t1_addv32", "AdaptiveBinsHead", 32, 0.5, 1.0),
        ("t2_addv64", "AdaptiveBinsHead", 64, 0.5, 1.0),
        ("t2_addv32_no_uniformizing", "AdaptiveBinsHead", 32, 0.5, 0.0),
        ("t2_addv32_no_sharpening", "AdaptiveBinsHead", 32, 1.0, 1.0),
        ("t2_addv32_no_both", "AdaptiveBinsHead", 32, 1.0, 0.0),
    ],
)
def test_experiment_values_match_the_paper(experiment, strategy, bins, tau, alpha3, tmp_path):
    cfg = _compose(*_kitti(tmp_path), f"experiment={experiment}")
    assert cfg.discretization._target_.endswith(strategy)
    assert (cfg.bins, cfg.temperature, cfg.loss.uniformizing_weight) == (bins, tau, alpha3)
    assert cfg.model.depth_net.pretrained is True
    assert cfg.loss.uniformizing_norm == "abs" and cfg.model.optimizer.lr == 1e-4 and cfg.data.batch_size == 12


def test_bins_and_temperature_are_plain_sweepable_values():
    cfg = _compose("discretization=sid", "bins=64", "temperature=1.0")
    assert isinstance(cfg.bins, int) and cfg.discretization.num_bins == 64 and cfg.discretization.temperature == 1.0
    head = hydra.utils.instantiate(cfg.discretization)(16, depth_range=DepthRange(cfg.min_depth, cfg.max_depth))  # as DepthNet builds it
    assert head.num_bins == 64
    with pytest.raises(ValueError, match="needs the network's depth range"):
        hydra.utils.instantiate(cfg.discretization)(16)


def test_defaults_are_the_offline_main_job():
    cfg = _compose()
    assert cfg.discretization._target_.endswith("AdaptiveBinsHead") and cfg.bins == 32 and cfg.temperature == 0.5
    assert cfg.model.depth_net.pretrained is False and cfg.data.synth is not None
    assert cfg.loss.uniformizing_norm == "squared"  # experiment/main.yaml says why
    assert cfg.logger.wandb.mode in ("offline", "disabled", "online")
    validate(cfg)


def test_optuna_search_and_submitit_launchers_compose():
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("train", overrides=["hparams_search=optuna"], return_hydra_config=True)
        slurm = compose("train", overrides=["hydra/launcher=submitit_slurm"], return_hydra_config=True)
        local = compose("train", overrides=["hydra/launcher=submitit_local"], return_hydra_config=True)
        ours = {name: compose("train", overrides=[f"hydra/launcher={name}"], return_hydra_config=True).hydra.launcher for name in ("slurm", "local")}
    assert ours["slurm"]._target_.endswith("SlurmLauncher") and ours["slurm"].signal_delay_s == 300 and ours["slurm"].max_num_timeout == 30
    assert ours["local"]._target_.endswith("LocalLauncher") and ours["local"].max_num_timeout == 10
    assert set(cfg.hydra.sweeper.params) == {"temperature", "loss.uniformizing_weight"}
    assert "OptunaSweeper" in cfg.hydra.sweeper._target_ and cfg.optimized_metric == "test/abs_rel"
    assert "SlurmLauncher" in slurm.hydra.launcher._target_ and "LocalLauncher" in local.hydra.launcher._target_


@pytest.mark.parametrize(
    "override, message",
    [
        ("bins=1", r"bins=1: the number of bins must be an integer >= 2"),
        ("bins=2.5", r"bins=2.5"),
        ("temperature=0", r"temperature=0: tau must lie in \(0, 1\]"),
        ("temperature=1.5", r"temperature=1.5"),
        ("discretization._target_=depthbins.discretization.Nope", r"not a known strategy"),
        ("data.height=100", r"data.height=100: the resolution must be a positive multiple of 32"),
        ("data.width=200", r"data.width=200"),
        ("data.frame_offsets=[-1,1]", r"data.frame_offsets=\[-1, 1\]: must start with 0 \(the target frame\)"),
        ("data.frame_offsets=[-1,0,1]", r"data.frame_offsets=\[-1, 0, 1\]: must start with 0"),  # once passed here and failed in the model
        ("data.frame_offsets=[0]", r"needs at least one source frame besides 0 \(or data.stereo=true"),
        ("data.frame_offsets=[0,1,1]", r"must be distinct"),
        ("model.depth_net.num_layers=20", r"num_layers=20"),
        ("seed=abc", r"seed='abc': the seed must be a non-negative integer"),
        ("model.optimizer.lr=inf", r"model.optimizer.lr=inf: the learning rate must be a finite positive number"),
        ("model.optimizer.lr=-1e-4", r"model.optimizer.lr=-0.0001"),
        ("guard.nonfinite=maybe", r"guard.nonfinite='maybe': must be stop, skip or off"),
        ("discretization.logits_kernel=5", r"discretization.logits_kernel=5: the logits convolution's kernel must be one of \(3, 1\)"),
    ],
)
def test_invalid_values_are_rejected_with_the_key(override, message):
    with pytest.raises(ConfigError, match=message):
        validate(_compose(override))


@pytest.mark.parametrize("strategy", ["addv", "ud", "sid", "per_pixel"])
def test_every_volume_head_takes_the_logits_kernel_from_its_group(strategy):
    from depthbins.discretization import STRATEGIES

    for kernel in (3, 1):
        cfg = _compose(f"discretization={strategy}", f"discretization.logits_kernel={kernel}")
        validate(cfg)
        kwargs = {"depth_range": DepthRange(0.1, 100.0)} if strategy in ("ud", "sid") else {}
        head = hydra.utils.instantiate(cfg.discretization)(16, **kwargs)
        assert isinstance(head, STRATEGIES[strategy]) and head.prob.logits.conv.weight.shape == (cfg.bins, 16, kernel, kernel)


def test_missing_paths_are_rejected(tmp_path):
    cfg = _compose("data=kitti", f"data.root={tmp_path / 'nope'}", f"data.split_dir={tmp_path}")
    with pytest.raises(ConfigError, match=r"data.root=.*nope.* does not exist"):
        validate(cfg)


def test_unknown_strategy_group_is_a_hydra_error():
    from hydra.errors import MissingConfigException

    with pytest.raises(MissingConfigException, match="discretization"):
        _compose("discretization=dorn")


def test_configured_adam_is_fused_and_updates_like_the_default_one(tmp_path):
    """``model.optimizer.fused``: one kernel instead of Adam's per-tensor loop, the same update."""
    import torch

    cfg = _compose(*_kitti(tmp_path))
    params = [torch.nn.Parameter(torch.randn(s, generator=torch.Generator().manual_seed(i))) for i, s in enumerate([(8, 3, 3, 3), (8,), (300,)])]
    fused = hydra.utils.instantiate(cfg.model.optimizer)(params)
    assert fused.defaults["fused"] is True and fused.defaults["lr"] == 1e-4
    ref_params = [torch.nn.Parameter(p.detach().clone()) for p in params]
    plain = torch.optim.Adam(ref_params, lr=1e-4, foreach=False)
    gen = torch.Generator().manual_seed(7)
    for _ in range(5):
        for p, q in zip(params, ref_params):
            p.grad = torch.randn(p.shape, generator=gen) * 1e-2
            q.grad = p.grad.clone()
        fused.step()
        plain.step()
    for p, q in zip(params, ref_params):
        torch.testing.assert_close(p.detach(), q.detach(), rtol=1e-6, atol=1e-7)
    moved = max(float((p.detach() - torch.randn(p.shape, generator=torch.Generator().manual_seed(i))).abs().max()) for i, p in enumerate(params))
    assert moved > 1e-4  # the steps did move the parameters (5 steps of lr 1e-4)


@pytest.mark.parametrize("overrides, epochs, steps", [
    ((), 3, -1),                                                   # the main job: 3 epochs
    (("trainer=smoke",), 1, 2),                                    # a named trainer group is not undone by the default experiment
    (("experiment=mini_t1_addv32", "trainer=smoke"), 1, 2),
    (("experiment=mini_t1_addv32", "trainer=ddp"), 3, -1),         # another trainer keeps the row's budget
    (("experiment=t1_addv32",), 20, -1),
    (("trainer=smoke", "trainer.max_epochs=5"), 5, 2),             # a key still wins over its group
])
def test_a_trainer_group_named_on_the_command_line_keeps_its_budget(overrides, epochs, steps):
    cfg = _compose(*overrides)
    assert (cfg.trainer.max_epochs, cfg.trainer.max_steps) == (epochs, steps)
