"""KITTI reading: calibration, Velodyne ground truth, splits, gt export."""

from __future__ import annotations

import numpy as np
import pytest

from depthbins.data.errors import DataError
from depthbins.data.kitti.calibration import (
    CalibrationError,
    image_size,
    load_calibration,
    normalised_intrinsics,
    read_calib_file,
    write_calib_file,
)
from depthbins.data.kitti.layout import calib_dir, velodyne_path
from depthbins.data.kitti.ground_truth import export_gt_depths, load_gt_depths
from depthbins.data.kitti.make_split import build_split
from depthbins.data.kitti.splits import parse_split_lines, read_split_file
from depthbins.data.kitti.velodyne import generate_depth_map, load_velodyne_points, rasterise
from depthbins.data.synthetic.generator import SynthConfig, SyntheticDrive, calibration
from tests.conftest import TINY
from tests.monodepth2_ref import monodepth2_rasterise


def test_calibration_round_trip(tmp_path):
    c2c, v2c = calibration(SynthConfig(image_scale=1.0), "2011_09_26")
    write_calib_file(tmp_path / "c.txt", c2c)
    back = read_calib_file(tmp_path / "c.txt")
    assert set(back) == set(c2c)
    assert back["calib_time"] == c2c["calib_time"]
    for key, value in c2c.items():
        if not isinstance(value, str):
            np.testing.assert_allclose(back[key], np.asarray(value).ravel(), rtol=1e-6)
    assert image_size(back, 2) == (375, 1242)
    K = normalised_intrinsics(back, 2)
    assert K[0, 0] == pytest.approx(721.5377 / 1242, rel=1e-6) and K[1, 2] == pytest.approx(172.854 / 375, rel=1e-6)


def test_calibration_has_every_kitti_key():
    c2c, v2c = calibration(SynthConfig(), "2011_09_26")
    for cam in range(4):
        for key in ("S", "K", "D", "R", "T", "S_rect", "R_rect", "P_rect"):
            assert f"{key}_{cam:02d}" in c2c
    assert {"calib_time", "corner_dist"} <= set(c2c)
    assert {"calib_time", "R", "T", "delta_f", "delta_c"} == set(v2c)


def test_missing_calibration_key_names_file_and_key(kitti_copy):
    root, _ = kitti_copy
    path = root / "2011_09_26" / "calib_cam_to_cam.txt"
    path.write_text("\n".join(l for l in path.read_text().splitlines() if not l.startswith("P_rect_02")))
    load_calibration.cache_clear()
    with pytest.raises(CalibrationError, match=r"calib_cam_to_cam.txt: calibration key 'P_rect_02' is missing"):
        load_calibration(str(root / "2011_09_26"))
    bad = root / "bad.txt"
    bad.write_text("R: 1 2 3\nthis line has no colon\n")
    with pytest.raises(CalibrationError, match=r"bad.txt:2"):
        read_calib_file(bad)


def test_truncated_velodyne_file_is_reported(tmp_path):
    p = tmp_path / "0000000000.bin"
    np.zeros((10, 4), np.float32).tofile(p)
    assert load_velodyne_points(p).shape == (10, 4)
    p.write_bytes(p.read_bytes()[:-5])
    with pytest.raises(DataError, match=r"0000000000.bin: truncated Velodyne file \(155 bytes"):
        load_velodyne_points(p)


def test_rasterise_matches_monodepth2_loop():
    rng = np.random.default_rng(1)
    shape = (20, 30)
    # many points on few pixels: duplicates and sub2ind collisions between different pixels
    pts = np.stack([rng.integers(0, 30, 400).astype(float), rng.integers(0, 20, 400).astype(float), rng.uniform(1, 80, 400)], 1)
    np.testing.assert_array_equal(rasterise(pts, shape), monodepth2_rasterise(pts, shape))
    corrected = rasterise(pts, shape, "corrected")
    for r, c in {(int(p[1]), int(p[0])) for p in pts[:50]}:
        on = (pts[:, 0] == c) & (pts[:, 1] == r)
        assert corrected[r, c] == pts[on, 2].min()
    assert not np.array_equal(corrected, rasterise(pts, shape))  # the quirk changes values


