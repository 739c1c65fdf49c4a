"""Your own footage (data=folder): the layout, intrinsics, splits, samples, bad input, and
depthbins-prepare-video's sampling and static-frame filter."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from depthbins.data.errors import DataError
from depthbins.data.folder.datamodule import FolderDataModule
from depthbins.data.folder.dataset import FolderTripletDataset
from depthbins.data.folder.intrinsics import read_cam_txt, write_cam_txt
from depthbins.data.folder.layout import centre_crop, scan_folder, split_entries
from depthbins.data.folder.video import prepare_video, prepare_videos
from depthbins.data.resample import decode_image, fast_pyramid
from depthbins.geometry.camera import scale_intrinsics

H, W = 64, 192
#: a camera for 248x75 frames (the tiny tree's 2011_09_26 drive): fx = 0.58 W, as KITTI's
K_SMALL = np.array([[143.84, 0, 123.5], [0, 143.84, 37.2], [0, 0, 1]])


def _frames(kitti_tree, drive_index=0):
    root, _ = kitti_tree
    drive = sorted(root.glob("*/*_sync"))[drive_index]
    return sorted((drive / "image_02" / "data").glob("*.jpg"))


@pytest.fixture
def folder_tree(kitti_tree, tmp_path):
    """Two sequences of the tiny tree's first drive's frames (8 each), each with its cam.txt."""
    root = tmp_path / "mine"
    for name in ("seq_a", "seq_b"):
        (root / name).mkdir(parents=True)
        for i, f in enumerate(_frames(kitti_tree)):
            shutil.copy(f, root / name / f"frame_{i:03d}.jpg")
        write_cam_txt(root / name / "cam.txt", K_SMALL)
    return root


def test_a_sample_has_kittis_keys_and_the_sequences_K_scaled(folder_tree):
    seqs = scan_folder(folder_tree)
    assert list(seqs) == ["seq_a", "seq_b"] and len(seqs["seq_a"].frames) == 8 and seqs["seq_a"].size == (75, 248)
    train, val = split_entries(seqs, [0, -1, 1], val_fraction=0.1)
    assert {e.folder for e in train} == {"seq_a"} and {e.folder for e in val} == {"seq_b"}
    assert [e.frame for e in train] == list(range(1, 7))  # every neighbour inside the sequence
    ds = FolderTripletDataset(seqs, train, H, W, is_train=True, resampler="fast", seed=0)
    item = ds[0]
    assert [tuple(t.shape) for t in item["target"]] == [(3, H >> s, W >> s) for s in range(4)]
    assert tuple(item["sources"][0].shape) == (2, 3, H, W) and item["target"][0].dtype == torch.uint8
    normalised = np.eye(4, dtype=np.float32)
    normalised[0, 0], normalised[0, 2] = K_SMALL[0, 0] / 248, K_SMALL[0, 2] / 248
    normalised[1, 1], normalised[1, 2] = K_SMALL[1, 1] / 75, K_SMALL[1, 2] / 75
    flip = bool(item["flip"])
    if flip:
        normalised[0, 2] = 1 - normalised[0, 2]
    np.testing.assert_allclose(item["K"].numpy(), np.stack(scale_intrinsics(normalised, W, H)[0]), rtol=1e-6)
    # the pixels are the frames' (position 1 = frame_001.jpg, neighbours 0 and 2), resized
    native = decode_image(seqs["seq_a"].frames[train[0].frame])
    want = fast_pyramid(native[:, ::-1] if flip else native, [(H, W)])[0]
    assert np.abs(item["target"][0].permute(1, 2, 0).numpy().astype(int) - want.astype(int)).max() <= 1
    prev = fast_pyramid(decode_image(seqs["seq_a"].frames[0]), [(H, W)])[0]
    if not flip:
        np.testing.assert_array_equal(item["sources"][0][0].permute(1, 2, 0).numpy(), prev)


def test_intrinsics_yaml_serves_every_sequence_and_its_distortion_is_undistorted_and_cached(folder_tree, tmp_path):
    for seq in ("seq_a", "seq_b"):
        (folder_tree / seq / "cam.txt").unlink()
    yaml_text = "fx: 143.84\nfy: 143.84\ncx: 123.5\ncy: 37.2\nwidth: 248\nheight: 75\n"
    (folder_tree / "intrinsics.yaml").write_text(yaml_text)
    plain = scan_folder(folder_tree)
    np.testing.assert_allclose(plain["seq_b"].camera.K, K_SMALL)
    (folder_tree / "intrinsics.yaml").write_text(yaml_text + "distortion: [-0.3, 0.1, 0.0, 0.0, 0.0]\n")
    bent = scan_folder(folder_tree)
    assert bent["seq_a"].camera.distortion == (-0.3, 0.1, 0.0, 0.0, 0.0)
    entries = split_entries(bent, [0, -1, 1], val_sequences=["seq_b"])[0]
    a = FolderTripletDataset(plain, entries, H, W, resampler="fast")[0]["target"][0]
    cache = tmp_path / "cache"
    ds = FolderTripletDataset(bent, entries, H, W, resampler="fast", cache_dir=cache)
    b = ds[0]["target"][0]
    assert (a.float() - b.float()).abs().mean() > 2  # barrel distortion moved the pixels
    frame = bent["seq_a"].frames[entries[0].frame]
    raw = decode_image(frame)
    K = K_SMALL.astype(np.float64)
    want = cv2.remap(raw, *cv2.initUndistortRectifyMap(K, np.array([-0.3, 0.1, 0, 0, 0]), None, K, (248, 75), cv2.CV_16SC2),
                     interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    np.testing.assert_array_equal(b.permute(1, 2, 0).numpy(), fast_pyramid(want, [(H, W)])[0])
    assert list(cache.rglob("*.npy"))  # computed once, then read back
    np.testing.assert_array_equal(FolderTripletDataset(bent, entries, H, W, resampler="fast", cache_dir=cache)[0]["target"][0], b)


@pytest.mark.parametrize(("crop", "reduce"), [((0, 12, 74, 224), 2), ((0, 11, 75, 225), 1), (None, 2)])
def test_a_crop_decodes_at_a_reduced_scale_only_where_it_falls_on_whole_reduced_pixels(folder_tree, monkeypatch, crop, reduce):
    import dataclasses

    from depthbins.data.folder import dataset as folder_dataset

    seq = scan_folder(folder_tree)["seq_a"]
    seq = dataclasses.replace(seq, crop=crop or (0, 0, *seq.size))
    used = []
    monkeypatch.setattr(folder_dataset, "decode_image", lambda path, r=1: used.append(r) or decode_image(path, r))
    got = folder_dataset.load_folder_pyramid(seq, seq.frames[0], [(32, 96), (16, 48)], "fast", flip=True)
    assert used == [reduce]
    top, left, h, w = seq.crop
    native = np.ascontiguousarray(decode_image(seq.frames[0])[top : top + h, left : left + w])
    want = [x[:, ::-1] for x in fast_pyramid(native, [(32, 96), (16, 48)])]
    assert [g.shape for g in got] == [(32, 96, 3), (16, 48, 3)]
    if reduce == 1:
        np.testing.assert_array_equal(got[0], want[0])
    else:  # libjpeg's 1/2 scale, then the same resize: the same picture to a few grey levels
        assert np.abs(got[0].astype(float) - want[0]).mean() < 4


def test_centre_crop_keeps_the_training_aspect_and_moves_the_principal_point(folder_tree):
    assert centre_crop((75, 248), W / H) == (0, 11, 75, 225)
    assert centre_crop((200, 300), W / H) == (50, 0, 100, 300)
    seqs = scan_folder(folder_tree, crop="center", aspect=W / H)
    K = seqs["seq_a"].normalised_K()
    assert K[0, 2] == pytest.approx((123.5 - 11) / 225) and K[0, 0] == pytest.approx(143.84 / 225)
    assert K[1, 2] == pytest.approx(37.2 / 75)


def test_splits_by_named_sequences_by_fraction_and_within_one_sequence(folder_tree):
    seqs = scan_folder(folder_tree)
    train, val = split_entries(seqs, [0, -1, 1], val_sequences=["seq_a"])
    assert {e.folder for e in val} == {"seq_a"} and {e.folder for e in train} == {"seq_b"}
    one = {"seq_a": seqs["seq_a"]}
    train, val = split_entries(one, [0, -1, 1], val_fraction=0.3)  # 8 frames: the last 3 are validation's
    assert [e.frame for e in train] == [1, 2, 3] and [e.frame for e in val] == [6]
    assert max(e.frame + 1 for e in train) < min(e.frame - 1 for e in val)  # no frame on both sides of the cut
    assert split_entries(seqs, [0, -1, 1], val_fraction=0.3) == split_entries(scan_folder(folder_tree), [0, -1, 1], val_fraction=0.3)


def test_split_files_name_positions_and_are_checked(folder_tree, tmp_path):
    seqs = scan_folder(folder_tree)
    splits = tmp_path / "splits"
    splits.mkdir()
    (splits / "train_files.txt").write_text("seq_a 1 l\nseq_a 3 l\n")
    (splits / "val_files.txt").write_text("seq_b 6 l\n")
    train, val = split_entries(seqs, [0, -1, 1], splits)
    assert [(e.folder, e.frame) for e in train] == [("seq_a", 1), ("seq_a", 3)] and [(e.folder, e.frame) for e in val] == [("seq_b", 6)]
    (splits / "val_files.txt").write_text("seq_b 7 l\n")
    with pytest.raises(DataError, match=r"val_files.txt:1: 'seq_b 7 l' needs frame position\(s\) \[8\] of 'seq_b', which has 8 frames"):
        split_entries(seqs, [0, -1, 1], splits)
    (splits / "val_files.txt").write_text("seq_z 3 l\n")
    with pytest.raises(DataError, match="val_files.txt:1: names sequence 'seq_z'"):
        split_entries(seqs, [0, -1, 1], splits)


@pytest.mark.parametrize("case", ["no_intrinsics", "malformed_cam", "mixed_sizes", "too_few_frames", "cx_outside", "yaml_size", "yaml_key", "corrupt_image"])
def test_bad_footage_is_refused_before_training_naming_the_file(case, folder_tree):
    seq = folder_tree / "seq_a"
    match = {
        "no_intrinsics": r"seq_a: no intrinsics: put the 3x3 K in pixels in .*cam.txt, or .*intrinsics.yaml",
        "malformed_cam": r"seq_a/cam.txt: expected three rows of three numbers .* found 8 numbers",
        "mixed_sizes": r"seq_a: the images of one sequence must all have one size, found 2: 248x75 .*, 124x37 \(frame_003.jpg\)",
        "too_few_frames": r"seq_a: 2 frame\(s\), but data.frame_offsets=\[0, -1, 1\] need at least 3",
        "cx_outside": r"seq_a/cam.txt: the principal point \(300, 37.2\) is outside the 248x75 images",
        "yaml_size": r"intrinsics.yaml: the intrinsics are for 1242x375 images, but the images of .*seq_a are 248x75",
        "yaml_key": r"intrinsics.yaml: missing key\(s\) cy",
        "corrupt_image": r"seq_a/frame_005.jpg: cannot read the image",
    }[case]
    if case == "no_intrinsics":
        (seq / "cam.txt").unlink()
    elif case == "malformed_cam":
        (seq / "cam.txt").write_text("143.8 0 123.5\n0 143.8 37.2\n0 0\n")
    elif case == "mixed_sizes":
        img = cv2.imread(str(seq / "frame_003.jpg"))
        cv2.imwrite(str(seq / "frame_003.jpg"), cv2.resize(img, (124, 37)))
    elif case == "too_few_frames":
        for f in sorted(seq.glob("*.jpg"))[2:]:
            f.unlink()
    elif case == "cx_outside":
        write_cam_txt(seq / "cam.txt", [[143.84, 0, 300], [0, 143.84, 37.2], [0, 0, 1]])
    elif case in ("yaml_size", "yaml_key"):
        (seq / "cam.txt").unlink()
        text = "fx: 721\nfy: 721\ncx: 609\n" + ("cy: 172\n" if case == "yaml_size" else "") + "width: 1242\nheight: 375\n"
        (folder_tree / "intrinsics.yaml").write_text(text)
    elif case == "corrupt_image":
        (seq / "frame_005.jpg").write_bytes(b"not a jpeg")
    dm = FolderDataModule(str(folder_tree), height=H, width=W, num_workers=0)
    with pytest.raises(DataError, match=match):
        dm.setup("fit")


def test_the_datamodule_validates_by_photometric_loss_and_has_no_test_stage(folder_tree):
    dm = FolderDataModule(str(folder_tree), height=H, width=W, batch_size=2, num_workers=0)
    dm.setup("fit")
    batch = next(iter(dm.val_dataloader()))
    assert "depth_gt" not in batch and batch["K"].shape == (2, 4, 4, 4)
    assert len(dm.train_set) == 6 and len(dm.val_set) == 6
    with pytest.raises(DataError, match="no depth ground truth"):
        dm.setup("test")
    with pytest.raises(ValueError, match="data.stereo must be false"):
        FolderDataModule(str(folder_tree), stereo=True)


def _write_video(path: Path, frames: list[np.ndarray], fps: float) -> None:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()


def _moving(kitti_tree) -> list[np.ndarray]:
    return [cv2.imread(str(f)) for d in range(3) for f in _frames(kitti_tree, d)][:24]


def _sized(frames):
    h, w = frames[0].shape[:2]
    return [cv2.resize(f, (w, h)) for f in frames]


def test_static_frames_are_dropped_and_moving_ones_kept(kitti_tree, tmp_path):
    moving = _sized([cv2.imread(str(f)) for f in _frames(kitti_tree, 0)])  # 8 frames of a driving camera
    frames = moving[:4] + [moving[3]] * 6 + moving[4:]  # the car stops at a light: the same view six more times
    _write_video(tmp_path / "drive.avi", frames, 10)
    summary = prepare_video(tmp_path / "drive.avi", tmp_path / "out", fps=10, K=np.array([[144, 0, 124], [0, 144, 37], [0, 0, 1]]))
    assert (summary.read, summary.sampled, summary.kept, summary.dropped_static) == (14, 14, 8, 6)
    assert min(summary.motion) > 0.01 and len(summary.motion) == 7
    written = sorted((tmp_path / "out" / "drive").glob("*.jpg"))
    assert [p.name for p in written] == [f"{i:06d}.jpg" for i in range(8)]
    np.testing.assert_allclose(read_cam_txt(tmp_path / "out" / "drive" / "cam.txt"), [[144, 0, 124], [0, 144, 37], [0, 0, 1]])
    # and the result is a data=folder root
    assert len(scan_folder(tmp_path / "out")["drive"].frames) == 8


def test_the_target_rate_takes_every_third_frame_of_a_30_fps_video_and_a_resize_scales_K(kitti_tree, tmp_path):
    frames = _sized(_moving(kitti_tree))
    h, w = frames[0].shape[:2]
    _write_video(tmp_path / "fast.avi", frames, 30)
    with pytest.warns(UserWarning, match="hfov=90"):
        summary = prepare_video(tmp_path / "fast.avi", tmp_path / "out", fps=10, hfov=90, width=w // 2, static_threshold=0)
    assert (summary.read, summary.sampled, summary.kept) == (24, 8, 8)
    K = read_cam_txt(tmp_path / "out" / "fast" / "cam.txt")
    ok, first = cv2.VideoCapture(str(tmp_path / "fast.avi")).read()
    vh, vw = first.shape[:2]  # the codec may round the frame size
    assert summary.size == (round(vh * (w // 2) / vw), w // 2)
    assert cv2.imread(str(tmp_path / "out" / "fast" / "000000.jpg")).shape[:2] == summary.size
    # hfov 90°: f = half the width; scaled with the frames to the new width (w // 2) / 2
    assert K[0, 0] == pytest.approx((w // 2) / 2, rel=1e-6) and K[0, 2] == pytest.approx((w // 2) / 2, rel=1e-6)
    assert K[1, 1] == pytest.approx(vw / 2 * summary.size[0] / vh, rel=1e-6)
    with pytest.raises(FileExistsError, match="fast exists and is not empty; pass force=true"):
        prepare_video(tmp_path / "fast.avi", tmp_path / "out", fps=10, hfov=90)


def test_a_bad_video_stops_the_job_before_any_is_converted(kitti_tree, tmp_path):
    videos = tmp_path / "videos"
    videos.mkdir()
    _write_video(videos / "a_good.avi", _sized(_moving(kitti_tree))[:6], 10)
    (videos / "b_broken.mp4").write_bytes(b"\x00" * 4096)
    with pytest.raises(DataError, match="b_broken.mp4: cannot open the video"):
        prepare_videos(videos, tmp_path / "out", fps=10, hfov=80)
    assert not (tmp_path / "out" / "a_good").exists()
    with pytest.raises(DataError, match=r"the intrinsics \(fx=100, fy=100, cx=900, cy=30\) do not fit its"):
        prepare_video(videos / "a_good.avi", tmp_path / "out", K=np.array([[100, 0, 900], [0, 100, 30], [0, 0, 1]]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match="either as fx, fy, cx, cy .* or as hfov"):
            prepare_video(videos / "a_good.avi", tmp_path / "out")


def test_each_video_is_decoded_once_to_convert_it_and_once_more_to_check_a_folder_first(kitti_tree, tmp_path, monkeypatch):
    import depthbins.data.folder.video as video_module

    videos = tmp_path / "videos"
    videos.mkdir()
    _write_video(videos / "a.avi", _sized(_moving(kitti_tree))[:6], 10)
    _write_video(videos / "b.avi", _sized(_moving(kitti_tree))[6:12], 10)
    opened: list[str] = []
    real_capture = cv2.VideoCapture

    def counting_capture(path, *args):
        opened.append(Path(path).name)
        return real_capture(path, *args)

    monkeypatch.setattr(video_module.cv2, "VideoCapture", counting_capture, raising=True)
    with pytest.warns(UserWarning, match="hfov=80") as caught:
        one = prepare_video(videos / "a.avi", tmp_path / "one", fps=10, hfov=80, static_threshold=0)
    assert opened == ["a.avi"] and (one.read, one.kept) == (6, 6) and one.source_fps == pytest.approx(10)
    assert Path(caught[0].filename).name == Path(__file__).name  # the warning names the caller's line
    opened.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        both = prepare_videos(videos, tmp_path / "both", fps=10, hfov=80, static_threshold=0)
    assert opened == ["a.avi", "b.avi", "a.avi", "b.avi"] and [s.kept for s in both] == [6, 6]


@pytest.mark.parametrize(("height", "width"), [(H, W), (32, 96)])
def test_the_same_frames_give_the_same_tensors_through_data_folder_and_data_kitti(kitti_tree, tmp_path, height, width):
    """A KITTI drive seen as a folder of frames with its P_rect_02 as cam.txt: the folder samples equal
    KITTI's (per-drive intrinsics, the same resampler, seed and order), pixel for pixel — the two
    paths differ only in how they find the files and the camera (issue 35 §5). At 32×96 the frames
    are over twice that size, so both decode the JPEGs at 1/2 (``reduce_factor``)."""
    from depthbins.data.resample import reduce_factor
    from depthbins.data.datamodule import KittiDataModule
    from depthbins.data.kitti.calibration import load_calibration

    root, split_dir = kitti_tree
    drive = sorted(root.glob("*/*_sync"))[0]
    folder = tmp_path / "mine"
    (folder / drive.name).mkdir(parents=True)
    for f in _frames(kitti_tree):
        (folder / drive.name / f.name).symlink_to(f)
    cam_to_cam, _ = load_calibration(str(drive.parent))
    write_cam_txt(folder / drive.name / "cam.txt", np.asarray(cam_to_cam["P_rect_02"]).reshape(3, 4)[:, :3])
    lines = [line for line in (split_dir / "train_files.txt").read_text().splitlines() if line.split()[0] == f"{drive.parent.name}/{drive.name}" and line.split()[2] == "l"]
    assert len(lines) >= 2
    kitti_split, folder_split = tmp_path / "kitti_split", tmp_path / "folder_split"
    kitti_split.mkdir(), folder_split.mkdir()
    (kitti_split / "train_files.txt").write_text("\n".join(lines) + "\n")
    (kitti_split / "val_files.txt").write_text(lines[0] + "\n")
    as_folder = [f"{drive.name} {int(line.split()[1])} l" for line in lines]
    (folder_split / "train_files.txt").write_text("\n".join(as_folder) + "\n")
    (folder_split / "val_files.txt").write_text(as_folder[0] + "\n")
    native = cv2.imread(str(_frames(kitti_tree)[0])).shape[:2]
    assert reduce_factor(native, (height, width), "fast", "jpg") == (2 if height == 32 else 1)
    common = dict(height=height, width=width, batch_size=2, num_workers=0, resampler="fast", seed=3)
    kitti = KittiDataModule(root=str(root), split_dir=str(kitti_split), intrinsics="per_drive", val_depth_gt=False, **common)
    mine = FolderDataModule(root=str(folder), split_dir=str(folder_split), **common)
    kitti.setup("fit"), mine.setup("fit")
    assert len(kitti.train_set) == len(mine.train_set) == len(lines)
    for i in range(len(lines)):
        a, b = kitti.train_set[i], mine.train_set[i]
        assert bool(a["flip"]) == bool(b["flip"])
        for s in range(4):
            torch.testing.assert_close(a["target"][s], b["target"][s], rtol=0, atol=0)
        torch.testing.assert_close(a["sources"][0], b["sources"][0], rtol=0, atol=0)
        torch.testing.assert_close(a["K"], b["K"], rtol=1e-6, atol=1e-6)
        torch.testing.assert_close(a["inv_K"], b["inv_K"], rtol=1e-5, atol=1e-5)
