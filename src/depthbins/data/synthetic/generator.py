"""Write synthetic drives in KITTI raw's layout, with calibration, Velodyne scans, OXTS, splits and GT.

The camera rig copies KITTI's: cameras 2 and 3 at 1.65 m, 6 cm left and 47 cm right of the
(rectified) reference camera 0, the HDL-64E 8 cm above and 27 cm behind it, KITTI's velo-to-cam
rotation. Images use KITTI's pixel convention as Monodepth2 reads it (the devkit's 1-based
projection: pixel column ``c`` images the ray through ``u = c + 1``), so Monodepth2's
``round(u) − 1`` rasterisation of the Velodyne lands on the pixel that saw the point.
Everything is deterministic from the seed.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from depthbins.data.kitti.calibration import CAM_TO_CAM, VELO_TO_CAM, write_calib_file
from depthbins.data.kitti.layout import velodyne_path
from depthbins.data.kitti.oxts import IMU_TO_VELO, poses_to_records, write_oxts
from depthbins.data.synthetic.render import Caster
from depthbins.data.synthetic.scene import Scene, make_scene

CAMERA_HEIGHT = 1.65
#: KITTI's rectified intrinsics at 1242×375 (2011_09_26).
BASE_SIZE = (375, 1242)
BASE_F, BASE_CX, BASE_CY = 721.5377, 609.5593, 172.854
#: camera centres in the reference (camera 0) frame, metres along x
CAMERA_X = {2: -0.0622, 3: 0.4706}
#: KITTI's velo→cam rotation and translation (2011_09_26).
VELO_R = np.array([7.533745e-03, -9.999714e-01, -6.166020e-04, 1.480249e-02, 7.280733e-04, -9.998902e-01, 9.998621e-01, 7.523790e-03, 1.480755e-02]).reshape(3, 3)
VELO_T = np.array([-4.069766e-03, -7.631618e-02, -2.717806e-01])
#: KITTI's IMU→velo rotation and translation (2011_09_26) — the OXTS unit 0.81 m behind, 0.32 m left
#: of and 0.80 m below the Velodyne.
IMU_R = np.array([9.999976e-01, 7.553071e-04, -2.035826e-03, -7.854027e-04, 9.998898e-01, -1.482298e-02, 2.024406e-03, 1.482454e-02, 9.998881e-01]).reshape(3, 3)
IMU_T = np.array([-8.086759e-01, 3.195559e-01, -7.997231e-01])
#: Recording dates and their (slightly different) image sizes, like KITTI's five Eigen test dates.
DATES = {"2011_09_26": (375, 1242), "2011_09_28": (370, 1224), "2011_09_30": (376, 1241)}
BEAMS = 64


@dataclass
class SynthConfig:
    """What ``depthbins-synth`` generates: drives, frames, resolution and scene content.

    Args:
        root: output KITTI-layout root.
        drives, frames: how many drives and frames per drive.
        test_drives: the last drives, held out as the test split (others give train/val).
        image_scale: image size relative to KITTI's (~1242×375); 1.0 for realism, smaller for tests.
        ext: ``jpg`` (Monodepth2's format) or ``png``.
        azimuth_step: Velodyne azimuth resolution in degrees (HDL-64E: 0.08–0.35).
        workers: processes (drives are rendered in parallel).
    """

    root: str = "data/synthetic_kitti"
    drives: int = 10
    frames: int = 50
    test_drives: int = 2
    seed: int = 0
    image_scale: float = 1.0
    ext: str = "jpg"
    jpeg_quality: int = 95
    azimuth_step: float = 0.2
    val_fraction: float = 0.1
    test_stride: int = 5
    workers: int = field(default_factory=lambda: min(2, os.cpu_count() or 1))


def drive_name(config: SynthConfig, index: int) -> tuple[str, str]:
    dates = list(DATES)
    date = dates[index % len(dates)]
    return date, f"{date}_drive_{index + 1:04d}_sync"


def date_size(config: SynthConfig, date: str) -> tuple[int, int]:
    h, w = DATES[date]
    return max(8, int(round(h * config.image_scale))), max(8, int(round(w * config.image_scale)))


def camera_matrix(config: SynthConfig, date: str) -> np.ndarray:
    h, w = date_size(config, date)
    sx, sy = w / BASE_SIZE[1], h / BASE_SIZE[0]
    return np.array([[BASE_F * sx, 0, BASE_CX * sx], [0, BASE_F * sy, BASE_CY * sy], [0, 0, 1.0]])


def calibration(config: SynthConfig, date: str) -> tuple[dict, dict]:
    """``calib_cam_to_cam`` and ``calib_velo_to_cam`` contents with all of KITTI's keys."""
    h, w = date_size(config, date)
    K = camera_matrix(config, date)
    c2c: dict = {"calib_time": "09-Jan-2012 13:57:47", "corner_dist": np.array([9.95e-02])}
    for cam in range(4):
        cam_x = {0: 0.0, 1: 0.5372, 2: CAMERA_X[2], 3: CAMERA_X[3]}[cam]
        P = np.zeros((3, 4))
        P[:, :3] = K
        P[0, 3] = -K[0, 0] * cam_x
        c2c[f"S_{cam:02d}"] = np.array([w, h], dtype=float)
        c2c[f"K_{cam:02d}"] = K.ravel()
        c2c[f"D_{cam:02d}"] = np.zeros(5)
        c2c[f"R_{cam:02d}"] = np.eye(3).ravel()
        c2c[f"T_{cam:02d}"] = np.array([-cam_x, 0.0, 0.0])
        c2c[f"S_rect_{cam:02d}"] = np.array([w, h], dtype=float)
        c2c[f"R_rect_{cam:02d}"] = np.eye(3).ravel()
        c2c[f"P_rect_{cam:02d}"] = P.ravel()
    v2c = {"calib_time": "15-Mar-2012 11:37:16", "R": VELO_R.ravel(), "T": VELO_T, "delta_f": np.zeros(2), "delta_c": np.zeros(2)}
    return c2c, v2c


def imu_to_velo() -> dict:
    """``calib_imu_to_velo.txt`` contents (KITTI's keys)."""
    return {"calib_time": "25-May-2012 16:47:16", "R": IMU_R.ravel(), "T": IMU_T}


def _matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return M


class SyntheticDrive:
    """One drive: scene, camera trajectory, and renderers for both cameras and the Velodyne."""

    def __init__(self, config: SynthConfig, index: int):
        self.config = config
        self.index = index
        self.date, self.name = drive_name(config, index)
        self.folder = f"{self.date}/{self.name}"
        rng = np.random.default_rng([config.seed, index])
        steps = rng.uniform(0.85, 1.15, size=config.frames)  # ~1 m per frame
        self.s = 5.0 + np.concatenate([[0.0], np.cumsum(steps[:-1])])
        self.scene: Scene = make_scene(rng, float(self.s[-1]) + 10)
        self.caster = Caster(self.scene)
        self.size = date_size(config, self.date)
        self.K = camera_matrix(config, self.date)
        self.lateral = rng.uniform(-1.2, 1.2)  # drive slightly off the centreline

    def camera_pose(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Reference-camera (cam 0) centre and rotation camera→world (columns right, down, forward)."""
        xy, heading = self.scene.path.at(self.s[frame])
        left = np.array([-np.sin(heading), np.cos(heading)])
        centre = np.array([*(xy + left * self.lateral), CAMERA_HEIGHT])
        fwd = np.array([np.cos(heading), np.sin(heading), 0.0])
        right = np.array([np.sin(heading), -np.cos(heading), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        return centre, np.stack([right, down, fwd], 1)

    def imu_poses(self) -> np.ndarray:
        """``(frames, 4, 4)`` IMU → world poses of the rig (camera 0's pose and KITTI's
        IMU → Velodyne → camera 0 chain): what the drive's ``oxts/`` records."""
        cam0_from_imu = _matrix(VELO_R, VELO_T) @ _matrix(IMU_R, IMU_T)
        return np.stack([_matrix(R, centre) @ cam0_from_imu for centre, R in map(self.camera_pose, range(self.config.frames))])

    def camera_centre(self, frame: int, camera: int = 2) -> np.ndarray:
        """Camera ``camera``'s centre in the world at ``frame`` (metres)."""
        centre0, R = self.camera_pose(frame)
        return centre0 + R @ np.array([CAMERA_X[camera], 0.0, 0.0])

    def render(self, frame: int, camera: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """RGB ``(H, W, 3)`` uint8 and exact depth ``(H, W)`` float32 (camera z; 0 for sky)."""
        H, W = self.size
        centre0, R = self.camera_pose(frame)
        origin = centre0 + R @ np.array([CAMERA_X[camera], 0.0, 0.0])
        u, v = np.meshgrid(np.arange(W) + 1.0, np.arange(H) + 1.0)  # KITTI's 1-based projection
        K = self.K
        rays_c = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
        dirs = rays_c @ R.T
        t, obj, face = self.caster.cast(origin, dirs, self._image_candidates(origin, R, W, H))
        rgb = self.caster.shade(origin, dirs, t, obj, face, -rays_c[:, 1] / np.linalg.norm(rays_c, axis=1))
        depth = np.where(np.isfinite(t), t, 0.0).reshape(H, W).astype(np.float32)  # rays have z = 1
        return (rgb.reshape(H, W, 3) * 255 + 0.5).astype(np.uint8), depth

    def _image_candidates(self, origin, R, W, H, near=0.05):
        corners = self.scene.boxes.corners()  # (N, 8, 3)
        cam = (corners - origin) @ R  # camera coordinates
        edges = [(a, b) for a in range(8) for b in range(8) if a < b and bin(a ^ b).count("1") == 1]
        out = []
        for k in range(len(cam)):
            pts = cam[k]
            front = pts[pts[:, 2] > near]
            extra = []
            for a, b in edges:
                za, zb = pts[a, 2] - near, pts[b, 2] - near
                if za * zb < 0:
                    f = za / (za - zb)
                    extra.append(pts[a] + f * (pts[b] - pts[a]))
            allp = np.concatenate([front, np.array(extra).reshape(-1, 3)]) if extra else front
            if len(allp) == 0:
                continue
            uu = self.K[0, 0] * allp[:, 0] / allp[:, 2] + self.K[0, 2] - 1
            vv = self.K[1, 1] * allp[:, 1] / allp[:, 2] + self.K[1, 2] - 1
            c0, c1 = int(max(0, np.floor(uu.min()) - 1)), int(min(W, np.ceil(uu.max()) + 2))
            r0, r1 = int(max(0, np.floor(vv.min()) - 1)), int(min(H, np.ceil(vv.max()) + 2))
            if c0 >= c1 or r0 >= r1:
                continue
            rows, cols = np.arange(r0, r1), np.arange(c0, c1)
            out.append((k, (rows[:, None] * W + cols[None, :]).ravel()))
        return out

    def velodyne(self, frame: int) -> np.ndarray:
        """``(N, 4)`` float32 scan in the Velodyne frame (x forward, y left, z up; reflectance)."""
        centre0, R = self.camera_pose(frame)
        R_wv = R @ VELO_R  # velodyne → world (velo→cam then cam→world)
        origin = centre0 + R @ VELO_T
        elevation = np.deg2rad(np.linspace(2.0, -24.8, BEAMS))
        azimuth = np.deg2rad(np.arange(-180.0, 180.0, self.config.azimuth_step))
        ce, se = np.cos(elevation)[:, None], np.sin(elevation)[:, None]
        d_v = np.stack([ce * np.cos(azimuth), ce * np.sin(azimuth), np.broadcast_to(se, (BEAMS, len(azimuth)))], -1).reshape(-1, 3)
        dirs = d_v @ R_wv.T
        t, obj, _ = self.caster.cast(origin, dirs, self._velo_candidates(origin, R_wv, elevation, azimuth))
        hit = np.isfinite(t) & (t < 120.0)
        pts = d_v[hit] * t[hit, None]
        rng = np.random.default_rng([self.config.seed, self.index, frame])
        refl = rng.uniform(0.0, 1.0, size=(len(pts), 1))
        return np.concatenate([pts, refl], 1).astype(np.float32)

    def _velo_candidates(self, origin, R_wv, elevation, azimuth):
        corners = (self.scene.boxes.corners() - origin) @ R_wv  # velodyne frame
        A = len(azimuth)
        out = []
        step = azimuth[1] - azimuth[0]
        for k in range(len(corners)):
            p = corners[k]
            rng_xy = np.hypot(p[:, 0], p[:, 1])
            if rng_xy.min() > 130:
                continue
            az = np.arctan2(p[:, 1], p[:, 0])
            centre = np.arctan2(p[:, 1].mean(), p[:, 0].mean())
            rel = (az - centre + np.pi) % (2 * np.pi) - np.pi
            inside = np.all(np.abs(p[:, :2]).max(0) < 0) or rng_xy.min() < 0.5
            if inside or rel.max() - rel.min() > np.pi:
                cols = np.arange(A)
            else:
                lo, hi = centre + rel.min() - step, centre + rel.max() + step
                cols = (np.arange(np.floor((lo - azimuth[0]) / step), np.ceil((hi - azimuth[0]) / step) + 1).astype(int)) % A
            el = np.arctan2(p[:, 2], np.maximum(rng_xy, 1e-6))
            rows = np.nonzero((elevation >= el.min() - 0.01) & (elevation <= el.max() + 0.01))[0]
            if rows.size == 0:
                continue
            out.append((k, (rows[:, None] * A + np.unique(cols)[None, :]).ravel()))
        return out


def _write_drive(args: tuple[SynthConfig, int]) -> list[str]:
    config, index = args
    drive = SyntheticDrive(config, index)
    base = Path(config.root) / drive.folder
    for cam in (2, 3):
        (base / f"image_0{cam}" / "data").mkdir(parents=True, exist_ok=True)
    (base / "velodyne_points" / "data").mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality] if config.ext == "jpg" else []
    for frame in range(config.frames):
        for cam in (2, 3):
            rgb, _ = drive.render(frame, cam)
            path = base / f"image_0{cam}" / "data" / f"{frame:010d}.{config.ext}"
            if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params):
                raise OSError(f"{path}: could not write image")
        drive.velodyne(frame).tofile(velodyne_path(config.root, drive.folder, frame))
    write_oxts(base, poses_to_records(drive.imu_poses()))
    return [drive.folder]


def generate_dataset(config: SynthConfig, progress: bool = True) -> Path:
    """Generate the whole tree (calibration, drives, splits, ``gt_depths.npz``); returns the split dir."""
    from depthbins.data.kitti.ground_truth import export_gt_depths
    from depthbins.data.kitti.make_split import build_split, write_split_dir

    root = Path(config.root)
    root.mkdir(parents=True, exist_ok=True)
    for date in {drive_name(config, i)[0] for i in range(config.drives)}:
        c2c, v2c = calibration(config, date)
        write_calib_file(root / date / CAM_TO_CAM, c2c) if (root / date).mkdir(parents=True, exist_ok=True) is None else None
        write_calib_file(root / date / VELO_TO_CAM, v2c)
        write_calib_file(root / date / IMU_TO_VELO, imu_to_velo())
    jobs = [(config, i) for i in range(config.drives)]
    done = 0
    if config.workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(config.workers) as pool:
            for _ in pool.map(_write_drive, jobs):
                done += 1
                if progress:
                    print(f"\rsynthetic KITTI: {done}/{len(jobs)} drives", end="", flush=True)
    else:
        for job in jobs:
            _write_drive(job)
            done += 1
            if progress:
                print(f"\rsynthetic KITTI: {done}/{len(jobs)} drives", end="", flush=True)
    if progress:
        print()
    test = [drive_name(config, i)[1] for i in range(config.drives - config.test_drives, config.drives)]
    split = build_split(root, ext=config.ext, test_drives=test, val_fraction=config.val_fraction, test_stride=config.test_stride, seed=config.seed)
    split_dir = root / "splits"
    write_split_dir(split_dir, split)
    export_gt_depths(root, split["test"], split_dir / "gt_depths.npz")
    (split_dir / "synth_config.txt").write_text("".join(f"{k}: {v}\n" for k, v in asdict(config).items()))
    return split_dir


def generate_odometry(config: SynthConfig, sequences=(9,), train_sequences=()) -> Path:
    """KITTI odometry's layout from synthetic drives: ``sequences/<nn>/image_2|3/<frame:06d>.<ext>``,
    ``calib.txt`` (P0…P3, Tr) and ``poses/<nn>.txt`` (camera 0 → frame 0's camera, 3×4 per line:
    KITTI's convention), with Monodepth2-format split files in ``<root>/splits``: ``test_files_<nn>.txt``
    (every frame but the last, left camera) for each of ``sequences``, and train/val lines (frames
    with both neighbours, both cameras) from ``train_sequences``. Returns the split folder."""
    from depthbins.data.kitti.odometry import poses_path, sequence_dir, write_poses
    from depthbins.data.kitti.splits import SplitEntry, odom_test_file, write_split_file

    root = Path(config.root)
    split_dir = root / "splits"
    split_dir.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality] if config.ext == "jpg" else []
    trainval = []
    for seq in list(sequences) + [s for s in train_sequences if s not in sequences]:
        drive = SyntheticDrive(config, 1000 + int(seq))  # its own scene and trajectory
        folder = sequence_dir(root, seq)
        for cam in (2, 3):
            (folder / f"image_{cam}").mkdir(parents=True, exist_ok=True)
        K = drive.K
        calib = {}
        for cam in range(4):
            cam_x = {0: 0.0, 1: 0.5372, 2: CAMERA_X[2], 3: CAMERA_X[3]}[cam]
            P = np.zeros((3, 4))
            P[:, :3] = K
            P[0, 3] = -K[0, 0] * cam_x
            calib[f"P{cam}"] = P.ravel()
        Tr = np.eye(4)[:3]
        Tr[:, :3], Tr[:, 3] = VELO_R, VELO_T
        calib["Tr"] = Tr.ravel()
        write_calib_file(folder / "calib.txt", calib)
        poses = []
        for frame in range(config.frames):
            for cam in (2, 3):
                rgb, _ = drive.render(frame, cam)
                path = folder / f"image_{cam}" / f"{frame:06d}.{config.ext}"
                if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params):
                    raise OSError(f"{path}: could not write image")
            centre, R = drive.camera_pose(frame)
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, centre
            poses.append(T)
        first = np.linalg.inv(poses[0])
        write_poses(poses_path(root, seq), np.stack([first @ T for T in poses]))
        if seq in sequences:
            write_split_file(split_dir / odom_test_file(seq), [SplitEntry(str(int(seq)), f, "l") for f in range(config.frames - 1)])
        if seq in train_sequences:
            trainval += [SplitEntry(str(int(seq)), f, side) for f in range(1, config.frames - 1) for side in ("l", "r")]
    if trainval:
        order = np.random.default_rng(config.seed).permutation(len(trainval))
        n_val = max(1, int(round(config.val_fraction * len(trainval))))
        write_split_file(split_dir / "val_files.txt", [trainval[i] for i in sorted(order[:n_val])])
        write_split_file(split_dir / "train_files.txt", [trainval[i] for i in sorted(order[n_val:])])
    return split_dir
