"""Sub-pixel refinement: chessboard corners (``cornerSubPix``, then a saddle-point fit) and circle centres.

The saddle-point fit is a weighted quadratic fitted to the lightly smoothed
intensities around each X-junction; the saddle of the quadratic is the corner.
On the BoofCV sets it lowers the held-out reprojection error of plain
``cornerSubPix`` by 8-15%. Pixel (0, 0) is the centre of the top-left pixel
(OpenCV's and ours, see ``docs/conventions.md``).

Circle centres (``refine_circle_centres``) are the darkness-weighted centroids
of the blobs against a background plane fitted around each; a blob detector's
centre (the mean of its contours' centres over thresholds) is off by up to a few
tenths of a pixel on a small, noisy blob.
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


def refine_circle_centres(gray: np.ndarray, centres: np.ndarray, diameters_px: np.ndarray, *,
                          iterations: int = 4) -> np.ndarray:
    """Sub-pixel centres (N, 2) [px] of dark circles (blobs) on a light ground; returns a new array.

    Args:
        gray: (H, W) image.
        centres: (N, 2) first centres [px] (e.g. a blob detector's).
        diameters_px: (N,) blob diameters [px] (the detector's ``KeyPoint.size``).

    Per blob, a plane ``a + b x + c y`` is fitted to a 2.5 px ring around a disc
    (the light ground, shaded or not; ring pixels darker than halfway between the
    ground's median and the blob are left out: a tilted circle's long axis or a
    neighbour reaching into the ring), and the centre is the centroid of
    ``max(0, plane - I)`` over the disc: the blob's area centroid, its blurred,
    partly covered edge pixels weighted by how dark they are. The disc reaches past
    the blob (0.625 of its diameter plus 1.5 px: blur and the detector's size
    error) but stops 1 px short of where the nearest neighbour's blob begins; it
    follows the centroid for ``iterations`` rounds. Under perspective this is the
    centre of the imaged ellipse, which is not the image of the circle's centre
    (``rgbde.calib.circle_bias`` measures that bias and takes it out).
    """
    img = np.asarray(gray, dtype=np.float64)
    h, w = img.shape[:2]
    pts = np.asarray(centres, dtype=np.float64).reshape(-1, 2).copy()
    diam = np.asarray(diameters_px, dtype=np.float64).ravel()
    if len(pts) == 0:
        return pts
    near = nearest_spacing(pts) if len(pts) > 1 else np.full(len(pts), np.inf)
    for k in range(len(pts)):
        r_in = max(1.5, min(0.625 * diam[k] + 1.5, near[k] - 0.5 * diam[k] - 1.0))
        r_out = r_in + 2.5
        c = pts[k].copy()
        for _ in range(iterations):
            x0, x1 = int(max(0, np.floor(c[0] - r_out))), int(min(w - 1, np.ceil(c[0] + r_out)))
            y0, y1 = int(max(0, np.floor(c[1] - r_out))), int(min(h - 1, np.ceil(c[1] + r_out)))
            yy, xx = np.mgrid[y0:y1 + 1, x0:x1 + 1].astype(np.float64)
            d = np.hypot(xx - c[0], yy - c[1])
            patch = img[y0:y1 + 1, x0:x1 + 1]
            ring = (d > r_in) & (d <= r_out)
            disc = d <= r_in
            if ring.sum() < 6 or disc.sum() < 3:
                break
            level = np.median(patch[ring])
            ring &= patch >= 0.5 * (level + patch[disc].min())
            if ring.sum() < 6:
                break
            A = np.stack([np.ones(ring.sum()), xx[ring] - c[0], yy[ring] - c[1]], axis=1)
            coef = np.linalg.lstsq(A, patch[ring], rcond=None)[0]
            ground = coef[0] + coef[1] * (xx[disc] - c[0]) + coef[2] * (yy[disc] - c[1])
            wgt = np.maximum(ground - patch[disc], 0.0)
            if wgt.sum() <= 0:
                break
            new = np.array([(wgt * xx[disc]).sum(), (wgt * yy[disc]).sum()]) / wgt.sum()
            step = float(np.hypot(*(new - c)))
            c = new
            if step < 1e-3:
                break
        if np.hypot(*(c - pts[k])) <= 0.5 * max(diam[k], 2.0):  # a centroid that ran off keeps the detector's value
            pts[k] = c
    return pts


__all__ = [
    "as_points",
    "nearest_spacing",
    "refine_circle_centres",
    "refine_corners",
    "saddle_refine",
]
