"""The vehicle's motion: KITTI's OXTS conversion, odometry poses, a folder's poses.txt / speed.csv,
and the errors that name a bad motion file."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from depthbins.data.kitti.oxts import EARTH_RADIUS, oxts_poses, oxts_trajectory, poses_to_records, read_record, read_timestamps
from depthbins.data.motion import MotionError, Trajectory, check_triplets, folder_trajectory, read_speed_csv, travelled, write_speed_csv


def _record(lat, lon, alt, roll, pitch, yaw):
    r = np.zeros(30)
    r[:6] = lat, lon, alt, roll, pitch, yaw
    return r


def test_the_oxts_poses_equal_kittis_conversion_on_a_hand_computed_pair_of_records():
    # two records of a drive near Karlsruhe, 0.9 m apart, turning by 2 degrees
    a = _record(49.011212804408, 8.4228850417969, 112.83492279053, 0.022447, 1e-05, -1.2219096732051)
    b = _record(49.011219, 8.422896, 112.8350, 0.0221, 0.0003, -1.1870)
    got = oxts_poses(np.stack([a, b]))

    def pose(r, scale):  # convertOxtsToPose.m, written out with scalars
        lat, lon, alt, rx, ry, rz = r[:6]
        t = [scale * lon * math.pi * EARTH_RADIUS / 180, scale * EARTH_RADIUS * math.log(math.tan((90 + lat) * math.pi / 360)), alt]
        Rx = [[1, 0, 0], [0, math.cos(rx), -math.sin(rx)], [0, math.sin(rx), math.cos(rx)]]
        Ry = [[math.cos(ry), 0, math.sin(ry)], [0, 1, 0], [-math.sin(ry), 0, math.cos(ry)]]
        Rz = [[math.cos(rz), -math.sin(rz), 0], [math.sin(rz), math.cos(rz), 0], [0, 0, 1]]
        R = np.array(Rz) @ np.array(Ry) @ np.array(Rx)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return T

    scale = math.cos(a[0] * math.pi / 180)
    first = np.linalg.inv(pose(a, scale))
    np.testing.assert_allclose(got[0], np.eye(4), atol=1e-9)
    np.testing.assert_allclose(got[1], first @ pose(b, scale), atol=1e-9, rtol=0)
    assert 0.5 < np.linalg.norm(got[1, :3, 3]) < 1.5  # ~0.9 m: a frame at ~30 km/h


def test_records_written_from_poses_convert_back_to_the_same_motion():
    rng = np.random.default_rng(0)
    poses = []
    for i in range(6):
        from depthbins.data.kitti.oxts import rotation

        T = np.eye(4)
        T[:3, :3] = rotation(*rng.normal(0, 0.05, 3))
        T[:3, 3] = [i * 1.1, 0.3 * i**2 * 0.1, 0.01 * i]
        poses.append(T)
    poses = np.stack(poses)
    back = oxts_poses(poses_to_records(poses))
    expected = np.linalg.inv(poses[0]) @ poses
    np.testing.assert_allclose(back, expected, atol=1e-6)


def test_the_synthetic_drives_oxts_give_the_cameras_own_distances(kitti_tree):
    from depthbins.data.synthetic.generator import SynthConfig, SyntheticDrive, drive_name
    from tests.conftest import TINY

    root, _ = kitti_tree
    config = SynthConfig(root=str(root), **TINY)
    for index in range(2):
        drive = SyntheticDrive(config, index)
        trajectory = oxts_trajectory(root, drive.folder)
        assert len(trajectory) == config.frames
        for frame in (1, 4):
            for side, camera in (("l", 2), ("r", 3)):
                expected = [np.linalg.norm(drive.camera_centre(frame + o, camera) - drive.camera_centre(frame, camera)) for o in (-1, 1)]
                np.testing.assert_allclose(trajectory.distances(frame, [-1, 1], side), expected, rtol=1e-5)
        assert drive_name(config, index)[1] in drive.folder


def test_a_bad_oxts_file_is_named(kitti_copy):
    root, _ = kitti_copy
    folder = next(p for p in sorted(root.glob("*/*_sync"))).relative_to(root).as_posix()
    oxts = root / folder / "oxts"
    record = oxts / "data" / "0000000003.txt"
    values = record.read_text().split()
    record.write_text(" ".join(["nan"] + values[1:]) + "\n")
    with pytest.raises(MotionError, match=r"0000000003\.txt: lat not a number"):
        oxts_trajectory(root, folder)
    record.write_text(" ".join(values[:20]) + "\n")
    with pytest.raises(MotionError, match=r"0000000003\.txt: 20 numbers, an OXTS record has 30"):
        read_record(record)
    record.unlink()
    with pytest.raises(MotionError, match=r"0000000003\.txt: OXTS record is missing"):
        oxts_trajectory(root, folder)
    stamps = (oxts / "timestamps.txt").read_text().splitlines()
    stamps[2], stamps[3] = stamps[3], stamps[2]
    (oxts / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    with pytest.raises(MotionError, match=r"timestamps\.txt: timestamps are not increasing: record 3"):
        read_timestamps(oxts / "timestamps.txt")
    shutil.rmtree(oxts)
    with pytest.raises(MotionError, match=rf"drive {folder} has no oxts/"):
        oxts_trajectory(root, folder)


def test_a_triplet_across_a_gap_in_the_timestamps_or_past_the_records_is_refused():
    times = np.array([0.0, 0.1, 0.2, 0.3, 0.8, 0.9, 1.0])
    trajectory = Trajectory("drive/oxts", centres={"l": np.zeros((7, 3))}, times=times)
    check_triplets(trajectory, [1, 2, 5], [0, -1, 1], "train_files.txt")
    with pytest.raises(MotionError, match=r"drive/oxts: 1 triplet\(s\) of train_files.txt cross a gap .* frame 3 and 4 are 0.500 s apart"):
        check_triplets(trajectory, [1, 3], [0, -1, 1], "train_files.txt")
    with pytest.raises(MotionError, match=r"drive/oxts: 7 motion records, but train_files.txt needs frame\(s\) up to 7"):
        check_triplets(trajectory, [6], [0, -1, 1], "train_files.txt")


def test_speed_csv_is_integrated_over_its_timestamps_and_checked(tmp_path):
    path = tmp_path / "speed.csv"
    write_speed_csv(path, [0.0, 0.1, 0.2, 0.3], [10.0, 10.0, 12.0, 12.0])
    times, speeds = read_speed_csv(path)
    np.testing.assert_allclose(travelled(times, speeds), [0.0, 1.0, 2.1, 3.3])
    trajectory = Trajectory(str(path), travelled=travelled(times, speeds), times=times)
    np.testing.assert_allclose(trajectory.distances(1, [-1, 1]), [1.0, 1.1], rtol=1e-6)
    bad = {
        "timestamp,speed\n0.0,10\n0.1,nan\n": r"speed.csv:3: timestamp and speed must be finite",
        "0.0,10\n0.1,-1\n": r"speed.csv:2: a speed is a magnitude",
        "0.0,10\n0.2,10\n0.1,10\n": r"speed.csv: timestamps are not increasing: record 2",
        "0.0;10\n": r"speed.csv:1: expected 'timestamp,speed'",
    }
    for text, message in bad.items():
        path.write_text(text)
        with pytest.raises(MotionError, match=message):
            read_speed_csv(path)


def test_a_folder_sequences_poses_txt_gives_the_camera_centres_and_a_wrong_count_is_refused(tmp_path):
    seq = tmp_path / "drive"
    seq.mkdir()
    assert folder_trajectory(seq, 4) is None
    lines = [f"1 0 0 {0.5 * i} 0 1 0 0 0 0 1 {1.2 * i}" for i in range(4)]
    (seq / "poses.txt").write_text("\n".join(lines) + "\n")
    trajectory = folder_trajectory(seq, 4)
    np.testing.assert_allclose(trajectory.distances(1, [-1, 1]), [1.3, 1.3], rtol=1e-6)
    with pytest.raises(MotionError, match=r"poses.txt: 4 records for the 5 frames of 'drive'"):
        folder_trajectory(seq, 5)
    (seq / "poses.txt").write_text("\n".join(lines[:2] + ["1 0 0 nan 0 1 0 0 0 0 1 2"]) + "\n")
    with pytest.raises(MotionError, match=r"poses.txt:3: expected 12 finite numbers .* NaN"):
        folder_trajectory(seq, 3)


def test_a_gps_track_in_csv_or_gpx_gives_the_cameras_positions_at_the_frames(tmp_path):
    from depthbins.data.kitti.oxts import EARTH_RADIUS
    from depthbins.data.motion import gps_centres, read_gps

    # 10 m/s due north at 49 degrees: one degree of latitude is scale * R * d(log tan) ~ 111 km at the equator
    lat0, lon0 = 49.0, 8.4
    scale = math.cos(math.radians(lat0))
    north = lambda metres: math.degrees(2 * math.atan(math.exp((scale * EARTH_RADIUS * math.log(math.tan(math.radians(90 + lat0) / 2)) + metres)  # noqa: E731
                                                              / (scale * EARTH_RADIUS))) - 90)
    csv_path = tmp_path / "track.csv"
    csv_path.write_text("timestamp,lat,lon\n" + "".join(f"{t},{north(10.0 * t)!r},{lon0}\n" for t in (0.0, 1.0, 2.0)))
    times, lla = read_gps(csv_path)
    centres = gps_centres(np.array([0.0, 0.1, 0.25, 1.5]), times, lla, str(csv_path))
    np.testing.assert_allclose(centres[:, 1], [0.0, 1.0, 2.5, 15.0], atol=1e-4)  # latitude interpolated linearly: ~1e-6 off Mercator-linear
    np.testing.assert_allclose(centres[:, [0, 2]], 0.0, atol=1e-9)
    gpx = tmp_path / "track.gpx"
    pts = "".join(f'<trkpt lat="{north(10.0 * t)!r}" lon="{lon0}"><ele>110</ele><time>2026-05-01T10:00:0{t}Z</time></trkpt>' for t in (0, 1, 2))
    gpx.write_text(f'<?xml version="1.0"?><gpx xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>{pts}</trkseg></trk></gpx>')
    times_gpx, lla_gpx = read_gps(gpx)
    np.testing.assert_allclose(times_gpx, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(gps_centres(np.array([0.0, 0.5]), times_gpx, lla_gpx, str(gpx))[:, 1], [0.0, 5.0], atol=1e-4)
    with pytest.raises(MotionError, match=r"track.csv: the track covers 0.00–2.00 s, but frame 1 is at 2.50 s"):
        gps_centres(np.array([0.0, 2.5]), times, lla, str(csv_path))
    csv_path.write_text("0,49,8.4\n1,nan,8.4\n")
    with pytest.raises(MotionError, match=r"track.csv: point 2 holds a NaN"):
        read_gps(csv_path)


def test_prepare_video_writes_poses_from_a_gps_track_and_refuses_a_track_that_does_not_cover_the_video(tmp_path):
    import cv2

    from depthbins.data.folder.video import prepare_video
    from depthbins.data.motion import read_gps

    video = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(6):
        writer.write(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    writer.release()
    track = tmp_path / "track.csv"
    track.write_text("timestamp,lat,lon,alt\n0.0,49.0,8.4,100\n1.0,49.0,8.4001,100\n")  # east at ~7.3 m/s (0.0001 deg of longitude at 49 deg)
    with pytest.warns(UserWarning, match="intrinsics from hfov"):
        summary = prepare_video(video, tmp_path / "out", fps=10, hfov=80.0, static_threshold=0.0, gps=track)
    assert summary.kept == 6
    poses = np.loadtxt(tmp_path / "out" / "drive" / "poses.txt").reshape(-1, 3, 4)
    step = np.linalg.norm(np.diff(poses[:, :, 3], axis=0), axis=1)
    east = 0.0001 * math.pi / 180 * EARTH_RADIUS * math.cos(math.radians(49.0))  # the devkit's Mercator x over 1 s
    np.testing.assert_allclose(step, east / 10, rtol=1e-6)
    np.testing.assert_allclose(poses[:, :, :3], np.broadcast_to(np.eye(3), (6, 3, 3)))
    assert read_gps(track)[0][-1] == 1.0
    with pytest.raises(MotionError, match=r"track.csv: the track covers 0.00–1.00 s, but frame 5 is at 1.10 s"), pytest.warns(UserWarning):
        prepare_video(video, tmp_path / "out2", fps=10, hfov=80.0, static_threshold=0.0, gps=track, gps_offset=0.6)
    assert not (tmp_path / "out2" / "drive").exists()  # nothing half-written
    with pytest.raises(ValueError, match="either as speed= .* or as gps="):
        prepare_video(video, tmp_path / "out3", fps=10, hfov=80.0, gps=track, speed=5.0)
