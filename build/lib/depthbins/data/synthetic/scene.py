"""Procedural street scenes: a curving road, façades, parked cars, poles, open stretches.

World frame: X, Y on the ground, Z up (metres). The road centreline is a path of straight stretches
and constant-radius turns parametrised by arc length ``s``; objects are yaw-oriented boxes placed
in path coordinates (``s``, lateral offset).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# materials
GROUND, FACADE, CAR, POLE, BACKDROP = range(5)


@dataclass
class Boxes:
    """N yaw-oriented boxes: ``centre (N, 3)``, ``half (N, 3)`` (forward, lateral, up), ``yaw (N,)``,
    ``material (N,)``, ``colour (N, 3)`` in [0, 1], ``seed (N,)`` texture offsets."""

    centre: np.ndarray
    half: np.ndarray
    yaw: np.ndarray
    material: np.ndarray
    colour: np.ndarray
    seed: np.ndarray

    def __len__(self) -> int:
        return len(self.yaw)

    def corners(self) -> np.ndarray:
        """``(N, 8, 3)`` world corners."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        local = signs[None] * self.half[:, None]
        c, s = np.cos(self.yaw)[:, None], np.sin(self.yaw)[:, None]
        x = c * local[..., 0] - s * local[..., 1]
        y = s * local[..., 0] + c * local[..., 1]
        return np.stack([x, y, local[..., 2]], -1) + self.centre[:, None]


@dataclass
class RoadPath:
    """Centreline samples every ``step`` metres: ``xy (M, 2)``, ``heading (M,)``."""

    xy: np.ndarray
    heading: np.ndarray
    step: float

    def at(self, s: np.ndarray | float):
        """Position and heading at arc length ``s`` (linear interpolation)."""
        i = np.clip(np.asarray(s) / self.step, 0, len(self.heading) - 1.001)
        i0 = np.floor(i).astype(int)
        f = i - i0
        xy = self.xy[i0] * (1 - f)[..., None] + self.xy[i0 + 1] * f[..., None]
        heading = self.heading[i0] * (1 - f) + self.heading[i0 + 1] * f
        return xy, heading


def make_path(rng: np.random.Generator, length: float, step: float = 0.25) -> RoadPath:
    """Straight stretches (15–50 m) alternating with turns (radius 25–60 m, 20–80°)."""
    curvature = []
    while len(curvature) * step < length:
        curvature += [0.0] * int(rng.uniform(15, 50) / step)
        if rng.random() < 0.7:
            radius, angle = rng.uniform(25, 60), np.deg2rad(rng.uniform(20, 80))
            curvature += [rng.choice([-1, 1]) / radius] * int(radius * angle / step)
    kappa = np.array(curvature[: int(length / step) + 2])
    heading = np.concatenate([[0.0], np.cumsum(kappa[:-1] * step)]) + rng.uniform(-np.pi, np.pi)
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(step * np.stack([np.cos(heading[:-1]), np.sin(heading[:-1])], 1), 0)])
    return RoadPath(xy, heading, step)


@dataclass
class Scene:
    path: RoadPath
    boxes: Boxes
    road_half_width: float
    sidewalk: float
    ground_noise: np.ndarray  # (256, 256) lattice for value noise


def _hsv_colour(rng, hue_range=(0, 1), sat=(0.1, 0.5), val=(0.4, 0.9)) -> np.ndarray:
    import colorsys

    return np.array(colorsys.hsv_to_rgb(rng.uniform(*hue_range), rng.uniform(*sat), rng.uniform(*val)))


def make_scene(rng: np.random.Generator, length: float) -> Scene:
    """A street of ``length`` metres with objects on both sides."""
    path = make_path(rng, length + 150.0)
    road = rng.uniform(3.5, 6.0)
    sidewalk = rng.uniform(2.0, 3.5)
    rows: list[tuple] = []  # (s, lateral, z, half_f, half_l, half_z, material, colour)

    def add(s, lat, z, hf, hl, hz, material, colour):
        rows.append((s, lat, z, hf, hl, hz, material, colour))

    total = length + 150.0
    for side in (-1, 1):
        s = rng.uniform(-5, 5)
        while s < total:
            if rng.random() < 0.18:  # open area: nothing but a far backdrop
                gap = rng.uniform(15, 40)
                add(s + gap / 2, side * rng.uniform(40, 90), 0, gap / 2, rng.uniform(5, 15), rng.uniform(4, 15), BACKDROP, _hsv_colour(rng, (0.2, 0.4), (0.2, 0.5), (0.3, 0.6)))
                s += gap
                continue
            lf = rng.uniform(8, 25)
            depth = rng.uniform(8, 14)
            height = rng.uniform(5, 22)
            lat = road + sidewalk + rng.uniform(0, 6) + depth / 2
            add(s + lf / 2, side * lat, height / 2, lf / 2, depth / 2, height / 2, FACADE, _hsv_colour(rng))
            s += lf + (rng.uniform(0.5, 6) if rng.random() < 0.6 else 0.0)
        # parked cars
        s = rng.uniform(0, 8)
        while s < total:
            if rng.random() < 0.4:
                colour = _hsv_colour(rng, sat=(0.2, 0.9), val=(0.2, 0.95))
                lat = side * (road - 1.1 + rng.uniform(-0.2, 0.2))
                add(s, lat, 0.55, 2.1, 0.9, 0.55, CAR, colour)  # body
                add(s - 0.3, lat, 1.35, 1.2, 0.8, 0.3, CAR, colour * 0.6)  # cabin
            s += rng.uniform(6, 9)
        # poles
        s = rng.uniform(0, 15)
        while s < total:
            add(s, side * (road + 0.6), 3.0, 0.12, 0.12, 3.0, POLE, np.array([0.45, 0.45, 0.47]))
            s += rng.uniform(12, 25)
    # a few far landmarks straight ahead at turns for far-range depth
    for s in rng.uniform(40, total, size=6):
        add(s, rng.uniform(-60, 60), 0, rng.uniform(5, 20), rng.uniform(5, 20), rng.uniform(10, 30), BACKDROP, _hsv_colour(rng, val=(0.3, 0.7)))
    arr = np.array([r[:6] for r in rows], dtype=np.float64)
    xy, heading = path.at(arr[:, 0])
    normal = np.stack([-np.sin(heading), np.cos(heading)], 1)  # left of the heading
    centre_xy = xy + normal * arr[:, 1:2]
    z = arr[:, 2]
    # keep objects off the road itself (turns can bring far boxes back near the path)
    keep = np.ones(len(rows), bool)
    for k, row in enumerate(rows):
        if row[6] in (BACKDROP,):
            d = np.min(np.linalg.norm(path.xy[::8] - centre_xy[k], axis=1))
            keep[k] = d > max(row[3], row[4]) * 1.5 + road + 3
    boxes = Boxes(
        centre=np.concatenate([centre_xy, z[:, None]], 1)[keep],
        half=arr[keep, 3:6],
        yaw=heading[keep],
        material=np.array([r[6] for r in rows])[keep],
        colour=np.array([r[7] for r in rows])[keep],
        seed=rng.uniform(0, 256, size=(int(keep.sum()), 2)),
    )
    # half heights put boxes on the ground: centre z = half z (already for facades); fix the rest
    boxes.centre[:, 2] = np.where(boxes.material == BACKDROP, boxes.half[:, 2], boxes.centre[:, 2])
    return Scene(path, boxes, road, sidewalk, rng.random((256, 256)))
