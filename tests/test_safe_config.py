"""A config read from a checkpoint or a run directory is data: a ``_target_`` it chooses never runs.

The gadget is the one a shared checkpoint could carry: ``torch.load(weights_only=False)`` of a
base64 pickle whose ``__reduce__`` runs a shell command that creates a marker file. The entry
points' subprocess tests are in ``tests/app/test_checkpoint_trust.py``.
"""

from __future__ import annotations

import base64
import os
import pickle
from pathlib import Path

import pytest
import torch

from depthbins.config import ConfigError
from depthbins.safe_config import TRUSTED_ENV, checked, target_problems, trusted_targets


class _Payload:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def gadget(marker: Path) -> dict:
    """A config node that, instantiated, runs ``touch marker``."""
    blob = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    return {"_target_": "torch.load", "weights_only": False,
            "f": {"_target_": "io.BytesIO", "initial_bytes": {"_target_": "base64.b64decode", "s": blob}}}


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "PWNED"
    yield path
    assert not path.exists(), "a config from a file ran code"


def test_the_gadget_really_runs_code_when_instantiated(tmp_path):
    """The control: without the check, Hydra runs the payload (so the refusals below mean something)."""
    import hydra

    path = tmp_path / "ran"
    with pytest.raises(Exception):
        hydra.utils.instantiate(gadget(path))  # torch.load of what os.system returned fails afterwards
    assert path.exists()


def test_every_untrusted_target_is_named_with_its_key(marker):
    cfg = {"model": {"_target_": "depthbins.lightning.module.DepthModule", "depth_net": {"_target_": "depthbins.networks.DepthNet",
                                                                                         "weights_path": gadget(marker)}},
           "data": {"augs": [{"_target_": "os.system", "command": "true"}]}}
    problems = target_problems(cfg)
    assert [p.split("=")[0] for p in problems] == ["model.depth_net.weights_path._target_", "model.depth_net.weights_path.f._target_",
                                                  "model.depth_net.weights_path.f.initial_bytes._target_", "data.augs[0]._target_"]
    with pytest.raises(ConfigError, match=r"ckpt: refused to build from this config: model\.depth_net\.weights_path\._target_='torch\.load'"):
        checked(cfg, "ckpt")


def test_the_projects_own_targets_pass_and_the_result_is_resolved_plain_values():
    cfg = {"bins": 8, "model": {"_target_": "depthbins.lightning.module.DepthModule", "bins": "${bins}",
                                "optimizer": {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-4},
                                "cb": {"_target_": "depthbins.lightning.callbacks.SignalAtStep", "step": 1}}}  # a package class outside conf/
    out = checked(cfg, "ckpt")
    assert out.model.bins == 8 and "${" not in str(out)
    assert {"torch.optim.Adam", "depthbins.lightning.module.DepthModule", "lightning.pytorch.Trainer"} <= trusted_targets()


@pytest.mark.parametrize("target", ["depthbins.files.atomic_write_text", "depthbins.nope.Class", "depthbins.safe_config.os", "subprocess.run", 3])
def test_functions_unknown_names_and_non_strings_are_refused(target):
    with pytest.raises(ConfigError, match="_target_"):
        checked({"x": {"_target_": target}}, "ckpt")


def test_a_user_trusts_their_own_class_by_environment_not_by_file(monkeypatch):
    with pytest.raises(ConfigError, match=TRUSTED_ENV):
        checked({"head": {"_target_": "collections.OrderedDict"}}, "ckpt")
    monkeypatch.setenv(TRUSTED_ENV, "mine.Head, collections.OrderedDict")
    assert checked({"head": {"_target_": "collections.OrderedDict"}}, "ckpt").head._target_ == "collections.OrderedDict"


def test_a_config_that_does_not_resolve_is_refused_naming_the_source():
    with pytest.raises(ConfigError, match="ckpt: its config cannot be read as plain values"):
        checked({"a": "${nope}"}, "ckpt")