def test_velodyne_projection_reproduces_dense_depth(kitti_tree):
    root, split_dir = kitti_tree
    entry = read_split_file(split_dir / "test_files.txt")[0]
    index = int(entry.folder.split("_drive_")[1][:4]) - 1
    drive = SyntheticDrive(SynthConfig(root=str(root), **TINY), index)
    _, dense = drive.render(entry.frame, 2)
    sparse = generate_depth_map(calib_dir(root, entry.folder), velodyne_path(root, entry.folder, entry.frame), 2, vel_depth=False, variant="corrected")
    assert sparse.shape == dense.shape
    valid = (sparse > 0) & (dense > 0)
    assert valid.sum() > 200
    rel = np.abs(sparse[valid] - dense[valid]) / dense[valid]
    assert np.median(rel) < 0.01
    assert (rel < 0.05).mean() > 0.9  # the rest: depth edges, where the pixel's ray and the point differ
    # Monodepth2's vel_depth=True stores the Velodyne forward axis: 0.27 m behind the camera, and
    # pitched by KITTI's 0.015 rad, which adds ~0.02 m on ground points 1.6 m below
    vel = generate_depth_map(calib_dir(root, entry.folder), velodyne_path(root, entry.folder, entry.frame), 2, vel_depth=True)
    both = (vel > 0) & valid
    assert np.median(vel[both] - sparse[both]) == pytest.approx(0.28, abs=0.03)


def test_split_parsing_errors_name_the_line():
    with pytest.raises(DataError, match=r"train_files.txt:2: expected '<date>/<drive> <frame> <l\|r>'"):
        parse_split_lines(["2011_09_26/2011_09_26_drive_0001_sync 3 l", "2011_09_26 x l"], "train_files.txt")
    entries = parse_split_lines(["2011_09_26/2011_09_26_drive_0001_sync 3 r", ""], "x")
    assert entries[0].frame == 3 and entries[0].side == "r"
    with pytest.raises(DataError, match="no entries"):
        parse_split_lines([""], "empty.txt")


def test_build_split_neighbours_and_held_out_drives(kitti_tree):
    root, split_dir = kitti_tree
    split = build_split(root, test_drives=["2011_09_28_drive_0002_sync", "2011_09_30_drive_0003_sync"], val_fraction=0.2, test_stride=3)
    frames = {e.frame for e in split["train"] + split["val"]}
    assert min(frames) == 1 and max(frames) == TINY["frames"] - 2  # neighbours must exist
    assert all("drive_0001" in e.folder for e in split["train"] + split["val"])
    assert {e.side for e in split["train"]} == {"l", "r"}
    assert [e.frame for e in split["test"] if "0002" in e.folder] == [0, 3, 6]
    with pytest.raises(DataError, match="not found"):
        build_split(root, test_drives=["nope_sync"])


def test_gt_depths_object_array_with_different_sizes(kitti_tree, tmp_path):
    root, split_dir = kitti_tree
    gts = load_gt_depths(split_dir / "gt_depths.npz")
    entries = read_split_file(split_dir / "test_files.txt")
    assert len(gts) == len(entries)
    sizes = {g.shape for g in gts}
    assert len(sizes) == 2  # two dates, two image sizes
    for g, e in zip(gts, entries):
        assert g.shape == image_size(load_calibration(str(calib_dir(root, e.folder)))[0], 2)
    out = tmp_path / "gt.npz"
    export_gt_depths(root, entries[:2], out)
    with pytest.raises(FileExistsError, match="force=true"):
        export_gt_depths(root, entries[:2], out)
    export_gt_depths(root, entries[:2], out, force=True)
