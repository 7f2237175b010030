"""Pinhole camera with OpenCV's lens distortion models.

Convention: camera axes x right, y down, z forward; pixel (0, 0) is the centre
of the top-left pixel, so a pixel ``(u, v)`` covers ``[u - 0.5, u + 0.5] x
[v - 0.5, v + 0.5]``. Distortion acts on normalised coordinates ``(X/Z, Y/Z)``
exactly as in OpenCV:

    r2 = x^2 + y^2
    radial = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    x' = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fx x' + cx,  v = fy y' + cy

Distortion models and their coefficients, in OpenCV order:

    "none"      ()
    "k1k2"      (k1, k2)
    "5"         (k1, k2, p1, p2, k3)            OpenCV's default
    "rational"  (k1, k2, p1, p2, k3, k4, k5, k6)  the paper's 6 radial + 2 tangential
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from rgbde.errors import InputError, check_shape

DISTORTION_MODELS: dict[str, int] = {"none": 0, "k1k2": 2, "5": 5, "rational": 8}


def _number(name: str, value, convert):
    """``convert(value)`` for a camera field; text, lists and None are an ``InputError`` naming the field."""
    if isinstance(value, (str, bytes, bool)) or value is None:
        raise InputError(name, f"must be a number, got {value!r}")
    try:
        return convert(value)
    except (TypeError, ValueError):
        raise InputError(name, f"must be a number, got {value!r}") from None


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera: image size [px], focal lengths and centre [px], distortion.

    Example:
        >>> cam = CameraModel(width=346, height=260, fx=250.0, fy=250.0, cx=172.5, cy=129.5)
        >>> cam.project(np.array([[0.0, 0.0, 1.0]]))
        array([[172.5, 129.5]])
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: str = "none"
    coeffs: tuple[float, ...] = field(default=())

    def __post_init__(self):
        if self.distortion not in DISTORTION_MODELS:
            raise InputError(
                "distortion", f"unknown distortion model {self.distortion!r}; expected one of {sorted(DISTORTION_MODELS)}"
            )
        n = DISTORTION_MODELS[self.distortion]
        coeffs = tuple(_number("coeffs", c, float) for c in self.coeffs)
        if len(coeffs) != n:
            raise InputError("coeffs", f"distortion model {self.distortion!r} takes {n} coefficients, got {len(coeffs)}")
        object.__setattr__(self, "coeffs", coeffs)
        object.__setattr__(self, "width", _number("width", self.width, int))
        object.__setattr__(self, "height", _number("height", self.height, int))
        for name in ("fx", "fy", "cx", "cy"):
            value = _number(name, getattr(self, name), float)
            if not np.isfinite(value):
                raise InputError(name, f"must be finite, got {value}")
            object.__setattr__(self, name, value)
        if self.fx <= 0 or self.fy <= 0:
            raise InputError("fx/fy", f"focal lengths must be positive, got {self.fx}, {self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise InputError("width/height", f"image size must be positive, got {self.width}x{self.height}")

    # ------------------------------------------------------------------ views

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return (self.width, self.height)

    def opencv_distortion(self) -> np.ndarray:
        """Distortion vector in OpenCV's layout: (k1, k2, p1, p2[, k3[, k4, k5, k6]])."""
        c = self.coeffs
        if self.distortion == "none":
            return np.zeros(4)
        if self.distortion == "k1k2":
            return np.array([c[0], c[1], 0.0, 0.0])
        return np.array(c, dtype=np.float64)

    def _full_coeffs(self) -> np.ndarray:
        """(k1, k2, p1, p2, k3, k4, k5, k6), zeros where the model has none."""
        full = np.zeros(8)
        d = self.opencv_distortion()
        full[: len(d)] = d
        return full

    def pinhole(self) -> "CameraModel":
        """The same camera without distortion."""
        return dataclasses.replace(self, distortion="none", coeffs=())

    def crop_resize(self, left: float, top: float, side: float, out_size: int) -> "CameraModel":
        """Camera of a square crop of this image, resized to ``out_size`` pixels.

        The crop's outer edges are at continuous image coordinates ``left`` and
        ``top`` (pixel ``i`` spans ``[i - 0.5, i + 0.5]``) and it is ``side`` pixels
        wide. Output pixel ``u'`` sees input position
        ``u = left + (u' + 0.5) * side / out_size``; distortion is unchanged
        because it acts before the intrinsic matrix.
        """
        s = out_size / side
        return dataclasses.replace(
            self,
            width=out_size,
            height=out_size,
            fx=self.fx * s,
            fy=self.fy * s,
            cx=(self.cx - left) * s - 0.5,
            cy=(self.cy - top) * s - 0.5,
        )

    def scaled(self, factor: float) -> "CameraModel":
        """The camera of the image resized by ``factor`` (e.g. 0.5 halves it)."""
        return dataclasses.replace(
            self,
            width=int(round(self.width * factor)),
            height=int(round(self.height * factor)),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
        )

    # ------------------------------------------------------------------ maths

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Normalised coordinates (..., 2) -> distorted normalised coordinates (..., 2)."""
        xy = np.asarray(xy, dtype=np.float64)
        if self.distortion == "none":
            return xy.copy()
        k1, k2, p1, p2, k3, k4, k5, k6 = self._full_coeffs()
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """3D points (..., 3) [m] in this camera's frame -> pixels (..., 2).

        Points with z <= 0 (behind the camera) give NaN.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        check_shape("points_cam", p, (..., 3))
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[..., :2] / z[..., None]
        xy = np.where((z > 0)[..., None], xy, np.nan)
        d = self.distort(xy)
        return np.stack([self.fx * d[..., 0] + self.cx, self.fy * d[..., 1] + self.cy], axis=-1)

    def undistort_points(self, pixels: np.ndarray, *, iterations: int = 20) -> np.ndarray:
        """Pixels (..., 2) -> undistorted normalised coordinates (..., 2).

        Inverts ``distort`` by Newton's method (Jacobian by central differences),
        started from the distorted coordinates; converges to machine precision for
        any distortion a real lens has, where OpenCV's default 5 fixed-point
        iterations stop early.
        """
        px = np.asarray(pixels, dtype=np.float64)
        check_shape("pixels", px, (..., 2))
        target = np.stack([(px[..., 0] - self.cx) / self.fx, (px[..., 1] - self.cy) / self.fy], axis=-1)
        if self.distortion == "none":
            return target
        xy = target.copy()
        h = 1e-7
        ex = np.array([h, 0.0])
        ey = np.array([0.0, h])
        for _ in range(iterations):
            r = self.distort(xy) - target
            jx = (self.distort(xy + ex) - self.distort(xy - ex)) / (2 * h)
            jy = (self.distort(xy + ey) - self.distort(xy - ey)) / (2 * h)
            a, c = jx[..., 0], jx[..., 1]
            b, d = jy[..., 0], jy[..., 1]
            det = a * d - b * c
            with np.errstate(divide="ignore", invalid="ignore"):
                dx = (d * r[..., 0] - b * r[..., 1]) / det
                dy = (-c * r[..., 0] + a * r[..., 1]) / det
            step = np.stack([dx, dy], axis=-1)
            xy = xy - np.where(np.isfinite(step), step, 0.0)
            if np.nanmax(np.abs(step), initial=0.0) < 1e-15:
                break
        return xy

    def unproject(self, pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) and depth z (...) [m] -> 3D points (..., 3) in the camera frame."""
        xy = self.undistort_points(pixels)
        z = np.asarray(depth, dtype=np.float64)
        return np.concatenate([xy * z[..., None], z[..., None]], axis=-1)

    def pixel_grid(self) -> np.ndarray:
        """(height, width, 2) pixel centres (u, v)."""
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        return np.stack([u, v], axis=-1)

    def undistort_image(self, image: np.ndarray, *, interpolation: int | None = None) -> np.ndarray:
        """Resample an image of this camera into its pinhole twin (same K, no distortion)."""
        import cv2

        if self.distortion == "none":
            return np.array(image, copy=True)
        interp = cv2.INTER_LINEAR if interpolation is None else interpolation
        map1, map2 = cv2.initUndistortRectifyMap(self.K, self.opencv_distortion(), None, self.K, self.size, cv2.CV_32FC1)
        return cv2.remap(image, map1, map2, interp)

    # ------------------------------------------------------------------- dict

    def to_dict(self) -> dict:
        """Plain-JSON form; ``from_dict`` reads it back."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "distortion": self.distortion,
            "coeffs": list(self.coeffs),
        }

    @classmethod
    def from_dict(cls, d: dict, *, where: str = "camera") -> "CameraModel":
        """Inverse of ``to_dict``; a missing key raises ``InputError`` naming ``where``."""
        try:
            return cls(
                width=d["width"],
                height=d["height"],
                fx=d["fx"],
                fy=d["fy"],
                cx=d["cx"],
                cy=d["cy"],
                distortion=str(d.get("distortion", "none")),
                coeffs=tuple(d.get("coeffs", ())),
            )
        except KeyError as exc:
            raise InputError(where, f"camera description lacks key {exc.args[0]!r}") from None
        except InputError as exc:
            raise InputError(where, f"{exc.where}: {exc.problem}") from None

    @classmethod
    def from_opencv(cls, K: np.ndarray, dist: np.ndarray, width: int, height: int) -> "CameraModel":
        """From OpenCV's K (3, 3) and distortion vector (length 0, 4, 5, 8, ...).

        The model is the smallest of ours that holds the non-zero coefficients.
        """
        d = np.zeros(8)
        dist = np.asarray(dist, dtype=np.float64).ravel()
        if dist.size > 8 and np.any(dist[8:] != 0):
            raise InputError("dist", "thin-prism and tilt coefficients (beyond 8) are not supported")
        d[: min(8, dist.size)] = dist[:8]
        if np.any(d[5:] != 0):
            model, coeffs = "rational", tuple(d)
        elif np.any(d[2:5] != 0):
            model, coeffs = "5", tuple(d[:5])
        elif np.any(d[:2] != 0):
            model, coeffs = "k1k2", tuple(d[:2])
        else:
            model, coeffs = "none", ()
        K = np.asarray(K, dtype=np.float64)
        return cls(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2], model, coeffs)
