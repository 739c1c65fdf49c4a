"""depthbins-eval and depthbins-predict on a tiny trained checkpoint."""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest

from tests.app import warm
from tests.app.helpers import BIN, data_args, env, train

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tiny_ckpt(kitti_tree, module_dir):
    run_dir = module_dir / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "bins=8", "test=false", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-2000:]
    return run_dir / "checkpoints" / "last.ckpt"


def _run(cmd, *args):
    return warm.run([str(BIN / cmd), *args], env=env(), timeout=300)


def test_eval_prints_table_and_writes_next_to_checkpoint(tiny_ckpt):
    out = _run("depthbins-eval", f"ckpt_path={tiny_ckpt}")
    assert out.returncode == 0, out.stderr[-2000:]
    assert re.search(r"Abs Rel \| +Sq Rel \| +RMSE \| +RMSE log \| +δ<1.25", out.stdout)
    first = tiny_ckpt.parent / "last.eval" / "metrics.json"
    metrics = json.loads(first.read_text())["metrics"]
    assert 0 < metrics["test/abs_rel"] < 10 and metrics["test/count"] > 0
    # the plain network gives the inference copy's numbers; a data.<key> override keeps the
    # checkpoint's own data config (eval.yaml's default data would point elsewhere)
    again = _run("depthbins-eval", f"ckpt_path={tiny_ckpt}", "fast_inference=false", "data.eval_batch_size=3")
    assert again.returncode == 0, again.stderr[-2000:]
    assert json.loads(first.read_text())["metrics"] == metrics  # kept; the new result has a time stamp
    (second,) = tiny_ckpt.parent.glob("last.eval_*")
    plain = json.loads((second / "metrics.json").read_text())["metrics"]
    assert plain.keys() == metrics.keys()
    for key, value in metrics.items():
        # an uncertainty's ranking of near-equal pixels moves with the inference copy's 1e-6 round-off
        # (a tie moved across one of the curve's 50 steps shifts an RMSE-based AUSE/AURG, in metres, by
        # ~4e-4 on this tiny split; the AbsRel and δ ones are unitless and ~10x smaller)
        if key.startswith(("test/ause", "test/aurg")):
            tolerance = dict(abs=1e-3 if "_rmse/" in key else 1e-4)
        else:
            tolerance = dict(rel=1e-5, abs=1e-7)
        assert plain[key] == pytest.approx(value, **tolerance), key
    import time

    time.sleep(1.1)  # result folders are time-stamped to the second
    pp = _run("depthbins-eval", f"ckpt_path={tiny_ckpt}", "post_process=true")
    assert pp.returncode == 0, pp.stderr[-2000:]
    pp_metrics = json.loads(sorted(tiny_ckpt.parent.glob("last.eval_*"))[-1].joinpath("metrics.json").read_text())["metrics"]
    assert pp_metrics["test/abs_rel"] != metrics["test/abs_rel"]  # the flipped pass changed the prediction
    bad = _run("depthbins-eval", f"ckpt_path={tiny_ckpt.parent / 'nope.ckpt'}")
    assert bad.returncode != 0 and "does not exist" in bad.stderr


def test_predict_image_folder_and_video_any_size(tiny_ckpt, tmp_path):
    rng = np.random.default_rng(0)
    img = (rng.random((101, 157, 3)) * 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "odd.png"), img)
    out = _run("depthbins-predict", f"ckpt_path={tiny_ckpt}", f"input={tmp_path / 'odd.png'}", f"output_dir={tmp_path / 'o1'}")
    assert out.returncode == 0, out.stderr[-2000:]
    depth = np.load(tmp_path / "o1" / "odd_depth.npy")
    assert depth.shape == (101, 157) and np.isfinite(depth).all() and (depth > 0).all()
    assert cv2.imread(str(tmp_path / "o1" / "odd_disp.png")).shape == (101, 157, 3)
    unc = np.load(tmp_path / "o1" / "odd_uncertainty.npz")
    assert unc["entropy"].shape == (101, 157) and (unc["entropy"] >= 0).all() and (unc["entropy"] <= np.log(8) + 1e-4).all()
    again = _run("depthbins-predict", f"ckpt_path={tiny_ckpt}", f"input={tmp_path / 'odd.png'}", f"output_dir={tmp_path / 'o1'}")
    assert again.returncode != 0 and "force=true" in again.stderr
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(2):
        cv2.imwrite(str(folder / f"f{i}.jpg"), img)
    assert _run("depthbins-predict", f"ckpt_path={tiny_ckpt}", f"input={folder}").returncode == 0
    assert sorted(p.name for p in (tmp_path / "frames_depth").glob("*_depth.npy")) == ["f0_depth.npy", "f1_depth.npy"]
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (157, 101))
    for _ in range(3):
        writer.write(img)
    writer.release()
    assert _run("depthbins-predict", f"ckpt_path={tiny_ckpt}", f"input={video}", f"output_dir={tmp_path / 'v'}").returncode == 0
    assert len(list((tmp_path / "v").glob("clip_*_disp.png"))) == 3


