"""Camera intrinsics of your own footage: ``cam.txt`` per sequence or one ``intrinsics.yaml``.

Two files, read in this order for each sequence:

- ``<root>/<sequence>/cam.txt``: the 3×3 K in the *stored images'* pixels, three rows of three
  numbers (sc_depth's convention; ``depthbins-prepare-video`` writes it);
- ``<root>/intrinsics.yaml``: one camera for every sequence without a ``cam.txt``::

      fx: 718.9
      fy: 718.9
      cx: 607.2
      cy: 185.2
      width: 1241        # the size the numbers refer to: the stored images' size
      height: 376
      distortion: [k1, k2, p1, p2, k3]   # optional, OpenCV's order (4, 5, 8, 12 or 14 values)

A K that does not fit its images is refused with the file named: non-positive focal lengths, a
principal point outside the image, a last row other than ``0 0 1``, or an ``intrinsics.yaml`` whose
``width``/``height`` are not the images' size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from depthbins.data.errors import DataError

CAM_TXT = "cam.txt"
INTRINSICS_YAML = "intrinsics.yaml"
#: the lengths OpenCV accepts for a distortion vector
DISTORTION_LENGTHS = (4, 5, 8, 12, 14)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in pixels of ``width × height`` images; ``distortion`` in OpenCV's order
    (empty: none); ``source`` names the file it came from (for error messages)."""

    K: np.ndarray  # (3, 3) float64
    width: int
    height: int
    distortion: tuple[float, ...] = ()
    source: str = ""
    stated_size: bool = field(default=False, compare=False)  # the file gave width/height (intrinsics.yaml)

    def check_fits(self, height: int, width: int, images: str) -> None:
        """``DataError`` unless this K describes images of ``height × width`` (``images`` names them)."""
        if self.stated_size and (self.height, self.width) != (height, width):
            raise DataError(f"{self.source}: the intrinsics are for {self.width}x{self.height} images, but {images} are {width}x{height} "
                            "(state the stored images' size and K in their pixels)")
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        if not 0 < cx < width or not 0 < cy < height:
            raise DataError(f"{self.source}: the principal point ({cx:g}, {cy:g}) is outside the {width}x{height} images of {images} "
                            "(K must be in the stored images' pixels)")
        if max(fx / width, fy / height) > 50 or min(fx / width, fy / height) < 0.02:
            raise DataError(f"{self.source}: focal lengths fx={fx:g}, fy={fy:g} do not fit {width}x{height} images "
                            f"({images}; a field of view below 1° or above 175°: is K in these images' pixels?)")

    def at_size(self, height: int, width: int) -> Camera:
        return Camera(self.K, width, height, self.distortion, self.source, self.stated_size)

    def normalised(self, crop: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Monodepth2's ``(4, 4)`` K normalised by the image size, after an optional ``crop`` =
        ``(top, left, height, width)`` of the image (float32)."""
        top, left, h, w = crop or (0, 0, self.height, self.width)
        K = np.eye(4, dtype=np.float32)
        K[0, 0], K[0, 2] = self.K[0, 0] / w, (self.K[0, 2] - left) / w
        K[1, 1], K[1, 2] = self.K[1, 1] / h, (self.K[1, 2] - top) / h
        return K


def _check_K(K: np.ndarray, source: str) -> np.ndarray:
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise DataError(f"{source}: expected a 3x3 matrix of finite numbers")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise DataError(f"{source}: the focal lengths K[0,0]={K[0, 0]:g} and K[1,1]={K[1, 1]:g} must be positive")
    if not np.allclose(K[2], [0, 0, 1]) or abs(K[1, 0]) > 1e-9:
        raise DataError(f"{source}: the last row of K must be '0 0 1' and K[1,0] zero, got {K[2].tolist()} (a pinhole K in pixels)")
    return K


def read_cam_txt(path: str | Path) -> np.ndarray:
    """The 3×3 K of a ``cam.txt`` (float64); a malformed file is named with what is wrong."""
    path = Path(path)
    try:
        rows = [line.replace(",", " ").split() for line in path.read_text().splitlines() if line.strip()]
        values = np.array([float(v) for row in rows for v in row], dtype=np.float64)
    except ValueError:
        raise DataError(f"{path}: expected three rows of three numbers (the 3x3 K in pixels), found text that is not a number") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"{path}: cannot read the intrinsics ({err})") from None
    if values.size != 9:
        raise DataError(f"{path}: expected three rows of three numbers (the 3x3 K in pixels), found {values.size} numbers")
    return _check_K(values.reshape(3, 3), str(path))


def read_intrinsics_yaml(path: str | Path) -> Camera:
    """One camera from ``intrinsics.yaml`` (see the module docstring)."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise DataError(f"{path}: cannot read the intrinsics ({str(err).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a mapping with fx, fy, cx, cy, width, height")
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in data]
    if missing:
        raise DataError(f"{path}: missing key(s) {', '.join(missing)} (needs fx, fy, cx, cy, width, height; distortion optional)")
    try:
        fx, fy, cx, cy = (float(data[k]) for k in ("fx", "fy", "cx", "cy"))
        width, height = int(data["width"]), int(data["height"])
        distortion = tuple(float(v) for v in (data.get("distortion") or ()))
    except (TypeError, ValueError):
        raise DataError(f"{path}: fx, fy, cx, cy must be numbers, width and height integers, distortion a list of numbers") from None
    if width <= 0 or height <= 0:
        raise DataError(f"{path}: width and height must be positive, got {width}x{height}")
    if distortion and (len(distortion) not in DISTORTION_LENGTHS or not all(math.isfinite(v) for v in distortion)):
        raise DataError(f"{path}: distortion must hold {', '.join(map(str, DISTORTION_LENGTHS))} finite numbers (OpenCV's order), got {len(distortion)}")
    K = _check_K(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64), str(path))
    camera = Camera(K, width, height, distortion if any(distortion) else (), str(path), stated_size=True)
    camera.check_fits(height, width, "its own width and height")
    return camera


def camera_for(root: Path, sequence: str, height: int, width: int) -> Camera:
    """The camera of ``<root>/<sequence>`` (its ``cam.txt``, else ``<root>/intrinsics.yaml``),
    checked against its images' size ``height × width``."""
    cam = root / sequence / CAM_TXT
    if cam.is_file():
        camera = Camera(read_cam_txt(cam), width, height, (), str(cam))
    elif (root / INTRINSICS_YAML).is_file():
        camera = read_intrinsics_yaml(root / INTRINSICS_YAML)
    else:
        raise DataError(f"{root / sequence}: no intrinsics: put the 3x3 K in pixels in {cam}, or one camera for every sequence in "
                        f"{root / INTRINSICS_YAML} (fx, fy, cx, cy, width, height)")
    camera.check_fits(height, width, f"the images of {root / sequence}")
    return camera.at_size(height, width)


def write_cam_txt(path: str | Path, K: np.ndarray) -> None:
    Path(path).write_text("".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in np.asarray(K, dtype=np.float64)))


def hfov_K(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """A K from a horizontal field of view: square pixels, the principal point at the centre."""
    if not 0 < hfov_deg < 180:
        raise ValueError(f"hfov must lie in (0, 180) degrees, got {hfov_deg}")
    f = width / 2 / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], dtype=np.float64)
