"""Every class of bad input gives its intended message, from the checker and from the loaders."""

from __future__ import annotations


import cv2
import numpy as np
import pytest

from depthbins.data.check import check_dataset
from depthbins.data.datamodule import KittiDataModule
from depthbins.data.errors import DataError
from depthbins.data.kitti.calibration import load_calibration
from depthbins.data.kitti.layout import image_path, velodyne_path
from depthbins.data.kitti.splits import read_split_file


def _first(split_dir, name="train_files.txt"):
    return read_split_file(split_dir / name)[0]


def _problems(root, split_dir):
    load_calibration.cache_clear()
    return [str(p) for p in check_dataset(root, split_dir, workers=2)]


def test_clean_tree_has_no_problems(kitti_tree):
    assert _problems(*kitti_tree) == []


def test_missing_image(kitti_copy):
    root, split_dir = kitti_copy
    e = _first(split_dir)
    p = image_path(root, e.folder, e.frame, e.side)
    p.unlink()
    assert any(f"frame {p} is not there" in m for m in _problems(root, split_dir))
    with pytest.raises(DataError, match=f"whose frame {p} is not there"):
        KittiDataModule(str(root), str(split_dir), 64, 192).setup("fit")


def test_missing_neighbour(kitti_copy):
    root, split_dir = kitti_copy
    e = _first(split_dir)
    p = image_path(root, e.folder, e.frame + 1, e.side)
    p.unlink()
    assert any("neighbour +1" in m and str(p) in m and "train_files.txt:" in m for m in _problems(root, split_dir))


def test_corrupt_image(kitti_copy):
    root, split_dir = kitti_copy
    e = _first(split_dir)
    p = image_path(root, e.folder, e.frame, e.side)
    p.write_bytes(b"\xff\xd8 this is not a jpeg \xff\xd9")
    assert f"{p}: corrupt image (cannot decode)" in _problems(root, split_dir)
    from depthbins.data.resample import decode_image

    with pytest.raises(DataError, match="cannot decode"):
        decode_image(p)


def test_truncated_image(kitti_copy):
    root, split_dir = kitti_copy
    e = _first(split_dir)
    p = image_path(root, e.folder, e.frame, e.side)
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    assert f"{p}: truncated JPEG (no end-of-image marker)" in _problems(root, split_dir)


def test_wrong_size(kitti_copy):
    root, split_dir = kitti_copy
    e = _first(split_dir)
    p = image_path(root, e.folder, e.frame, e.side)
    img = cv2.imread(str(p))
    cv2.imwrite(str(p), cv2.resize(img, (img.shape[1] - 4, img.shape[0])))
    assert any(str(p) in m and "wrong size" in m for m in _problems(root, split_dir))


def test_truncated_velodyne(kitti_copy):
    root, split_dir = kitti_copy
    e = _first(split_dir, "test_files.txt")
    v = velodyne_path(root, e.folder, e.frame)
    v.write_bytes(v.read_bytes()[:-3])
    assert any(str(v) in m and "truncated Velodyne file" in m for m in _problems(root, split_dir))


def test_missing_calibration_key(kitti_copy):
    root, split_dir = kitti_copy
    date = _first(split_dir).folder.split("/")[0]
    path = root / date / "calib_cam_to_cam.txt"
    path.write_text("\n".join(l for l in path.read_text().splitlines() if not l.startswith("S_rect_02")))
    assert any(f"{path}: calibration key 'S_rect_02' is missing" == m for m in _problems(root, split_dir))


def test_bad_split_line(kitti_copy):
    root, split_dir = kitti_copy
    f = split_dir / "train_files.txt"
    f.write_text(f.read_text() + "this is not a split line\n")
    n = len(f.read_text().splitlines())
    assert any(m.startswith(f"{f}:{n}:") and "expected '<date>/<drive> <frame> <l|r>'" in m for m in _problems(root, split_dir))


def test_split_naming_an_absent_frame(kitti_copy):
    root, split_dir = kitti_copy
    f = split_dir / "val_files.txt"
    e = _first(split_dir, "val_files.txt")
    f.write_text(f.read_text() + f"{e.folder} 999 l\n")
    assert any("val_files.txt" in m and "999 l" in m and "is not there" in m for m in _problems(root, split_dir))


