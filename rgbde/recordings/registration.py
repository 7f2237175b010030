"""Depth-to-colour registration: the depth map warped into the colour camera, with a z-buffer.

The RGB-D tracker needs depth aligned with the RGB image (``Sequence.depth``:
registered to the RGB camera). For every depth pixel with a measurement:

1. back-project its centre at the measured depth z, and its four corners
   (``u +- 0.5``, ``v +- 0.5``) at the mean depth of the pixels around each
   corner that lie on the same surface (within ``SURFACE_TOLERANCE`` of z), so
   neighbouring footprints share their corners and tile a continuous surface
   without cracks, while at a depth edge each side keeps its own depth;
2. move them into the colour camera: ``p_rgb = T_rgb_depth @ p_depth``;
3. project the corners with the colour camera's model (distortion included)
   and fill every colour pixel whose centre lies in their bounding box with the
   depth of the centre in the colour camera, ``z_rgb`` [m];
4. where several depth pixels land on one colour pixel the nearest wins (a
   z-buffer), so a foreground object hides the background behind it.

Colour pixels that no depth pixel reaches (outside the depth camera's view,
surfaces the depth camera cannot see, no measurement) stay 0 = missing.

Convention: pixel (0, 0) is the centre of the top-left pixel; depth is the z
coordinate in the camera frame [m] (``docs/conventions.md``).
"""

from __future__ import annotations

import functools

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import CameraModel, validate_pose

#: A footprint wider than this many colour pixels is clipped (only for surfaces
#: far nearer to the colour camera than to the depth camera; never on the Kinect).
MAX_FOOTPRINT_PX = 8
#: Neighbouring depth pixels whose depths differ by less than this fraction lie on one surface.
SURFACE_TOLERANCE = 0.03
#: Rays whose re-distortion misses their pixel by more than this [normalised units] are
#: recomputed with ``CameraModel.undistort_points``.
_RAY_TOLERANCE = 1e-12


