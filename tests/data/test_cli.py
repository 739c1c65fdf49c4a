"""The data commands, run as a user would (console scripts, Hydra overrides)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def run(cmd, *overrides, cwd=None):
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    from tests.app import warm

    return warm.run([str(BIN / cmd), *overrides], env=env, cwd=cwd, timeout=300)


def test_check_data_ok_and_failing(kitti_copy):
    root, split_dir = kitti_copy
    ok = run("depthbins-check-data", "data=kitti", f"data.root={root}", f"data.split_dir={split_dir}")
    assert ok.returncode == 0, ok.stderr
    assert "ok:" in ok.stdout
    victim = next(root.rglob("image_02/data/0000000003.jpg"))
    victim.write_bytes(b"garbage")
    bad = run("depthbins-check-data", "data=kitti", f"data.root={root}", f"data.split_dir={split_dir}")
    assert bad.returncode == 1
    assert f"{victim}: not a JPG image (it starts with b'garbage', not the format's signature)" in bad.stdout
    assert "problem(s)" in bad.stderr


def test_export_gt_never_overwrites_without_force(kitti_copy):
    root, split_dir = kitti_copy
    args = ("data=kitti", f"data.root={root}", f"data.split_dir={split_dir}")
    gt = split_dir / "gt_depths.npz"
    before = gt.read_bytes()
    refused = run("depthbins-export-gt", *args)
    assert refused.returncode != 0 and "force=true" in refused.stderr
    assert gt.read_bytes() == before
    forced = run("depthbins-export-gt", *args, "force=true")
    assert forced.returncode == 0, forced.stderr
    assert "depth maps" in forced.stdout


def test_export_gt_writes_monodepth2s_object_array_for_other_tools(kitti_copy):
    import numpy as np

    from depthbins.data.kitti.ground_truth import load_gt_depths

    root, split_dir = kitti_copy
    ours = load_gt_depths(split_dir / "gt_depths.npz")
    out = run("depthbins-export-gt", "data=kitti", f"data.root={root}", f"data.split_dir={split_dir}", "format=monodepth2", "force=true")
    assert out.returncode == 0, out.stderr
    assert "Monodepth2's object-array layout" in out.stdout
    # what Monodepth2's evaluate_depth.py does with it
    theirs = np.load(split_dir / "gt_depths.npz", fix_imports=True, encoding="latin1", allow_pickle=True)["data"]
    assert theirs.dtype == object and theirs.shape == (len(ours),)
    for a, b in zip(theirs, ours):
        np.testing.assert_array_equal(a, b)
    # and depthbins still reads it without unpickling anything but arrays
    for a, b in zip(load_gt_depths(split_dir / "gt_depths.npz"), ours):
        np.testing.assert_array_equal(a, b)
    bad = run("depthbins-export-gt", "data=kitti", f"data.root={root}", f"data.split_dir={split_dir}", "format=pickle", "force=true")
    assert bad.returncode != 0 and "format='pickle' must be one of depthbins, monodepth2" in bad.stderr


def test_make_split_and_synth_refuse_to_overwrite(kitti_copy, tmp_path):
    root, split_dir = kitti_copy
    out = tmp_path / "mysplit"
    made = run("depthbins-make-split", "data=kitti", f"data.root={root}", f"data.split_dir={out}", "test_drives=[2011_09_30_drive_0003_sync]")
    assert made.returncode == 0, made.stderr
    assert (out / "train_files.txt").is_file() and (out / "test_files.txt").is_file()
    again = run("depthbins-make-split", "data=kitti", f"data.root={root}", f"data.split_dir={out}")
    assert again.returncode != 0 and "force=true" in again.stderr
    synth = run("depthbins-synth", f"data.root={root}")
    assert synth.returncode != 0 and "not empty" in synth.stderr
    tiny = tmp_path / "tiny"
    made = run("depthbins-synth", f"data.root={tiny}", "data.synth.drives=2", "data.synth.frames=4", "data.synth.test_drives=1", "data.synth.image_scale=0.1", "data.synth.azimuth_step=2.0", "+data.synth.workers=1", "+data.synth.test_stride=2")
    assert made.returncode == 0, made.stderr
    assert (tiny / "splits" / "gt_depths.npz").is_file()
    assert len(list(tiny.rglob("velodyne_points/data/*.bin"))) == 8
