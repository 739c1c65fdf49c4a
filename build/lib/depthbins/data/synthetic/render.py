"""Vectorised ray casting of a :class:`~depthbins.data.synthetic.scene.Scene`.

Rays are intersected with the ground plane analytically and with each box by the slab method, but
only over the rays inside the box's projected bounding rectangle (image) or angular rectangle
(Velodyne), so the cost grows with the covered area rather than boxes × pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from depthbins.data.synthetic.scene import BACKDROP, CAR, FACADE, POLE, Scene

SUN = np.array([0.4, -0.3, 0.85]) / np.linalg.norm([0.4, -0.3, 0.85])


def value_noise(lattice: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear value noise in [0, 1] from a 256×256 float32 lattice, periodic (OpenCV ``remap``)."""
    n = x.size
    if n == 0:
        return np.zeros(0, np.float32)
    width = 1024
    rows = -(-n // width)
    mx = np.zeros(rows * width, np.float32)
    my = np.zeros(rows * width, np.float32)
    mx[:n] = np.mod(x, 256.0)
    my[:n] = np.mod(y, 256.0)
    out = cv2.remap(lattice, mx.reshape(rows, width), my.reshape(rows, width), cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape(-1)[:n]


def fbm(lattice, x, y, octaves=3):
    total, amp, norm = 0.0, 1.0, 0.0
    for _ in range(octaves):
        total = total + amp * value_noise(lattice, x, y)
        norm += amp
        x, y, amp = x * 2.03, y * 2.03, amp * 0.5
    return total / norm


class Caster:
    """Intersects rays ``origin + t·dirs`` (dirs ``(P, 3)`` world) with the scene.

    ``cast(…, windows)`` takes, per box, the index window (flat indices) of candidate rays.
    Returns ``t (P,)`` (inf = no hit), ``obj (P,)`` (−1 ground, −2 nothing, ≥ 0 box), ``face (P,)``.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        b = scene.boxes
        self.cos, self.sin = np.cos(b.yaw), np.sin(b.yaw)

    def cast(self, origin: np.ndarray, dirs: np.ndarray, candidates) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        P = dirs.shape[0]
        # structure of arrays: contiguous float32 columns make every step a fast 1-D ufunc
        dx, dy, dz = (np.ascontiguousarray(dirs[:, i], dtype=np.float32) for i in range(3))
        obj = np.full(P, -2, dtype=np.int64)
        face = np.zeros(P, dtype=np.int64)
        with np.errstate(divide="ignore"):
            tg = np.float32(-origin[2]) / dz
        t = np.where((dz < -1e-9) & (tg > 0), tg, np.float32(np.inf)).astype(np.float32)
        obj[np.isfinite(t)] = -1
        b = self.scene.boxes
        for k, idx in candidates:
            if idx.size == 0:
                continue
            c, s = np.float32(self.cos[k]), np.float32(self.sin[k])
            o = origin - b.centre[k]
            ol = (c * o[0] + s * o[1], -s * o[0] + c * o[1], o[2])
            xk, yk = dx[idx], dy[idx]
            dl = (c * xk + s * yk, c * yk - s * xk, dz[idx])
            near, far, lo_side = None, None, []
            for a in range(3):
                d_a = dl[a]
                d_a[d_a == 0] = 1e-12
                inv = 1.0 / d_a
                t1 = (-b.half[k, a] - ol[a]) * inv
                t2 = (b.half[k, a] - ol[a]) * inv
                tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
                lo_side.append((tmin, t2 < t1))
                near = tmin if near is None else np.maximum(near, tmin)
                far = tmax if far is None else np.minimum(far, tmax)
            hit = (near <= far) & (near > 1e-3) & (near < t[idx])
            if not hit.any():
                continue
            sel = idx[hit]
            t_hit = near[hit]
            t[sel] = t_hit
            obj[sel] = k
            f = np.zeros(len(sel), dtype=np.int64)
            for a in range(3):  # the axis whose slab entry is the hit; + face when entering from +
                tmin, plus = lo_side[a]
                on = tmin[hit] == t_hit
                f[on] = 2 * a + plus[hit][on]
            face[sel] = f
        return t.astype(np.float64), obj, face

    def shade(self, origin: np.ndarray, dirs: np.ndarray, t: np.ndarray, obj: np.ndarray, face: np.ndarray, sky_dir_z: np.ndarray) -> np.ndarray:
        """RGB in [0, 1] for every ray."""
        scene = self.scene
        P = len(t)
        rgb = np.empty((P, 3))
        lat = scene.ground_noise.astype(np.float32)
        # sky
        sky = obj == -2
        if sky.any():
            h = np.clip(sky_dir_z[sky], -0.2, 1)
            base = np.array([0.55, 0.7, 0.92]) * (0.85 + 0.15 * h[:, None]) + np.array([0.25, 0.2, 0.05]) * (1 - h[:, None]) * 0.5
            rgb[sky] = np.clip(base, 0, 1)
        # textures only need float32 (the depth, t, is returned by cast); one column per coordinate
        g = np.nonzero(obj == -1)[0]
        if g.size:
            tg = t[g].astype(np.float32)
            gx = (origin[0] + dirs[g, 0] * tg).astype(np.float32)
            gy = (origin[1] + dirs[g, 1] * tg).astype(np.float32)
            rgb[g] = self._ground(gx, gy, lat)
        bx = np.nonzero(obj >= 0)[0]
        if bx.size:
            tb = t[bx].astype(np.float32)
            hit = [(origin[i] + dirs[bx, i] * tb).astype(np.float32) for i in range(3)]
            rgb[bx] = self._boxes(hit, obj[bx], face[bx], lat)
        np.clip(rgb, 0, 1, out=rgb)
        return rgb

    def _ground(self, px: np.ndarray, py: np.ndarray, lattice: np.ndarray) -> np.ndarray:
        scene = self.scene
        s, lat_off = path_coordinates(scene, px, py)
        a = np.abs(lat_off)
        n_fine = fbm(lattice, px * 3.1 + 17, py * 3.1 + 5, 2)
        n_coarse = value_noise(lattice, px * 0.21, py * 0.21)
        asphalt = (0.26 + 0.18 * n_fine + 0.08 * n_coarse)[:, None] * np.array([1.0, 1.0, 1.03])
        side = (0.5 + 0.2 * n_fine)[:, None] * np.array([0.95, 0.92, 0.86])
        tiles = ((np.floor(s / 1.2) + np.floor(lat_off / 1.2)) % 2)[:, None] * 0.06
        grass = (0.25 + 0.25 * n_fine + 0.1 * n_coarse)[:, None] * np.array([0.55, 0.75, 0.35])
        out = np.where((a < scene.road_half_width)[:, None], asphalt, np.where((a < scene.road_half_width + scene.sidewalk)[:, None], side + tiles, grass))
        centre = (a < 0.12) & ((s % 9.0) < 4.5)
        edge = np.abs(a - (scene.road_half_width - 0.35)) < 0.08
        out[centre | edge] = np.array([0.88, 0.88, 0.82]) * (0.9 + 0.1 * n_fine[centre | edge, None])
        return out * 0.95

    def _boxes(self, p: list[np.ndarray], obj: np.ndarray, face: np.ndarray, lattice: np.ndarray) -> np.ndarray:
        b = self.scene.boxes
        c, s = self.cos[obj].astype(np.float32), self.sin[obj].astype(np.float32)
        centre = b.centre.astype(np.float32)
        ox, oy, oz = p[0] - centre[obj, 0], p[1] - centre[obj, 1], p[2] - centre[obj, 2]
        half = b.half[obj].astype(np.float32)
        lx = c * ox + s * oy + half[:, 0]
        ly = -s * ox + c * oy + half[:, 1]
        lz = oz + half[:, 2]
        axis = face // 2
        # face-plane coordinates (metres): horizontal along the face, vertical
        u = np.where(axis == 0, ly, lx)
        v = np.where(axis == 2, ly, lz)
        seed = b.seed[obj].astype(np.float32)
        noise = fbm(lattice, u * 2.3 + seed[:, 0], v * 2.3 + seed[:, 1], 2)
        base = b.colour[obj].astype(np.float32) * (0.8 + 0.4 * noise)[:, None]
        mat = b.material[obj]
        facade = np.nonzero((mat == FACADE) & (axis != 2))[0]
        if facade.size:
            uf, vf = u[facade] % 3.2, v[facade]
            vm = vf % 3.0
            win = (uf > 0.8) & (uf < 2.4) & (vm > 1.0) & (vm < 2.2) & (vf > 2.0)
            base[facade[win]] = np.array([0.18, 0.22, 0.3], np.float32) * (0.7 + 0.6 * noise[facade[win], None])
            row = (vf * 4).astype(np.int64)
            bricks = ~win & ((row + (u[facade] * 2 + (row % 2) * 0.5).astype(np.int64)) % 7 == 0)
            base[facade[bricks]] *= 0.85
        car_window = np.nonzero((mat == CAR) & (axis != 2) & (half[:, 2] < 0.4))[0]
        base[car_window] = base[car_window] * 0.4 + 0.1
        pole = np.nonzero(mat == POLE)[0]
        base[pole[(v[pole] % 1.0) < 0.1]] *= 0.6
        back = np.nonzero(mat == BACKDROP)[0]
        if back.size:
            base[back] = b.colour[obj[back]] * (0.7 + 0.6 * fbm(lattice, u[back] * 0.4 + 3, v[back] * 0.4 + 9, 2))[:, None]
        # Lambert shading with the face normal in the world
        sign = np.where(face % 2 == 1, 1.0, -1.0).astype(np.float32)
        nlx, nly, nlz = sign * (axis == 0), sign * (axis == 1), sign * (axis == 2)
        nx = c * nlx - s * nly
        ny = s * nlx + c * nly
        lambert = np.clip(nx * SUN[0] + ny * SUN[1] + nlz * SUN[2], 0, 1)
        return base * (0.55 + 0.5 * lambert)[:, None]


def path_coordinates(scene: Scene, x: np.ndarray, y: np.ndarray):
    """Arc length and signed lateral offset (left positive) of ground points, via a raster of the
    nearest centreline sample built once per scene."""
    grid = getattr(scene, "_path_grid", None)
    if grid is None:
        grid = _build_path_grid(scene)
        scene._path_grid = grid
    origin, cell, s_map, lat_map = grid
    gx = np.clip((x - origin[0]) / cell, 0, s_map.shape[1] - 1.001)
    gy = np.clip((y - origin[1]) / cell, 0, s_map.shape[0] - 1.001)
    ix, iy = gx.astype(np.int64), gy.astype(np.int64)
    fx, fy = gx - ix, gy - iy

    def bilerp(m):
        return (m[iy, ix] * (1 - fx) + m[iy, ix + 1] * fx) * (1 - fy) + (m[iy + 1, ix] * (1 - fx) + m[iy + 1, ix + 1] * fx) * fy

    return bilerp(s_map), bilerp(lat_map)


def _build_path_grid(scene: Scene, cell: float = 0.5, margin: float = 160.0):
    path = scene.path
    lo = path.xy.min(0) - margin
    hi = path.xy.max(0) + margin
    nx, ny = int((hi[0] - lo[0]) / cell) + 2, int((hi[1] - lo[1]) / cell) + 2
    xs = lo[0] + cell * np.arange(nx)
    ys = lo[1] + cell * np.arange(ny)
    samples = path.xy[::4]
    heading = path.heading[::4]
    s_samples = np.arange(len(path.xy))[::4] * path.step
    s_map = np.empty((ny, nx))
    lat_map = np.empty((ny, nx))
    X = xs[None, :]
    for j0 in range(0, ny, 64):
        Y = ys[j0 : j0 + 64, None]
        best = np.full((len(Y), nx), np.inf)
        arg = np.zeros((len(Y), nx), dtype=np.int64)
        for k in range(0, len(samples), 256):
            sx, sy = samples[k : k + 256, 0], samples[k : k + 256, 1]
            d = (X[..., None] - sx) ** 2 + (Y[..., None] - sy) ** 2
            a = d.argmin(-1)
            m = np.take_along_axis(d, a[..., None], -1)[..., 0]
            better = m < best
            best[better] = m[better]
            arg[better] = a[better] + k
        dx, dy = X - samples[arg, 0], Y - samples[arg, 1]
        fwd = np.cos(heading[arg]) * dx + np.sin(heading[arg]) * dy
        s_map[j0 : j0 + 64] = s_samples[arg] + fwd
        lat_map[j0 : j0 + 64] = -np.sin(heading[arg]) * dx + np.cos(heading[arg]) * dy
    return lo, cell, s_map, lat_map
