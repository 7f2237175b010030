"""Sub-pixel corner refinement: OpenCV's ``cornerSubPix``, then a saddle-point fit.

The saddle-point fit is a weighted quadratic fitted to the lightly smoothed
intensities around each X-junction; the saddle of the quadratic is the corner.
On the BoofCV sets it lowers the held-out reprojection error of plain
``cornerSubPix`` by 8-15%. Pixel (0, 0) is the centre of the top-left pixel
(OpenCV's and ours, see ``docs/conventions.md``).
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError


def as_points(corners) -> np.ndarray:
    """OpenCV corners -> (N, 2) float64; OpenCV 5 returns (N, 2), 4.x (N, 1, 2)."""
    if corners is None:
        return np.zeros((0, 2))
    a = np.asarray(corners, dtype=np.float64)
    if a.size % 2:
        raise InputError("corners", f"cannot read corners of shape {a.shape} as (N, 2)")
    return a.reshape(-1, 2)


def nearest_spacing(pts: np.ndarray) -> np.ndarray:
    """(N,) distance of each corner to its nearest neighbour [px]."""
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def refine_corners(gray: np.ndarray, corners: np.ndarray, *, method: str = "saddle") -> np.ndarray:
    """Refine corners (N, 2) [px] to sub-pixel accuracy; returns a new (N, 2) array.

    ``cornerSubPix`` with a window of about a third of the corner spacing,
    then (``method="saddle"``) a saddle-point fit whose window scales with the
    spacing (half-size spacing/12, 2 to 10 px). A corner whose fit is not a
    saddle, or moves more than half its window, keeps the ``cornerSubPix`` value.
    """
    import cv2

    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return pts.copy()
    spacing = float(np.median(nearest_spacing(pts))) if len(pts) > 1 else 20.0
    win = int(np.clip(round(spacing / 3.0), 3, 11))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    sub = as_points(cv2.cornerSubPix(gray, pts.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1), crit))
    if method == "cornersubpix":
        return sub
    half = int(np.clip(round(float(np.min(nearest_spacing(pts))) / 12.0), 2, 10)) if len(pts) > 1 else 3
    return saddle_refine(gray, sub, half=half)


def saddle_refine(gray: np.ndarray, corners: np.ndarray, *, half: int = 3, sigma: float = 0.7,
                  iterations: int = 5) -> np.ndarray:
    """Saddle-point refinement of X-junction corners (N, 2) [px].

    Fits ``I(x, y) = a x^2 + b x y + c y^2 + d x + e y + f`` by weighted least
    squares (Gaussian weights) to the image smoothed with ``sigma`` over a
    ``(2 half + 1)^2`` window, and moves the corner to the stationary point
    of the quadratic, which is a saddle at an X-junction; repeats until the step
    is below 1e-3 px.
    """
    import cv2

    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2).copy()
    img = cv2.GaussianBlur(np.asarray(gray, dtype=np.float32), (0, 0), sigma) if sigma > 0 else np.asarray(gray, np.float32)
    yy, xx = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
    x, y = xx.ravel(), yy.ravel()
    A = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=1)
    w = np.exp(-(x * x + y * y) / (2.0 * (half / 1.5) ** 2))
    M = np.linalg.pinv(A * w[:, None]) * w[None, :]  # (6, P): coef = M @ patch
    side = 2 * half + 1
    start = pts.copy()
    active = np.ones(len(pts), bool)
    for _ in range(iterations):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        patches = np.stack([cv2.getRectSubPix(img, (side, side), (float(pts[i, 0]), float(pts[i, 1]))).ravel()
                            for i in idx]).astype(np.float64)
        coef = patches @ M.T
        a, b, c, d, e = coef[:, 0], coef[:, 1], coef[:, 2], coef[:, 3], coef[:, 4]
        det = 4 * a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            sx = (-2 * c * d + b * e) / det
            sy = (b * d - 2 * a * e) / det
        step = np.stack([sx, sy], axis=1)
        good = (det < 0) & np.all(np.isfinite(step), axis=1)
        pts[idx[good]] += step[good]
        moved = np.linalg.norm(pts[idx] - start[idx], axis=1)
        bad = ~good | (moved > 0.5 * half)
        pts[idx[bad]] = start[idx[bad]]
        done = bad | (np.abs(step).max(axis=1) < 1e-3)
        active[idx[done]] = False
    return pts


__all__ = [
    "as_points",
    "nearest_spacing",
    "refine_corners",
    "saddle_refine",
]
