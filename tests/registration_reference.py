"""The first implementation of ``DepthRegistration.__call__`` (vectorised numpy, about 0.5 s a frame),
kept as the reference the fast kernel is checked against (tests/test_recordings_registration.py) and
timed beside it (scripts/bench_registration.py). It uses the registration's ray tables and view box.
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError
from rgbde.recordings.registration import MAX_FOOTPRINT_PX, SURFACE_TOLERANCE, DepthRegistration


def _to_rgb(reg: DepthRegistration, rays_xy: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Normalised rays (n, 2) at depths z (n,) in the depth camera -> points (n, 3) in the colour camera [m]."""
    R, t = reg.T_rgb_depth[:3, :3], reg.T_rgb_depth[:3, 3]
    x, y = rays_xy[:, 0] * z, rays_xy[:, 1] * z
    return np.stack([R[i, 0] * x + R[i, 1] * y + R[i, 2] * z + t[i] for i in range(3)], axis=-1)


def register_depth_reference(reg: DepthRegistration, depth_m: np.ndarray) -> np.ndarray:
    """Depth map (Hd, Wd) [m] of the depth camera -> (H, W) float32 [m] in the colour camera, as
    ``reg(depth_m)`` computed it before the kernel (same footprints, z-buffer by ``np.minimum.at``)."""
    depth = np.asarray(depth_m)
    dc, rc = reg.depth_camera, reg.rgb_camera
    if depth.shape != (dc.height, dc.width):
        raise InputError("depth", f"expected shape ({dc.height}, {dc.width}) of the depth camera, "
                                  f"got {depth.shape}")
    z = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float64)  # (Hd, Wd), 0 = none
    valid = z > 0
    out = np.full(rc.height * rc.width, np.inf)
    if not valid.any():
        return np.zeros((rc.height, rc.width), dtype=np.float32)
    hd, wd = z.shape
    zv = z[valid]
    z_rgb = _to_rgb(reg, reg._rays[valid], zv)[:, 2]
    # the depths around each corner: pixels (r - 1 .. r, c - 1 .. c) for corner (r, c)
    zp = np.pad(z, 1)
    around = (zp[:-1, :-1], zp[:-1, 1:], zp[1:, :-1], zp[1:, 1:])  # each (Hd + 1, Wd + 1)
    tol = SURFACE_TOLERANCE * z
    x0, x1, y0, y1 = reg._xy_box
    u_lo = np.full(zv.size, np.inf)
    v_lo = np.full(zv.size, np.inf)
    u_hi = np.full(zv.size, -np.inf)
    v_hi = np.full(zv.size, -np.inf)
    for dr, dq in ((0, 0), (0, 1), (1, 0), (1, 1)):
        total = np.zeros_like(z)
        count = np.zeros_like(z)
        for a in around:  # mean depth of the corner's pixels on this pixel's surface (itself included)
            cand = a[dr:dr + hd, dq:dq + wd]
            same = (cand > 0) & (np.abs(cand - z) <= tol)
            total += np.where(same, cand, 0.0)
            count += same
        zc = total[valid] / count[valid]
        corner = _to_rgb(reg, reg._corner_rays[dr:dr + hd, dq:dq + wd][valid], zc)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn, yn = corner[:, 0] / corner[:, 2], corner[:, 1] / corner[:, 2]
        inside = (corner[:, 2] > 0) & (xn >= x0) & (xn <= x1) & (yn >= y0) & (yn <= y1)
        px = rc.project(corner)  # NaN behind the camera
        px[~inside] = np.nan  # outside the colour view, where a lens polynomial may fold back
        u_lo, u_hi = np.fmin(u_lo, px[:, 0]), np.fmax(u_hi, px[:, 0])
        v_lo, v_hi = np.fmin(v_lo, px[:, 1]), np.fmax(v_hi, px[:, 1])
    ok = (z_rgb > 0) & np.isfinite(u_lo) & np.isfinite(u_hi) & np.isfinite(v_lo) & np.isfinite(v_hi)
    # colour pixels whose centre lies in [lo, hi]
    c0 = np.ceil(u_lo[ok]).astype(np.int64)
    c1 = np.floor(u_hi[ok]).astype(np.int64)
    r0 = np.ceil(v_lo[ok]).astype(np.int64)
    r1 = np.floor(v_hi[ok]).astype(np.int64)
    zk = z_rgb[ok]
    c0, r0 = np.maximum(c0, 0), np.maximum(r0, 0)
    c1, r1 = np.minimum(c1, rc.width - 1), np.minimum(r1, rc.height - 1)
    keep = (c1 >= c0) & (r1 >= r0)
    c0, c1, r0, r1, zk = c0[keep], c1[keep], r0[keep], r1[keep], zk[keep]
    if zk.size == 0:
        return np.zeros((rc.height, rc.width), dtype=np.float32)
    span_c = min(int((c1 - c0).max()) + 1, MAX_FOOTPRINT_PX)
    span_r = min(int((r1 - r0).max()) + 1, MAX_FOOTPRINT_PX)
    for dr in range(span_r):
        for dq in range(span_c):
            m = (r0 + dr <= r1) & (c0 + dq <= c1)
            if m.any():
                np.minimum.at(out, (r0[m] + dr) * rc.width + (c0[m] + dq), zk[m])
    out[~np.isfinite(out)] = 0.0
    return out.reshape(rc.height, rc.width).astype(np.float32)