def test_predict_goes_through_a_folder_with_bad_files_and_keeps_outputs_apart(tiny_ckpt, tmp_path):
    rng = np.random.default_rng(1)
    img = (rng.random((64, 96, 3)) * 255).astype(np.uint8)
    folder = tmp_path / "mixed"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), img)
    cv2.imwrite(str(folder / "a.jpg"), img[:, ::-1])
    cv2.imwrite(str(folder / "b.jpg"), img)
    good = (folder / "b.jpg").read_bytes()
    (folder / "cut.jpg").write_bytes(good[: len(good) // 2])  # truncated: OpenCV would decode it with grey rows
    (folder / "junk.png").write_bytes(b"not a png at all")
    out = _run("depthbins-predict", f"ckpt_path={tiny_ckpt}", f"input={folder}", f"output_dir={tmp_path / 'out'}")
    assert out.returncode == 1
    assert "2 input(s) could not be read" in out.stderr
    assert f"{folder / 'cut.jpg'}: truncated JPEG" in out.stderr and f"{folder / 'junk.png'}: " in out.stderr
    assert "wrote 3 prediction(s)" in out.stdout
    names = sorted(p.name for p in (tmp_path / "out").glob("*_depth.npy"))
    assert names == ["a_jpg_depth.npy", "a_png_depth.npy", "b_depth.npy"]  # a.png and a.jpg do not overwrite each other
    assert not np.array_equal(np.load(tmp_path / "out" / "a_jpg_depth.npy"), np.load(tmp_path / "out" / "a_png_depth.npy"))
    # an output folder that cannot be created: one clear line, no traceback
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    bad = _run("depthbins-predict", f"ckpt_path={tiny_ckpt}", f"input={folder / 'b.jpg'}", f"output_dir={blocker / 'sub'}")
    assert bad.returncode == 1 and "depthbins-predict: could not write" in bad.stderr and "Traceback" not in bad.stderr


def test_failed_image_writes_are_errors(tmp_path, monkeypatch):
    from depthbins.app import predict
    from depthbins.files import WriteError

    result = {"disp": np.ones((4, 6), np.float32), "depth": np.ones((4, 6), np.float32)}
    monkeypatch.setattr(predict.cv2, "imwrite", lambda *a, **k: False)
    with pytest.raises(WriteError, match="x_disp.png"):
        predict.write_outputs(tmp_path, "x", result, force=False)
    monkeypatch.undo()

    def no_permission(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(predict.tempfile, "NamedTemporaryFile", no_permission)
    with pytest.raises(WriteError, match="permission denied"):
        predict.check_writable(tmp_path / "ro")


def test_one_builder_for_the_evaluation_stack(tiny_ckpt):
    """load_module takes the evaluation options as constructor arguments (None: as trained) and
    eval_datamodule rebuilds the checkpoint's data with capped, non-persistent workers."""
    from depthbins.stack import eval_datamodule, load_module

    module, cfg = load_module(tiny_ckpt)
    assert (module.post_process, module.fast_inference) == (False, True)
    assert module.test_metric.median_scaling is True and module.test_metric.scale_factor == 1.0
    assert not module.training
    module, cfg = load_module(tiny_ckpt, post_process=True, fast_inference=False, median_scaling=False, scale_factor=5.4)
    assert (module.post_process, module.fast_inference) == (True, False)
    assert module.test_metric.median_scaling is False and module.test_metric.scale_factor == 5.4
    assert module.val_metric.scale_factor == 5.4
    dm = eval_datamodule(cfg, max_workers=0)
    assert dm.num_workers == 0
    dm.setup("test")
    assert len(dm.test_set) == len(dm.gt_depths) > 0


def test_eval_scores_the_volumes_uncertainty_without_being_asked_and_saves_predictions(tiny_ckpt, kitti_tree):
    import csv

    from depthbins.data.kitti.ground_truth import load_gt_depths
    from tests.app.helpers import restated_from_saved

    out = _run("depthbins-eval", f"ckpt_path={tiny_ckpt}", "save_predictions=true", "uncertainty=[entropy,depth_std,post]")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Uncertainty (entropy, depth_std, post):" in out.stdout and re.search(r"source \| AUSE Abs Rel \| AURG Abs Rel", out.stdout)
    folder = sorted(tiny_ckpt.parent.glob("last.eval*"), key=lambda p: p.stat().st_mtime)[-1]
    metrics = json.loads((folder / "metrics.json").read_text())["metrics"]
    assert {f"test/{k}_{m}/{s}" for k in ("ause", "aurg") for m in ("abs_rel", "rmse", "a1") for s in ("entropy", "depth_std", "post")} <= metrics.keys()
    assert (folder / "sparsification.png").is_file()
    with open(folder / "per_image.csv") as f:
        rows = list(csv.DictReader(f))
    assert "ause_abs_rel/entropy" in rows[0] and "aurg_a1/post" in rows[0]
    # the saved predictions, scored again from the files alone (Monodepth2's resize, mask and median
    # scaling, then the protocol restated with masks) give the recorded figures
    disps = np.load(folder / "disps.npy")
    gts = load_gt_depths(kitti_tree[1] / "gt_depths.npz")
    assert disps.shape == (len(gts), 64, 192)
    for source in ("entropy", "depth_std", "post"):
        unc = np.load(folder / f"uncertainty_{source}.npy")
        assert unc.shape == disps.shape and (unc >= 0).all()
        per = restated_from_saved(disps, unc, gts)
        for k, m in enumerate(("abs_rel", "rmse", "a1")):
            assert metrics[f"test/ause_{m}/{source}"] == pytest.approx(np.mean([r[m][0] for r in per]), abs=1e-4), (source, m)
            assert metrics[f"test/aurg_{m}/{source}"] == pytest.approx(np.mean([r[m][1] for r in per]), abs=1e-4), (source, m)
    default = _run("depthbins-eval", f"ckpt_path={tiny_ckpt}")  # the volume's sources, unasked
    assert default.returncode == 0 and "Uncertainty (entropy, std, depth_std):" in default.stdout
    bad = _run("depthbins-eval", f"ckpt_path={tiny_ckpt}", "uncertainty=[entropy,wobble]")
    assert bad.returncode != 0 and "uncertainty=wobble: unknown source; choose from entropy, std, depth_std, post" in bad.stderr


def test_the_continuous_head_is_scored_on_post_and_refuses_volume_sources(kitti_tree, tmp_path):
    run_dir = tmp_path / "continuous"
    trained = train(*data_args(kitti_tree), "debug=fast", "discretization=continuous", "test=false", f"hydra.run.dir={run_dir}")
    assert trained.returncode == 0, trained.stderr[-2000:]
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    plain = _run("depthbins-eval", f"ckpt_path={ckpt}")
    assert plain.returncode == 0 and "Uncertainty" not in plain.stdout
    post = _run("depthbins-eval", f"ckpt_path={ckpt}", "uncertainty=post")
    assert post.returncode == 0 and "Uncertainty (post):" in post.stdout, post.stderr[-2000:]
    volume = _run("depthbins-eval", f"ckpt_path={ckpt}", "uncertainty=[std,entropy]")
    assert volume.returncode != 0
    assert "uncertainty=std,entropy reads a probability volume, which the ContinuousHead does not have; its sources: post" in volume.stderr


def test_predict_writes_each_chosen_source_with_its_colour_range(tiny_ckpt, tmp_path):
    img = (np.random.default_rng(2).random((70, 130, 3)) * 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "x.png"), img)
    out = _run("depthbins-predict", f"ckpt_path={tiny_ckpt}", f"input={tmp_path / 'x.png'}", f"output_dir={tmp_path / 'o'}",
               "uncertainty=[depth_std,post]")
    assert out.returncode == 0, out.stderr[-2000:]
    unc = np.load(tmp_path / "o" / "x_uncertainty.npz")
    assert sorted(unc.files) == ["depth_std", "depth_std_range", "post", "post_range"]
    assert unc["depth_std"].shape == (70, 130) and (unc["depth_std"] >= 0).all() and unc["depth_std"].max() < 100  # metres
    assert unc["post_range"][0] == 0 and unc["post_range"][1] == pytest.approx(np.percentile(unc["post"], 99), rel=1e-5)
    assert cv2.imread(str(tmp_path / "o" / "x_post.png")).shape == (70, 130, 3) and not (tmp_path / "o" / "x_entropy.png").exists()