def _gadget_checkpoint(tmp_path: Path, marker: Path, where: str) -> Path:
    cfg = {"seed": 0, "bins": 8, "temperature": 0.5,
           "model": {"_target_": "depthbins.lightning.module.DepthModule", "depth_net": {"_target_": "depthbins.networks.DepthNet"}},
           "data": {"_target_": "depthbins.data.datamodule.KittiDataModule", "root": str(tmp_path), "height": 64, "width": 192}}
    node = cfg["model"]["depth_net"] if where == "model" else cfg["data"]
    node["weights_path" if where == "model" else "root"] = gadget(marker)
    path = tmp_path / f"gadget_{where}.ckpt"
    torch.save({"state_dict": {}, "depthbins_config": cfg}, path)
    return path


@pytest.mark.parametrize("where", ["model", "data"])
def test_load_module_and_the_notebooks_loader_refuse_the_gadget(tmp_path, marker, where):
    from depthbins.notebook_utils import _datamodule
    from depthbins.stack import eval_datamodule, load_module

    path = _gadget_checkpoint(tmp_path, marker, where)
    if where == "model":
        with pytest.raises(ConfigError, match=r"gadget_model\.ckpt: refused .*model\.depth_net\.weights_path\._target_='torch\.load'"):
            load_module(path)
    else:
        from omegaconf import OmegaConf

        cfg = OmegaConf.create(torch.load(path, weights_only=True)["depthbins_config"])
        with pytest.raises(ConfigError, match=r"refused .*data\.root\._target_='torch\.load'"):
            eval_datamodule(cfg)
        with pytest.raises(ConfigError, match=r"data\.root\._target_"):
            _datamodule(OmegaConf.to_container(cfg), "test")


def pickle_file(tmp_path: Path, marker: Path) -> Path:
    """A pickle whose load runs ``touch marker`` (what ``numpy.load(allow_pickle=True)`` would open)."""
    path = tmp_path / "payload.pkl"
    path.write_bytes(pickle.dumps(_Payload(marker)))
    return path


def escaped_gadget(tmp_path: Path, marker: Path) -> str:
    """The outside probe's gadget: an escaped interpolation that one resolution turns into a live
    ``oc.create`` of a ``numpy.load`` of a pickle (issue 35 §1)."""
    return r"\${oc.create:{_target_: numpy.load, file: '" + str(pickle_file(tmp_path, marker)) + "', allow_pickle: true}}"


def open_gadget(target: Path) -> str:
    """The probe's second gadget: ``builtins.open(mode=w)`` of a file outside the run."""
    return r"\${oc.create:{_target_: builtins.open, file: '" + str(target) + "', mode: w}}"


def test_the_escaped_gadget_runs_code_without_the_check(tmp_path):
    """The control: resolved once and handed to Hydra as before, the escaped interpolation runs the pickle."""
    import hydra
    from omegaconf import OmegaConf

    ran = tmp_path / "ran"
    cfg = {"_target_": "builtins.dict", "evil": escaped_gadget(tmp_path, ran)}
    hydra.utils.instantiate(OmegaConf.create(OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)))
    assert ran.exists()


@pytest.mark.parametrize("interpolations", [True, False])
def test_an_escaped_interpolation_is_refused_naming_its_key(tmp_path, marker, interpolations):
    cfg = {"model": {"_target_": "depthbins.networks.DepthNet", "depth_net": {"evil": escaped_gadget(tmp_path, marker)}}}
    with pytest.raises(ConfigError, match=r"ckpt: refused to build from this config: model\.depth_net\.evil=") as err:
        checked(cfg, "ckpt", interpolations=interpolations)
    assert ("stored resolved" if not interpolations else "never resolves twice") in str(err.value)


def test_a_checkpoint_config_refuses_any_interpolation_a_run_folder_resolves_its_own():
    cfg = {"bins": 8, "model": {"bins": "${bins}"}, "data": {"root": "${oc.env:HOME}/kitti"}}
    with pytest.raises(ConfigError, match=r"model\.bins='\$\{bins\}'; data\.root="):
        checked(cfg, "ckpt", interpolations=False)
    assert checked(cfg, "run").model.bins == 8


def test_open_gadget_writes_nothing(tmp_path):
    target = tmp_path / "written_outside"
    with pytest.raises(ConfigError, match=r"model\.x="):
        checked({"model": {"x": open_gadget(target)}}, "ckpt")
    assert not target.exists()


