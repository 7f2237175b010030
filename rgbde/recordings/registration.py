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

The steps run in a numba kernel (``_register``) that does the arithmetic of the
first, vectorised implementation term for term and gives its result to the bit
(``tests/registration_reference.py`` keeps that one as the reference; speed and
the comparison with the Azure Kinect SDK's ``transformed_depth`` in docs/live.md).

Convention: pixel (0, 0) is the centre of the top-left pixel; depth is the z
coordinate in the camera frame [m] (``docs/conventions.md``).
"""

from __future__ import annotations

import functools
import threading

import numpy as np
from numba import njit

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
    are computed once (undistortion is the slow part); each call then runs a
    compiled kernel (numba) over the depth pixels, fast enough for live use on one
    core (``scripts/bench_registration.py``; numbers in docs/live.md).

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
        self._corner_rays_x = np.ascontiguousarray(self._corner_rays[..., 0])  # each (Hd + 1, Wd + 1), for the kernel
        self._corner_rays_y = np.ascontiguousarray(self._corner_rays[..., 1])
        c = self._corner_rays  # a pixel centre's ray: the mean of its corners' (within 0.003 px on the Kinect)
        self._rays = 0.25 * (c[:-1, :-1] + c[:-1, 1:] + c[1:, :-1] + c[1:, 1:])  # (Hd, Wd, 2)
        self._xy_box = np.array(_view_box(rgb_camera))
        dist = rgb_camera.opencv_distortion()
        self._projection = np.concatenate([[rgb_camera.fx, rgb_camera.fy, rgb_camera.cx, rgb_camera.cy],
                                           np.pad(dist, (0, 8 - dist.size))])
        self._scratch = threading.local()  # the kernel's work arrays, one set per calling thread
        self(np.zeros((h, w), np.float32))  # compiles the kernel (or loads numba's cache) now, not on a live frame

    def __call__(self, depth_m: np.ndarray) -> np.ndarray:
        """Depth map (Hd, Wd) [m] of the depth camera -> (H, W) float32 [m] in the colour camera.

        The input is not modified; 0 (and NaN, inf) mean "no measurement".
        """
        depth = np.asarray(depth_m)
        dc, rc = self.depth_camera, self.rgb_camera
        if depth.shape != (dc.height, dc.width):
            raise InputError("depth", f"expected shape ({dc.height}, {dc.width}) of the depth camera, "
                                      f"got {depth.shape}")
        if depth.dtype not in (np.float32, np.float64):
            depth = depth.astype(np.float64)
        work = getattr(self._scratch, "arrays", None)
        if work is None:  # reused between calls: fresh arrays of this size cost page faults on every call
            hd, wd = dc.height, dc.width
            work = self._scratch.arrays = (np.zeros((hd + 2, wd + 2)), np.empty((hd + 1, wd + 1)),
                                           np.empty((hd + 1, wd + 1)), np.empty((hd + 1, wd + 1)))
        out = np.zeros((rc.height, rc.width), dtype=np.float32)
        _register(np.ascontiguousarray(depth), self._rays, self._corner_rays_x, self._corner_rays_y,
                  self.T_rgb_depth, self._projection, rc.distortion != "none", self._xy_box, SURFACE_TOLERANCE,
                  MAX_FOOTPRINT_PX, out, *work)
        return out


@njit(cache=True, nogil=True, error_model="numpy")
def _register(depth, rays_xy, corner_rays_x, corner_rays_y, T_rgb_depth, camera, distorted, view_box,
              surface_tolerance, max_footprint, out, zp, zc, u, v):  # pragma: no cover - numba
    """The splat of ``DepthRegistration.__call__`` (its steps 1-4) into ``out`` (H, W) float32, zeros.

    A corner whose measured pixels all lie on one surface has the same depth for each of them,
    so the same projection: such corners are projected once, in loops without branches that
    run as vector code (passes 1 and 2); at depth edges each pixel projects its own (pass 3).
    ``corner_rays_x``/``_y`` (Hd + 1, Wd + 1): the corners' normalised rays;
    ``camera`` = (fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6) of the colour camera;
    ``view_box`` = (x0, x1, y0, y1) from ``_view_box``. Work arrays, overwritten: ``zp`` (Hd + 2, Wd + 2),
    zeros on its border; ``zc``, ``u``, ``v`` (Hd + 1, Wd + 1).
    """
    hd, wd = depth.shape
    h, w = out.shape
    # scalars, not array reads: numba cannot tell that these arrays do not alias the outputs,
    # which would keep their reads inside the loops and the loops scalar
    M = T_rgb_depth
    T = (M[0, 0], M[0, 1], M[0, 2], M[0, 3], M[1, 0], M[1, 1], M[1, 2], M[1, 3], M[2, 0], M[2, 1], M[2, 2], M[2, 3])
    projection = (camera[0], camera[1], camera[2], camera[3], camera[4], camera[5], camera[6], camera[7], camera[8],
                  camera[9], camera[10], camera[11])
    box = (view_box[0], view_box[1], view_box[2], view_box[3])
    # zp: the measurements [m] with a border of zeros: pixel (r, c) at (r + 1, c + 1)
    for r in range(hd):
        for c in range(wd):
            zp[r + 1, c + 1] = _measured(depth[r, c])
    # pass 1: the depth of every corner (cr, cc) whose pixels (cr - 1 .. cr, cc - 1 .. cc) lie on one surface
    # zc [m]; NaN: no measurement, or a depth edge
    for cr in range(hd + 1):
        for cc in range(wd + 1):
            a, b, c, d = zp[cr, cc], zp[cr, cc + 1], zp[cr + 1, cc], zp[cr + 1, cc + 1]
            total = a + b + c + d  # the absent ones add 0.0: the sum of the measured in this order
            count = (a > 0.0) + (b > 0.0) + (c > 0.0) + (d > 0.0)
            hi = max(max(a, b), max(c, d))
            lo = min(min(a if a > 0.0 else np.inf, b if b > 0.0 else np.inf),
                     min(c if c > 0.0 else np.inf, d if d > 0.0 else np.inf))
            # each pixel's surface holds all the others iff the nearest's holds the farthest (rounding is monotonic)
            zc[cr, cc] = total / count if hi - lo <= surface_tolerance * lo else np.nan  # count 0: lo = inf
    # pass 2: their colour pixels (u, v)
    for cr in range(hd + 1):
        for cc in range(wd + 1):
            u[cr, cc], v[cr, cc] = _colour_pixel(corner_rays_x[cr, cc], corner_rays_y[cr, cc], zc[cr, cc], T,
                                                 projection, distorted, box)
    # pass 3: every measured pixel's footprint
    for r in range(hd):
        for c in range(wd):
            z = zp[r + 1, c + 1]
            if z == 0.0:
                continue
            x, y = rays_xy[r, c, 0] * z, rays_xy[r, c, 1] * z
            z_rgb = T[8] * x + T[9] * y + T[10] * z + T[11]
            if not z_rgb > 0.0:
                continue
            tol = surface_tolerance * z
            u_lo, u_hi, v_lo, v_hi = np.inf, -np.inf, np.inf, -np.inf
            for cr in range(r, r + 2):
                for cc in range(c, c + 2):
                    if zc[cr, cc] == zc[cr, cc]:
                        uc, vc = u[cr, cc], v[cr, cc]
                    else:  # a depth edge: the mean depth of the corner's pixels on this pixel's surface
                        total, count = 0.0, 0
                        for ar in range(cr, cr + 2):
                            for ac in range(cc, cc + 2):
                                cand = zp[ar, ac]
                                if cand > 0.0 and abs(cand - z) <= tol:
                                    total += cand
                                    count += 1
                        uc, vc = _colour_pixel(corner_rays_x[cr, cc], corner_rays_y[cr, cc], total / count, T,
                                               projection, distorted, box)
                    if uc == uc:  # in the colour camera's view
                        u_lo, u_hi, v_lo, v_hi = min(u_lo, uc), max(u_hi, uc), min(v_lo, vc), max(v_hi, vc)
            if u_lo == np.inf:  # no corner in view
                continue
            # the colour pixels whose centre lies in the corners' box, at most max_footprint wide and high
            c0, r0 = max(int(np.ceil(u_lo)), 0), max(int(np.ceil(v_lo)), 0)
            c1 = min(int(np.floor(u_hi)), w - 1, c0 + max_footprint - 1)
            r1 = min(int(np.floor(v_hi)), h - 1, r0 + max_footprint - 1)
            zf = np.float32(z_rgb)
            for row in range(r0, r1 + 1):
                for col in range(c0, c1 + 1):
                    held = out[row, col]
                    if held == 0.0 or zf < held:  # the z-buffer: the nearest wins
                        out[row, col] = zf


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _colour_pixel(ray_x, ray_y, z, T, projection, distorted, box):  # pragma: no cover - numba
    """A depth-camera ray at depth z [m] -> its colour pixel (u, v); NaN behind the colour camera or
    outside its view box (where a lens polynomial may fold back). Without branches, for vector code.

    The arithmetic of the vectorised version term for term (``T @ p``, then ``CameraModel.project``
    with ``CameraModel.distort``'s formula), so the result is the same to the bit.
    """
    x, y = ray_x * z, ray_y * z
    px = T[0] * x + T[1] * y + T[2] * z + T[3]
    py = T[4] * x + T[5] * y + T[6] * z + T[7]
    pz = T[8] * x + T[9] * y + T[10] * z + T[11]
    xn, yn = px / pz, py / pz
    r2 = xn * xn + yn * yn
    k1, k2, p1, p2 = projection[4], projection[5], projection[6], projection[7]
    k3, k4, k5, k6 = projection[8], projection[9], projection[10], projection[11]
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn) if distorted else xn
    yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn if distorted else yn
    inside = (pz > 0.0) & (box[0] <= xn) & (xn <= box[1]) & (box[2] <= yn) & (yn <= box[3])
    return (projection[0] * xd + projection[2] if inside else np.nan,
            projection[1] * yd + projection[3] if inside else np.nan)


@njit(cache=True, nogil=True, inline="always")
def _measured(d):  # pragma: no cover - numba
    """A depth [m] as float64, 0.0 when not a measurement (0, negative, NaN, inf)."""
    return np.float64(d) if (d > 0 and d < np.inf) else 0.0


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
