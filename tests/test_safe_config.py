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
