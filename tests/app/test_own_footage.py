"""Your own footage end to end: a synthetic street video → depthbins-prepare-video → depthbins-train
data=folder → depth better than a constant on ground truth kept aside; and ONNX against the eager
model for two heads. The README's own-footage block (``tests/app/test_readme.py``) runs the same
commands on to depthbins-export and ``examples/onnx_predict.py``, at two steps."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest
import torch

from tests.app import warm
from tests.app.helpers import BIN, env, status, train


def _video(frames: list[Path], path: Path, still_at: int | None = None, still: int = 0) -> None:
    images = [cv2.imread(str(f)) for f in frames]
    if still_at is not None:  # the camera stops: the same view again and again
        images = images[: still_at + 1] + [images[still_at]] * still + images[still_at + 1 :]
    h, w = images[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    for image in images:
        writer.write(image)
    writer.release()


@pytest.mark.slow
def test_a_street_video_trains_a_model_that_beats_a_constant_depth(tmp_path):
    from depthbins.data.kitti.splits import read_split_file
    from depthbins.data.synthetic.generator import SynthConfig, generate_dataset

    # a street (the generator's, its depth known) filmed as videos; one drive is kept aside with its ground truth
    raw = tmp_path / "raw"
    split_dir = generate_dataset(SynthConfig(root=str(raw), drives=5, frames=30, test_drives=1, seed=3, image_scale=0.25, ext="jpg",
                                             azimuth_step=1.0, val_fraction=0.2, test_stride=3, workers=1), progress=False)
    aside = {e.folder for e in read_split_file(split_dir / "test_files.txt")}
    videos = tmp_path / "videos"
    videos.mkdir()
    drives = [d for d in sorted(raw.glob("*/*_sync")) if d.relative_to(raw).as_posix() not in aside]
    for i, drive in enumerate(drives):
        _video(sorted((drive / "image_02" / "data").glob("*.jpg")), videos / f"{drive.name}.avi", still_at=10 if i == 0 else None, still=8)
    mine = tmp_path / "mine"
    prepared = warm.run([str(BIN / "depthbins-prepare-video"), f"input={videos}", f"output={mine}", "fps=10", "hfov=81.5"], env=env(), timeout=300)
    assert prepared.returncode == 0, prepared.stderr[-2000:]
    assert "38 frames read (10 fps), 38 at the target rate, 30 kept, 8 dropped as static" in prepared.stdout
    assert prepared.stdout.count("30 kept, 0 dropped as static") == len(drives) - 1
    assert "intrinsics from hfov=81.5°" in prepared.stderr

    run_dir = tmp_path / "run"
    out = train("data=folder", f"data.root={mine}", "logger=csv", "trainer=smoke", "trainer.max_steps=100", "model.optimizer.lr=2e-4", "trainer.max_epochs=1000",
                "trainer.limit_val_batches=2", "trainer.log_every_n_steps=25", "data.height=64", "data.width=192", "data.batch_size=4",
                "data.num_workers=0", "data.persistent_workers=false", "callbacks.visualize.every_n_steps=0", "callbacks.epoch_checkpoint=null", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    assert status(run_dir)["status"] == "completed"
    metrics = json.loads((run_dir / "metrics.json").read_text())["metrics"]
    assert not any(k.startswith("test/") for k in metrics)  # no ground truth, no test stage
    assert metrics["val/photometric"] < metrics["val/const_photometric"]  # validation without depth: better than one depth per image
    assert not [f for f in status(run_dir).get("health", []) if "recovered_step" not in f]

    # the depth, on the drive kept aside, against its ground truth
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    no_gt = warm.run([str(BIN / "depthbins-eval"), f"ckpt_path={ckpt}"], env=env(), timeout=300)  # its own data has none
    assert no_gt.returncode == 1 and "data=folder has no depth ground truth to test against" in no_gt.stderr and "Traceback" not in no_gt.stderr
    scored = warm.run([str(BIN / "depthbins-eval"), f"ckpt_path={ckpt}", "data=synthetic", f"data.root={raw}", f"data.split_dir={split_dir}",
                       "data.height=64", "data.width=192", "uncertainty=none"], env=env(), timeout=300)
    assert scored.returncode == 0, scored.stderr[-2000:]
    test = json.loads((ckpt.parent / "last.eval" / "metrics.json").read_text())["metrics"]
    assert test["test/abs_rel"] < test["test/const_abs_rel"], test  # measured: 0.42 vs 0.50 (this street, seed 3), 0.37 vs 0.47 (seed 4)

    # an export never writes over a file that is there, and says so before loading anything
    onnx_file = tmp_path / "model.onnx"
    onnx_file.write_bytes(b"an earlier export")
    again = warm.run([str(BIN / "depthbins-export"), f"ckpt_path={ckpt}", "format=onnx", f"output={onnx_file}"], env=env(), timeout=300)
    assert again.returncode != 0 and "exists; pass force=true" in again.stderr
    assert onnx_file.read_bytes() == b"an earlier export"


@pytest.mark.parametrize("strategy", ["continuous", "addv"])
def test_onnx_outputs_equal_the_eager_models_within_1e_4(strategy, tmp_path):
    from depthbins.app.export import ExportableDepthNet, check_onnx, export_onnx
    from depthbins.uncertainty.sources import bin_std, entropy
    from depthbins.networks.inference import inference_copy
    from depthbins.stack import build_model

    net = build_model([f"discretization={strategy}", "bins=32", "data.height=64", "data.width=192"]).depth_net.eval()
    path, checked = export_onnx(net, tmp_path / "model.onnx", 64, 192, metadata={"depthbins.height": "64"})
    assert list(checked) == (["disp"] if strategy == "continuous" else ["disp", "prob", "bins", "entropy", "std"])  # verified before the rename
    errors = check_onnx(net, path, 64, 192, batch=3, atol=1e-4)  # another batch size than the export's: the batch axis is dynamic
    names = ["disp"] if strategy == "continuous" else ["disp", "prob", "bins", "entropy", "std"]
    assert list(errors) == names and max(errors.values()) <= 1e-4
    # the exported uncertainty is depthbins' own (uncertainty/sources.py) and disp the evaluation's
    # network (the BatchNorm-folded inference copy that depthbins-eval and -predict run)
    image = torch.rand(2, 3, 64, 192)
    outs = ExportableDepthNet(net, uncertainty=True)(image)
    with torch.no_grad():
        torch.testing.assert_close(outs[0], inference_copy(net)(image, scales=(0,))[0].disp, atol=1e-5, rtol=1e-4)
    if strategy == "addv":
        torch.testing.assert_close(outs[3], entropy(outs[1]), atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(outs[4], bin_std(outs[1], outs[2]), atol=1e-5, rtol=1e-3)
    import onnx

    assert {p.key: p.value for p in onnx.load(str(path)).metadata_props}["depthbins.height"] == "64"
