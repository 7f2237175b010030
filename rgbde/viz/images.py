"""Image helpers for people: colour-mapped depth, PNG writing (atomic)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.io.atomic import atomic_write_path


def depth_to_colour(depth_m: np.ndarray, *, near_m: float | None = None, far_m: float | None = None,
                    cmap: str = "turbo") -> np.ndarray:
    """Depth (H, W) [m], 0 = missing -> (H, W, 3) uint8 colour map; missing pixels black."""
    import matplotlib

    depth = np.asarray(depth_m, dtype=np.float64)
    valid = depth > 0
    if not valid.any():
        return np.zeros(depth.shape + (3,), np.uint8)
    lo = float(depth[valid].min()) if near_m is None else near_m
    hi = float(depth[valid].max()) if far_m is None else far_m
    scaled = np.clip((depth - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    rgb = (matplotlib.colormaps[cmap](scaled)[..., :3] * 255).astype(np.uint8)
    rgb[~valid] = 0
    return rgb


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an RGB (H, W, 3) or grey (H, W) uint8 image to PNG, atomically."""
    import cv2

    path = Path(path)
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise InputError(path, f"expected a uint8 (H, W) or (H, W, 3) image, got {img.dtype} {img.shape}")
    if img.ndim == 3:
        img = img[..., ::-1]  # OpenCV writes BGR
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:
        raise InputError(path, "PNG encoding failed")
    with atomic_write_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())