def test_for_evaluation_keeps_what_a_rebuild_needs_and_no_folder_to_write():
    from depthbins.safe_config import for_evaluation
    from omegaconf import OmegaConf

    cfg = OmegaConf.create({"bins": 8, "seed": 3, "model": {"a": 1}, "discretization": {"_target_": "x"},
                            "data": {"root": "/data", "cache_dir": "/home/me", "synth": {"drives": 2}},
                            "callbacks": {"c": {"dirpath": "/x"}}, "logger": {"csv": {"save_dir": "/y"}}, "paths": {"log_dir": "/z"},
                            "trainer": {"default_root_dir": "/w"}})
    out = OmegaConf.to_container(for_evaluation(cfg))
    assert out == {"bins": 8, "seed": 3, "model": {"a": 1}, "discretization": {"_target_": "x"},
                   "data": {"root": "/data", "cache_dir": None, "synth": None}}


def test_write_problems_name_every_folder_outside_the_run(tmp_path):
    from depthbins.safe_config import confine_writes, write_problems
    from omegaconf import OmegaConf

    run = tmp_path / "run"
    cfg = OmegaConf.create({"callbacks": {"ok": {"dirpath": str(run / "checkpoints")}, "bad": {"dirpath": str(tmp_path / "elsewhere")},
                                          "climb": {"dirpath": str(run / ".." / "up")}},
                            "logger": {"csv": {"save_dir": str(run), "name": "../../out"}, "tb": {"save_dir": "/tmp/tb"}},
                            "trainer": {"default_root_dir": str(run)}, "data": {"cache_dir": "/not/checked/here"}})
    assert [p.split("=")[0] for p in write_problems(cfg, run)] == ["callbacks.bad.dirpath", "callbacks.climb.dirpath", "logger.csv.name",
                                                                  "logger.tb.save_dir"]
    with pytest.raises(ConfigError, match=r"resume=run: refused: callbacks\.bad\.dirpath=.* would write outside the run directory"):
        confine_writes(cfg, run, "resume=run")
    confine_writes(OmegaConf.create({"callbacks": {"ok": {"dirpath": str(run / "checkpoints")}}}), run, "resume=run")


def test_a_checkpoint_of_an_earlier_version_rebuilds_without_its_retired_execution_keys(tmp_path):
    """A checkpoint written before ``accel.product_weight_grad`` (and the objective's staging keys)
    left the config carries them, and ``model.product_weight_grad`` among the LightningModule's
    arguments: :data:`~depthbins.config.RETIRED_KEYS` are dropped on reading, so the model rebuilds
    with the same weights."""
    import hydra
    from omegaconf import OmegaConf

    from depthbins.config import RETIRED_KEYS
    from depthbins.stack import compose_config, load_module

    cfg = compose_config(["discretization=addv", "bins=8", "data.height=64", "data.width=192"])
    module = hydra.utils.instantiate(cfg.model)
    old = {}
    for key in cfg:  # what a checkpoint keeps (the paths and loggers need a Hydra run, and evaluation reads none of them)
        if key in ("model", "data", "loss", "accel", "discretization") or not OmegaConf.is_config(cfg[key]):
            old[key] = OmegaConf.to_container(cfg[key], resolve=True) if OmegaConf.is_config(cfg[key]) else cfg[key]
    old["model"]["product_weight_grad"] = old["accel"]["product_weight_grad"] = True
    old["loss"]["staged_backward"] = old["model"]["objective"]["staged_backward"] = True
    assert {"model.product_weight_grad", "accel.product_weight_grad", "loss.staged_backward"} <= set(RETIRED_KEYS)
    path = tmp_path / "earlier.ckpt"
    torch.save({"state_dict": module.state_dict(), "depthbins_config": old}, path)
    loaded, rebuilt = load_module(path)
    assert "product_weight_grad" not in rebuilt.model and "product_weight_grad" not in rebuilt.get("accel", {})
    weights = loaded.state_dict()
    for name, value in module.state_dict().items():
        assert torch.equal(weights[name], value), name
