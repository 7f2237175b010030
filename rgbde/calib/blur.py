"""Edge blur of a detected board [px]: the width of the intensity step across its squares' edges.

``detect`` rejects a view as ``"blurred"`` when it exceeds ``DetectOptions.max_blur_px``.
"""

from __future__ import annotations

import numpy as np

from rgbde.calib.boards import CharucoBoard


def _profile_sigma(img: np.ndarray, mids: np.ndarray, normals: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Blur sigma [px] of step edges crossed by profiles along ``normals`` at ``mids``."""
    import cv2

    s = np.linspace(-0.3, 0.3, 61)
    pts = mids[:, None, :] + (s[None, :, None] * lengths[:, None, None]) * normals[:, None, :]
    prof = cv2.remap(img, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32), cv2.INTER_LINEAR).astype(np.float64)
    ds = (s[1] - s[0]) * lengths
    der = np.abs(np.gradient(prof, axis=1)) / ds[:, None]
    rng = np.percentile(prof, 95, axis=1) - np.percentile(prof, 5, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        sig = rng / (der.max(axis=1) * np.sqrt(2 * np.pi))
    return sig[np.isfinite(sig) & (rng > 10)]


def edge_blur_px(gray: np.ndarray, corners: np.ndarray, grid: tuple[int, int]) -> float:
    """Median Gaussian blur sigma [px] of the board's edges, measured across the
    edge midway between neighbouring corners of a ``grid = (cols, rows)`` board.

    A sharp edge gives about 0.7-1 px (the optics and the sensor); a Gaussian
    blur of sigma s adds in quadrature.
    """
    cols, rows = grid
    g = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    a = np.concatenate([g[:, :-1].reshape(-1, 2), g[:-1].reshape(-1, 2)])
    b = np.concatenate([g[:, 1:].reshape(-1, 2), g[1:].reshape(-1, 2)])
    return _blur_between(gray, a, b)


def edge_blur_px_charuco(gray, corners, ids, target: CharucoBoard) -> float | None:
    """``edge_blur_px`` for the corners of a ChArUco board that are neighbours on the board."""
    cols = target.squares_x - 1
    pos = {int(i): k for k, i in enumerate(ids)}
    pa, pb = [], []
    for i, k in pos.items():
        for j in (i + 1, i + cols):
            if j in pos and (j != i + 1 or (i % cols) != cols - 1):
                pa.append(corners[k])
                pb.append(corners[pos[j]])
    if not pa:
        return None
    return _blur_between(gray, np.array(pa), np.array(pb))


def _blur_between(gray, a, b) -> float:
    mids = (a + b) / 2
    d = b - a
    lengths = np.linalg.norm(d, axis=1)
    t = d / np.maximum(lengths, 1e-9)[:, None]
    normals = np.stack([-t[:, 1], t[:, 0]], axis=1)
    sig = _profile_sigma(np.asarray(gray, dtype=np.float32), mids, normals, lengths)
    return float(np.median(sig)) if sig.size else float("nan")


__all__ = [
    "edge_blur_px",
    "edge_blur_px_charuco",
]