class DepthRegistration:
    """Warp depth maps of one depth camera into one colour camera.

    The back-projection rays of the depth camera's pixel centres and corners
    are computed once (undistortion is the slow part); each call then costs a
    few vectorised passes over the valid pixels.

    Example:
        >>> import numpy as np
        >>> from rgbde.recordings.mkv import KinectRecording
        >>> rec = KinectRecording("tests/data/kinect/pyk4a_recording.mkv")
        >>> reg = DepthRegistration(rec.depth_camera, rec.rgb_camera, rec.T_rgb_depth)
        >>> depth_m = np.full((rec.depth_camera.height, rec.depth_camera.width), 1.0, np.float32)
        >>> depth_rgb = reg(depth_m)        # float32 [m] in the colour camera, 0 = missing
        >>> depth_rgb.shape, depth_rgb.dtype, bool(depth_rgb.max() > 0.9)
        ((720, 1280), dtype('float32'), True)

    Args:
        depth_camera: the depth camera (image size Wd x Hd).
        rgb_camera: the colour camera (output size W x H).
        T_rgb_depth: (4, 4) depth-camera points -> colour-camera points [m].
    """

    def __init__(self, depth_camera: CameraModel, rgb_camera: CameraModel, T_rgb_depth: np.ndarray):
        for name, cam in (("depth_camera", depth_camera), ("rgb_camera", rgb_camera)):
            if not isinstance(cam, CameraModel):
                raise InputError(name, f"must be a CameraModel, got {type(cam).__name__}")
        T = np.asarray(T_rgb_depth, dtype=np.float64)
        if T.shape != (4, 4):
            raise InputError("T_rgb_depth", f"must have shape (4, 4), got {T.shape}")
        self.T_rgb_depth = validate_pose(T, "T_rgb_depth").copy()
        self.depth_camera = depth_camera
        self.rgb_camera = rgb_camera
        w, h = depth_camera.width, depth_camera.height
        u, v = np.meshgrid(np.arange(w + 1, dtype=np.float64) - 0.5, np.arange(h + 1, dtype=np.float64) - 0.5)
        self._corner_rays = rays(depth_camera, np.stack([u, v], axis=-1))  # (Hd + 1, Wd + 1, 2)
        c = self._corner_rays  # a pixel centre's ray: the mean of its corners' (within 0.003 px on the Kinect)
        self._rays = 0.25 * (c[:-1, :-1] + c[:-1, 1:] + c[1:, :-1] + c[1:, 1:])  # (Hd, Wd, 2)
        self._xy_box = _view_box(rgb_camera)

    def _to_rgb(self, rays_xy: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Normalised rays (n, 2) at depths z (n,) in the depth camera -> points (n, 3) in the colour camera [m]."""
        R, t = self.T_rgb_depth[:3, :3], self.T_rgb_depth[:3, 3]
        x, y = rays_xy[:, 0] * z, rays_xy[:, 1] * z
        return np.stack([R[i, 0] * x + R[i, 1] * y + R[i, 2] * z + t[i] for i in range(3)], axis=-1)

    def __call__(self, depth_m: np.ndarray) -> np.ndarray:
        """Depth map (Hd, Wd) [m] of the depth camera -> (H, W) float32 [m] in the colour camera.

        The input is not modified; 0 (and NaN) mean "no measurement".
        """
        depth = np.asarray(depth_m)
        dc, rc = self.depth_camera, self.rgb_camera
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
        z_rgb = self._to_rgb(self._rays[valid], zv)[:, 2]
        # the depths around each corner: pixels (r - 1 .. r, c - 1 .. c) for corner (r, c)
        zp = np.pad(z, 1)
        around = (zp[:-1, :-1], zp[:-1, 1:], zp[1:, :-1], zp[1:, 1:])  # each (Hd + 1, Wd + 1)
        tol = SURFACE_TOLERANCE * z
        x0, x1, y0, y1 = self._xy_box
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
            corner = self._to_rgb(self._corner_rays[dr:dr + hd, dq:dq + wd][valid], zc)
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


def rays(camera: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """Undistorted normalised coordinates (..., 2) of pixels (..., 2), to machine precision.

    OpenCV's iterative undistortion does the bulk (fast); any ray whose
    re-distortion by ``camera.distort`` misses its pixel is recomputed with
    ``camera.undistort_points`` (Newton's method).
    """
    import cv2

    px = np.asarray(pixels, dtype=np.float64)
    flat = px.reshape(-1, 2)
    if camera.distortion == "none":
        return camera.undistort_points(px)
    # OpenCV's fixed-point iteration, stopped early: the few rays it leaves unconverged
    # (strong distortion at the image corners) are finished by Newton's method below.
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-15)
    xy = cv2.undistortPoints(flat.reshape(-1, 1, 2), camera.K, camera.opencv_distortion(), None, None,
                             criteria=criteria).reshape(-1, 2)
    target = np.stack([(flat[:, 0] - camera.cx) / camera.fx, (flat[:, 1] - camera.cy) / camera.fy], axis=-1)
    miss = np.abs(camera.distort(xy) - target).max(axis=1)
    bad = ~(miss <= _RAY_TOLERANCE)
    if bad.any():
        xy[bad] = camera.undistort_points(flat[bad])
    return xy.reshape(px.shape)


def _view_box(camera: CameraModel, margin_px: float = 2.0) -> tuple[float, float, float, float]:
    """Box of normalised coordinates (x0, x1, y0, y1) holding the rays of the image and a margin.

    Points outside it cannot land in the image; they are dropped before
    projection because a distortion polynomial fitted inside the field of
    view may map far-off rays back into it.
    """
    w, h = camera.width, camera.height
    us = np.linspace(-0.5 - margin_px, w - 0.5 + margin_px, 64)
    vs = np.linspace(-0.5 - margin_px, h - 0.5 + margin_px, 64)
    border = np.concatenate([np.stack([us, np.full_like(us, vs[0])], 1), np.stack([us, np.full_like(us, vs[-1])], 1),
                             np.stack([np.full_like(vs, us[0]), vs], 1), np.stack([np.full_like(vs, us[-1]), vs], 1)])
    xy = rays(camera, border)
    return float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()), float(xy[:, 1].max())


@functools.lru_cache(maxsize=4)
def _cached(depth_camera: CameraModel, rgb_camera: CameraModel, T_bytes: bytes) -> DepthRegistration:
    return DepthRegistration(depth_camera, rgb_camera, np.frombuffer(T_bytes, dtype=np.float64).reshape(4, 4))


def registration_for(depth_camera: CameraModel, rgb_camera: CameraModel,
                     T_rgb_depth: np.ndarray) -> DepthRegistration:
    """A ``DepthRegistration``, shared by calls with the same cameras and extrinsics (its set-up,
    the undistortion of every depth pixel, costs about as much as a few frames)."""
    T = np.ascontiguousarray(T_rgb_depth, dtype=np.float64)
    if T.shape != (4, 4):
        raise InputError("T_rgb_depth", f"must have shape (4, 4), got {T.shape}")
    return _cached(depth_camera, rgb_camera, T.tobytes())


def register_depth(depth_m: np.ndarray, depth_camera: CameraModel, rgb_camera: CameraModel,
                   T_rgb_depth: np.ndarray) -> np.ndarray:
    """One depth map (Hd, Wd) [m] warped into the colour camera: (H, W) float32 [m], 0 = missing."""
    return registration_for(depth_camera, rgb_camera, T_rgb_depth)(depth_m)


__all__ = ["DepthRegistration", "MAX_FOOTPRINT_PX", "register_depth", "registration_for"]
