"""Poggi et al.'s trainable uncertainties through the real entry points: Log, Self-Teaching and Drop
train from the README's commands, depthbins-eval scores each source (sparsification equal to the
protocol restated on the saved predictions; calibration in metres), Boot over one checkpoint is a
zero source, and every bad input is refused before work starts, naming what is wrong."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tests.app import warm
from tests.app.helpers import BIN, data_args, env, train

FAST = ["debug=fast", "trainer.max_steps=2", "callbacks.epoch_checkpoint=null", "test=false"]


def _eval(*args):
    return warm.run([str(BIN / "depthbins-eval"), *args], env=env(), timeout=300)


def _latest_metrics(ckpt):
    folder = sorted(ckpt.parent.glob("last.eval*"), key=lambda p: p.stat().st_mtime)[-1]
    return folder, json.loads((folder / "metrics.json").read_text())["metrics"]


@pytest.fixture(scope="module")
def trained(kitti_tree, module_dir):
    """A Log model (continuous head), a Self-Teaching student of it (ADDV, 8 bins) and a Drop model."""
    root = module_dir
    runs = {}
    for name, args in (("log", ["trained_uncertainty=log", "discretization=continuous"]),
                       ("drop", ["trained_uncertainty=drop", "bins=8"])):
        out = train(*data_args(kitti_tree), *FAST, *args, f"hydra.run.dir={root / name}")
        assert out.returncode == 0, out.stderr[-3000:]
        runs[name] = root / name / "checkpoints" / "last.ckpt"
    out = train(*data_args(kitti_tree), *FAST, "trained_uncertainty=self", f"teacher={runs['log']}", "bins=8", f"hydra.run.dir={root / 'self'}")
    assert out.returncode == 0, out.stderr[-3000:]
    runs["self"] = root / "self" / "checkpoints" / "last.ckpt"
    return runs


def test_each_variant_trains_and_eval_scores_its_source_as_the_protocol_restated_on_saved_predictions(trained, kitti_tree):
    from depthbins.data.kitti.ground_truth import load_gt_depths
    from tests.app.helpers import restated_from_saved

    saved = torch.load(trained["self"], map_location="cpu", weights_only=True)
    assert not any("teacher" in k for k in saved["state_dict"])  # the teacher is not carried in the student
    assert any(k.startswith("model.depth_net.decoder.decoder.14.") for k in saved["state_dict"])  # its σ is
    gts = load_gt_depths(kitti_tree[1] / "gt_depths.npz")
    for name, source in (("log", "log"), ("self", "self"), ("drop", "drop")):
        out = _eval(f"ckpt_path={trained[name]}", "save_predictions=true", "drop_samples=3")
        assert out.returncode == 0, out.stderr[-2000:]
        assert "Uncertainty (" in out.stdout and source in out.stdout.split("Uncertainty (")[1].split(")")[0], out.stdout[-1500:]
        assert "Calibration in metres" in out.stdout
        folder, metrics = _latest_metrics(trained[name])
        assert {f"test/cover{p}/{source}" for p in (50, 80, 95)} | {f"test/nll/{source}"} <= metrics.keys()
        assert all(0 <= metrics[f"test/cover{p}/{source}"] <= 1 for p in (10, 50, 95))
        assert metrics[f"test/cover10/{source}"] <= metrics[f"test/cover50/{source}"] <= metrics[f"test/cover95/{source}"]
        disps, unc = np.load(folder / "disps.npy"), np.load(folder / f"uncertainty_{source}.npy")
        per = restated_from_saved(disps, unc, gts)
        for m in ("abs_rel", "rmse", "a1"):
            assert metrics[f"test/ause_{m}/{source}"] == pytest.approx(np.mean([r[m][0] for r in per]), abs=1e-4), (name, m)


def test_boot_over_one_checkpoint_is_a_zero_source_and_an_ensemble_must_be_of_one_model(trained):
    out = _eval(f"ckpt_path={trained['log']}", "ensemble=[]", "uncertainty=[boot,boot+log]", "save_predictions=true")
    assert out.returncode == 0, out.stderr[-2000:]
    folder, metrics = _latest_metrics(trained["log"])
    assert np.all(np.load(folder / "uncertainty_boot.npy") == 0)
    assert metrics["test/cover95/boot"] == 0.0  # a zero spread holds no ground truth …
    assert metrics["test/cover95/boot+log"] > 0  # … the members' σ does
    other = _eval(f"ckpt_path={trained['log']}", f"ensemble=[{trained['self']}]", "uncertainty=boot")
    assert other.returncode != 0
    assert "ensemble member 2 is a AdaptiveBinsHead of 8 bins over 0.1-100 m with σ (exp), the first a ContinuousHead" in other.stderr
    missing = _eval(f"ckpt_path={trained['log']}", "uncertainty=boot")
    assert missing.returncode != 0 and "boot evaluates an ensemble: give ensemble=[<checkpoint>, …]" in missing.stderr
    wrong = _eval(f"ckpt_path={trained['log']}", "uncertainty=self")
    assert wrong.returncode != 0 and "self reads the σ of a model trained with trained_uncertainty=self (this one was trained with trained_uncertainty=log)" in wrong.stderr


def test_bad_inputs_are_refused_before_any_step(trained, kitti_tree, tmp_path):
    no_teacher = train(*data_args(kitti_tree), *FAST, "trained_uncertainty=self", f"hydra.run.dir={tmp_path / 'a'}")
    assert no_teacher.returncode != 0 and "give loss.teacher=<a depthbins-train checkpoint>" in no_teacher.stderr
    small = train(*data_args(kitti_tree), *FAST, "trained_uncertainty=self", f"teacher={trained['log']}", "data.height=32", "data.width=96",
                  f"hydra.run.dir={tmp_path / 'b'}")
    assert small.returncode != 0 and "was trained at 64x192, the student at 32x96" in small.stderr
    assert not (tmp_path / "b" / "checkpoints").exists() or not any((tmp_path / "b" / "checkpoints").iterdir())
    shallow = train(*data_args(kitti_tree), *FAST, "trained_uncertainty=self", f"teacher={trained['log']}", "max_depth=80",
                    f"hydra.run.dir={tmp_path / 'c'}")
    assert shallow.returncode != 0 and "has the depth range 0.1-100 m, the student 0.1-80 m" in shallow.stderr
    exported = tmp_path / "drop.onnx"
    done = warm.run([str(BIN / "depthbins-export"), f"ckpt_path={trained['drop']}", f"output={exported}", "check=false"], env=env(), timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    drop = _eval(f"ckpt_path={exported}", "uncertainty=drop")
    assert drop.returncode != 0 and "is an exported ONNX model" in drop.stderr and "an exported graph runs without dropout" in drop.stderr


def test_the_students_sigma_is_exported_with_its_source_and_unit(trained, tmp_path):
    import onnx

    path = tmp_path / "self.onnx"
    done = warm.run([str(BIN / "depthbins-export"), f"ckpt_path={trained['self']}", f"output={path}"], env=env(), timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "onnxruntime agrees with the eager model: disp" in done.stdout and "sigma" in done.stdout.split("agrees")[1]
    model = onnx.load(str(path))
    assert [o.name for o in model.graph.output][-1] == "sigma"
    meta = {p.key: p.value for p in model.metadata_props}
    assert (meta["depthbins.sigma"], meta["depthbins.sigma_unit"]) == ("self", "normalised disparity")


def test_predict_writes_the_trained_sigma_under_its_source_name(trained, kitti_tree, tmp_path):
    image = next(kitti_tree[0].glob("*/*_sync/image_02/data/*.jpg"))
    out = warm.run([str(BIN / "depthbins-predict"), f"ckpt_path={trained['self']}", f"input={image}", f"output_dir={tmp_path}"], env=env(), timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    maps = np.load(tmp_path / f"{image.stem}_uncertainty.npz")
    assert "self" in maps.files and "log" not in maps.files  # auto: the student's σ beside its volume's sources
    assert (tmp_path / f"{image.stem}_self.png").is_file() and np.all(maps["self"] > 0)