def test_gt_count_mismatch(kitti_copy):
    root, split_dir = kitti_copy
    f = split_dir / "test_files.txt"
    f.write_text("".join(f.read_text().splitlines(True)[:-1]))
    assert any("gt_depths.npz" in m and "test_files.txt has" in m for m in _problems(root, split_dir))


def test_datamodule_reports_gt_count_mismatch_and_missing_gt(kitti_copy):
    root, split_dir = kitti_copy
    f = split_dir / "test_files.txt"
    lines = f.read_text().splitlines(True)
    f.write_text("".join(lines[:-1]))
    dm = KittiDataModule(root=root, split_dir=split_dir, num_workers=0)
    dm.setup("test")  # the maps load in the background; the first access waits and reports
    with pytest.raises(DataError, match=rf"gt_depths.npz: {len(lines)} maps for {len(lines) - 1} lines of .*test_files.txt"):
        dm.gt_depths
    (split_dir / "gt_depths.npz").unlink()
    with pytest.raises(DataError, match="gt_depths.npz: ground truth is missing; create it with depthbins-export-gt"):
        KittiDataModule(root=root, split_dir=split_dir, num_workers=0).setup("test")


def test_datamodule_gt_depths_are_the_exported_maps(kitti_tree):
    from depthbins.data.kitti.ground_truth import load_gt_depths

    root, split_dir = kitti_tree
    dm = KittiDataModule(root=root, split_dir=split_dir, num_workers=0)
    dm.setup("test")
    expected = load_gt_depths(split_dir / "gt_depths.npz")
    assert len(dm.gt_depths) == len(dm.test_set) == len(expected) > 0
    assert all(np.array_equal(a, b) for a, b in zip(dm.gt_depths, expected))


def test_checker_never_modifies_the_data(kitti_copy):
    root, split_dir = kitti_copy
    before = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
    _problems(root, split_dir)
    assert before == {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


def test_a_text_file_named_png_is_not_called_a_truncated_png(kitti_copy):
    root, split_dir = kitti_copy
    e = _first(split_dir)
    p = image_path(root, e.folder, e.frame, e.side)
    p.write_text("this is a note, not an image")  # a .jpg by name
    assert f"{p}: not a JPG image (it starts with b'this is a no', not the format's signature)" in _problems(root, split_dir)
    from depthbins.data.check import read_image_checked

    png = p.with_suffix(".png")
    png.write_text("hello")
    assert read_image_checked(png) == (None, "not a PNG image (it starts with b'hello', not the format's signature)")
    cut = p.with_name("cut.png")
    cv2.imwrite(str(cut), np.zeros((8, 8, 3), np.uint8))
    cut.write_bytes(cut.read_bytes()[:-12])
    assert read_image_checked(cut)[1] == "truncated PNG (no IEND chunk)"


@pytest.mark.parametrize("resampler", ["exact", "fast"])
def test_a_wrongly_sized_test_image_is_refused_by_the_evaluation_loader_too(kitti_copy, resampler):
    root, split_dir = kitti_copy
    e = _first(split_dir, "test_files.txt")
    p = image_path(root, e.folder, e.frame, e.side)
    cv2.imwrite(str(p), np.zeros((50, 100, 3), np.uint8))
    dm = KittiDataModule(str(root), str(split_dir), 64, 192, resampler=resampler)
    dm.setup("test")
    index = next(i for i, t in enumerate(dm.test_set.entries) if (t.folder, t.frame, t.side) == (e.folder, e.frame, e.side))
    with pytest.raises(DataError, match=rf"{p}: image is 100x50.*the calibration says"):
        dm.test_set[index]


def test_a_truncated_validation_scan_is_refused_before_training(kitti_copy):
    root, split_dir = kitti_copy
    e = _first(split_dir, "val_files.txt")
    v = velodyne_path(root, e.folder, e.frame)
    v.write_bytes(v.read_bytes()[:-3])
    with pytest.raises(DataError, match=rf"1 Velodyne scan\(s\) of the validation frames in .*val_files.txt cannot be read:\n  {v}: truncated"):
        KittiDataModule(str(root), str(split_dir), 64, 192).setup("fit")
    KittiDataModule(str(root), str(split_dir), 64, 192, val_depth_gt=False).setup("fit")  # the way out it names
