"""A synthetic RGB-D-E rig with known truth, to check that calibration recovers it.

Everything here is generated from stated intrinsics, distortion, extrinsics,
board poses and a depth bias, with seeded noise, so a user (or a test) can
run the whole calibration and compare against the truth. The rig is the
default one (``rgbde.rig``: its cameras, the Kinect's depth camera and the
mounts) as built: plus ``AS_BUILT``, a named ``BuildError`` (intrinsic offsets,
lens distortion, a mount error of the DAVIS), so that calibration has
something other than the nominal numbers to find.

- ``make_synthetic_rig``: board observations in the depth, RGB and event
  cameras (corners with Gaussian pixel noise), the true board poses, and depth
  maps of the board with a distance-dependent bias (``DepthBias``);
- ``render_board_image``: a rendered, anti-aliased image of the board through a
  camera's distortion (optionally blurred, noisy, or cut off by the frame), for
  testing detection and the command line on files;
- ``make_sync_sequence``: RGB-D frames and DAVIS events of a target moving with
  bursts of speed, with a known pulse offset ``delta`` (paper section 3.3);
- ``board_events``: events of a board moving between two poses (for the
  paper's Fig. 3 check image).

Convention: the reference frame is the depth camera (``T_cam_depth`` maps
depth-camera points into camera ``cam``), lengths in metres, times in integer
microseconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from rgbde.calib.targets import Chessboard, Observation
from rgbde.errors import InputError
from rgbde.geometry import (
    CameraModel,
    compose,
    invert,
    make_pose,
    matrix_from_rotvec,
    rad_from_deg,
    transform_points,
)
from rgbde.geometry.conventions import US_PER_S
from rgbde.rig import (
    default_depth_camera,
    default_event_camera,
    default_event_mount,
    default_rgb_camera,
    default_T_rgb_depth,
)

REFERENCE = "depth"


# --------------------------------------------------------------------- truth


@dataclass(frozen=True)
class BuildError:
    """How a rig as built differs from the nominal default rig (``rgbde.rig``): what calibration must find.

    The nominal rig is pinhole cameras at their data-sheet intrinsics, mounted as drawn. A
    calibration test whose truth were those round numbers could pass by returning its start
    values, so the synthetic rig's truth (``default_cameras``, ``default_extrinsics``) is the
    nominal rig plus this error:

    - ``intrinsics_px``: per camera, offsets ``(dfx, dfy, dcx, dcy)`` [px] added to the nominal
      focal lengths and principal point (a camera not named has none);
    - ``distortion``: per camera, the lens model and coefficients ``(model, coeffs)`` of
      ``CameraModel`` (the nominal cameras have none; a camera not named stays pinhole);
    - ``event_mount_rotvec_deg``: (3,) [deg] added to the rotation vector of the DAVIS's nominal
      ``R_rgb_event`` (``rgbde.rig.default_event_mount``);
    - ``event_mount_offset_m``: (3,) [m] added to the DAVIS's nominal centre in the RGB frame.

    The depth-to-colour extrinsics are the Kinect's factory ones (``rgbde.rig.default_T_rgb_depth``),
    with no error.
    """

    intrinsics_px: dict
    distortion: dict
    event_mount_rotvec_deg: tuple = (0.0, 0.0, 0.0)
    event_mount_offset_m: tuple = (0.0, 0.0, 0.0)

    def camera(self, name: str, nominal: CameraModel) -> CameraModel:
        """Camera ``name`` as built: ``nominal`` with this error's intrinsic offsets and distortion."""
        dfx, dfy, dcx, dcy = self.intrinsics_px.get(name, (0.0, 0.0, 0.0, 0.0))
        model, coeffs = self.distortion.get(name, ("none", ()))
        return CameraModel(nominal.width, nominal.height, nominal.fx + dfx, nominal.fy + dfy, nominal.cx + dcx,
                           nominal.cy + dcy, model, coeffs)


#: The synthetic rig's build error: a DAVIS whose lens is about 1% longer than nominal and whose
#: sensor sits 1-2 px off centre, Kinect-like distortion of both Kinect cameras and strong barrel
#: distortion of the DAVIS's wide lens, the DAVIS mounted 0.3/0.4 deg askew and 5 mm forward.
AS_BUILT = BuildError(
    intrinsics_px={"rgb": (0.0, 0.0, 0.0, -0.1), "event": (2.4, 2.1, -1.2, 1.7)},
    distortion={"depth": ("5", (0.12, -0.21, 0.0004, -0.0006, 0.08)),
                "rgb": ("5", (0.095, -0.12, 0.0007, -0.0004, 0.05)),
                "event": ("k1k2", (-0.31, 0.11))},
    event_mount_rotvec_deg=(0.3, 0.0, 0.4),
    event_mount_offset_m=(0.0, 0.0, 0.005),
)

#: No build error: the synthetic rig is the nominal default rig (pinhole cameras, mounted as drawn).
NOMINAL = BuildError(intrinsics_px={}, distortion={})


def default_cameras(*, build_error: BuildError = AS_BUILT) -> dict:
    """Kinect depth (NFOV unbinned, 640x576), Kinect colour (720p) and DAVIS346 of the default rig
    (``rgbde.rig``) as built (``build_error``): ``{"depth", "rgb", "event"}`` -> ``CameraModel``."""
    nominal = {"depth": default_depth_camera(), "rgb": default_rgb_camera(), "event": default_event_camera()}
    return {name: build_error.camera(name, cam) for name, cam in nominal.items()}


def default_extrinsics(*, build_error: BuildError = AS_BUILT) -> dict:
    """``T_cam_depth`` for each camera of the default rig as built: the Kinect colour camera about
    32 mm beside the depth camera, tilted by 5 deg (``rgbde.rig.default_T_rgb_depth``), and the DAVIS
    6 cm beside and 4 cm above the colour camera, toed in by 2 deg (``rgbde.rig.default_event_mount``),
    with ``build_error``'s mount error."""
    T_rgb_depth = default_T_rgb_depth()
    centre_in_rgb, rotvec_rgb_event_deg = default_event_mount()
    rotvec_deg = rotvec_rgb_event_deg + np.asarray(build_error.event_mount_rotvec_deg)
    R_rgb_event = matrix_from_rotvec(rad_from_deg(rotvec_deg))
    T_rgb_event = make_pose(R_rgb_event, centre_in_rgb + np.asarray(build_error.event_mount_offset_m))
    T_event_depth = compose(invert(T_rgb_event), T_rgb_depth)
    return {"depth": np.eye(4), "rgb": T_rgb_depth, "event": T_event_depth}


@dataclass(frozen=True)
class DepthBias:
    """Depth error of the sensor: ``measured - true = c0 + c1 z + c2 z^2`` [m], plus
    Gaussian noise of ``noise_m``. The default grows with distance (4 mm at 0.5 m,
    8 mm at 1 m, 12.6 mm at 1.5 m): a mean of about 8.5 mm over boards at
    0.7-1.3 m, like the paper's Kinect Azure."""

    coeffs: tuple = (0.0010, 0.0055, 0.0015)
    noise_m: float = 0.0005

    def __call__(self, z_m: np.ndarray) -> np.ndarray:
        z = np.asarray(z_m, dtype=np.float64)
        c0, c1, c2 = self.coeffs
        return c0 + c1 * z + c2 * z * z


@dataclass(frozen=True)
class SyntheticRig:
    """Truth and noisy observations of a synthetic rig.

    ``observations[cam][view]``: noisy corners of view ``view`` (an int) in
    ``cam``; a camera that does not see all corners of a view has no entry for it.
    ``T_depth_board[view]`` (4, 4): the true board pose in the depth frame.
    """

    cameras: dict
    T_cam_depth: dict
    target: Chessboard
    T_depth_board: dict
    observations: dict
    noise_px: float
    depth_bias: DepthBias
    seed: int
    reference: str = REFERENCE

    def T_cam_board(self, cam: str, view) -> np.ndarray:
        return compose(self.T_cam_depth[cam], self.T_depth_board[view])

    def T(self, a: str, b: str) -> np.ndarray:
        """True ``T_a_b``."""
        return compose(self.T_cam_depth[a], invert(self.T_cam_depth[b]))

    def depth_map(self, view, *, seed: int | None = None) -> np.ndarray:
        """(H, W) float32 depth [m] of the depth camera for ``view``: the board plane
        (its squares and a one-square margin) with the bias and noise; 0 elsewhere."""
        cam = self.cameras[REFERENCE]
        z = plane_depth(cam, self.T_depth_board[view], _board_extent(self.target))
        rng = np.random.default_rng(self.seed * 7919 + hash(view) % 7919 if seed is None else seed)
        valid = z > 0
        out = np.zeros_like(z)
        out[valid] = z[valid] + self.depth_bias(z[valid]) + rng.normal(0.0, self.depth_bias.noise_m, valid.sum())
        return out.astype(np.float32)

    def render(self, cam: str, view, **kwargs) -> np.ndarray:
        """Rendered uint8 grey image of ``view`` in camera ``cam`` (see ``render_board_image``)."""
        return render_board_image(self.cameras[cam], self.T_cam_board(cam, view), self.target, **kwargs)


def paper_board() -> Chessboard:
    """The paper's target: 9 x 14 squares of 54 mm, so 13 x 8 inner corners."""
    return Chessboard(13, 8, 0.054)


def random_board_pose(rng: np.random.Generator, target: Chessboard, *, distance_m=(0.45, 1.0),
                      max_tilt_deg: float = 60.0, max_offset: float = 0.25) -> np.ndarray:
    """``T_cam_board`` of a board facing the camera: its centre at a random distance
    and off-axis direction (|x/z|, |y/z| < ``max_offset``), tilted up to ``max_tilt_deg``
    about its x and y axes and turned up to 20 deg in plane."""
    z = rng.uniform(*distance_m)
    centre = np.array([rng.uniform(-max_offset, max_offset) * z, rng.uniform(-max_offset, max_offset) * z, z])
    tilt = rad_from_deg(np.array([rng.uniform(-max_tilt_deg, max_tilt_deg), rng.uniform(-max_tilt_deg, max_tilt_deg),
                                  rng.uniform(-20.0, 20.0)]))
    R = matrix_from_rotvec(tilt)
    board_centre = np.array([(target.cols - 1) * target.square_m / 2, (target.rows - 1) * target.square_m / 2, 0.0])
    return make_pose(R, centre - R @ board_centre)


def _inside(cam: CameraModel, px: np.ndarray, margin: float) -> bool:
    return bool(np.all(np.isfinite(px)) and np.all(px[:, 0] >= margin) and np.all(px[:, 1] >= margin)
                and np.all(px[:, 0] <= cam.width - 1 - margin) and np.all(px[:, 1] <= cam.height - 1 - margin))


def make_synthetic_rig(*, n_views: int = 40, noise_px: float = 0.1, seed: int = 0, cameras: dict | None = None,
                       T_cam_depth: dict | None = None, target: Chessboard | None = None,
                       distance_m=(0.45, 1.0), max_tilt_deg: float = 60.0, margin_px: float = 8.0,
                       depth_bias: DepthBias = DepthBias(), require_all: bool = False) -> SyntheticRig:
    """Generate ``n_views`` board views of a rig (default: Kinect depth + RGB + DAVIS346).

    Each view's board pose is drawn in the depth frame (``random_board_pose``);
    a view is kept when every corner lies inside the depth camera's image and
    at least one other camera's (with ``require_all``: every camera's); a camera
    gets the view when all corners are inside its image. Corners get Gaussian
    noise of ``noise_px`` per axis. The defaults (40 views, tilts up to 60 deg,
    0.45-1 m) are a capture that pins the DAVIS346's principal point to about
    0.1%; fewer, flatter or farther views calibrate it less well.
    """
    cameras = default_cameras() if cameras is None else dict(cameras)
    T_cam_depth = default_extrinsics() if T_cam_depth is None else dict(T_cam_depth)
    target = paper_board() if target is None else target
    if REFERENCE not in cameras:
        raise InputError("cameras", f"the synthetic rig needs a {REFERENCE!r} camera (its reference)")
    rng = np.random.default_rng(seed)
    obj = target.object_points()
    observations = {c: {} for c in cameras}
    poses = {}
    tries = 0
    while len(poses) < n_views:
        tries += 1
        if tries > 200 * n_views:
            raise InputError("n_views", f"could not place {n_views} board views inside the cameras' images")
        T_db = random_board_pose(rng, target, distance_m=distance_m, max_tilt_deg=max_tilt_deg)
        seen = {}
        for c, cam in cameras.items():
            px = cam.project(transform_points(compose(T_cam_depth[c], T_db), obj))
            if _inside(cam, px, margin_px):
                seen[c] = px
        if REFERENCE not in seen or (require_all and len(seen) < len(cameras)) or len(seen) < min(2, len(cameras)):
            continue
        v = len(poses)
        poses[v] = T_db
        for c, px in seen.items():
            noisy = px + rng.normal(0.0, noise_px, px.shape)
            observations[c][v] = Observation(f"{c}/view{v:03d}", cameras[c].size, obj, noisy, np.arange(len(obj)))
    return SyntheticRig(cameras, T_cam_depth, target, poses, observations, float(noise_px), depth_bias, int(seed))


# ----------------------------------------------------------------- rendering


def _board_extent(target: Chessboard) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) [m] of the board's printed area: its squares plus a one-square margin."""
    s = target.square_m
    return (-2 * s, -2 * s, (target.cols + 1) * s, (target.rows + 1) * s)


@lru_cache(maxsize=8)
def _rays_cached(key):
    import cv2

    width, height, fx, fy, cx, cy, dist = key
    cam = CameraModel(width, height, fx, fy, cx, cy, *dist)
    px = cam.pixel_grid().reshape(-1, 2)
    if cam.distortion == "none":
        xy = (px - [cx, cy]) / [fx, fy]
    else:
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-12)
        xy = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.opencv_distortion(), R=np.eye(3), P=np.eye(3),
                                 criteria=crit).reshape(-1, 2)
        back = cam.project(np.concatenate([xy, np.ones((len(xy), 1))], axis=1))
        xy[np.linalg.norm(back - px, axis=1) > 1e-3] = np.nan  # outside the model's valid field
    xy.setflags(write=False)
    return xy


def camera_rays(cam: CameraModel) -> np.ndarray:
    """(H * W, 2) undistorted normalised coordinates of every pixel centre (NaN where
    the distortion model cannot be inverted)."""
    key = (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, (cam.distortion, tuple(cam.coeffs)))
    return _rays_cached(key)


def _board_coords(cam: CameraModel, T_cam_board: np.ndarray):
    """Board-plane coordinates (H, W, 2) [m] hit by each pixel's ray, and depth z (H, W) [m]."""
    xy = camera_rays(cam)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    R, t = T_cam_board[:3, :3], T_cam_board[:3, 3]
    n = R[:, 2]  # board normal in the camera frame
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (n @ t) / (rays @ n)  # ray parameter = z since rays have z = 1
    p_cam = rays * lam[:, None]
    p_board = (p_cam - t) @ R  # R^T (p - t)
    lam = np.where(lam > 0, lam, np.nan)
    return p_board[:, :2].reshape(cam.height, cam.width, 2), lam.reshape(cam.height, cam.width)


def plane_depth(cam: CameraModel, T_cam_board: np.ndarray, extent) -> np.ndarray:
    """(H, W) float64 depth z [m] of the board plane within ``extent`` (x0, y0, x1, y1), 0 elsewhere."""
    uv, z = _board_coords(cam, T_cam_board)
    x0, y0, x1, y1 = extent
    inside = (uv[..., 0] >= x0) & (uv[..., 0] <= x1) & (uv[..., 1] >= y0) & (uv[..., 1] <= y1) & np.isfinite(z)
    return np.where(inside, z, 0.0)


def render_board_image(cam: CameraModel, T_cam_board: np.ndarray, target: Chessboard, *, black: float = 25.0,
                       white: float = 225.0, background: float = 110.0, blur_px: float = 0.0, noise: float = 0.0,
                       seed: int = 0) -> np.ndarray:
    """(H, W) uint8 image of a chessboard (with a one-square white margin) seen by ``cam``.

    Each pixel's ray (through the distortion) meets the board plane; the checker
    is anti-aliased by a box filter of the pixel's footprint. ``blur_px``: extra
    Gaussian blur (sigma, px); ``noise``: Gaussian grey-level noise.
    """
    import cv2

    uv, z = _board_coords(cam, T_cam_board)
    s = target.square_m
    # pixel footprint on the board, from neighbouring pixels
    du = np.gradient(uv, axis=1)
    dv = np.gradient(uv, axis=0)
    wx = 0.5 * (np.abs(du[..., 0]) + np.abs(dv[..., 0])) + 1e-12
    wy = 0.5 * (np.abs(du[..., 1]) + np.abs(dv[..., 1])) + 1e-12
    x, y = uv[..., 0], uv[..., 1]
    # inner corner (i, j) is at (i s, j s): squares are [i s, (i+1) s) for i = -1 .. cols - 1
    def ramp(coord, w):
        # +1/-1 alternating by square, linear across one footprint at each edge
        f = coord / s
        d = (f - np.floor(f + 0.5)) * s  # signed distance to the nearest edge [m]
        sign = np.where(np.floor(f) % 2 == 0, 1.0, -1.0)
        near = np.clip(np.abs(d) / w, 0.0, 1.0)
        # on the near side of an edge the value fades to 0 at the edge
        return sign * near

    checker = ramp(x, wx) * ramp(y, wy)  # in [-1, 1]: +1 white, -1 black
    x0, y0, x1, y1 = -s, -s, target.cols * s, target.rows * s  # squares area
    inside_sq = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    value = np.where(inside_sq, 0.5 * (white + black) + 0.5 * (white - black) * checker, white)
    ex0, ey0, ex1, ey1 = _board_extent(target)
    # soft board border against the background
    cover = (np.clip((x - ex0) / wx + 0.5, 0, 1) * np.clip((ex1 - x) / wx + 0.5, 0, 1)
             * np.clip((y - ey0) / wy + 0.5, 0, 1) * np.clip((ey1 - y) / wy + 0.5, 0, 1))
    cover = np.where(np.isfinite(z) & np.isfinite(cover), cover, 0.0)
    value = np.where(np.isfinite(value), value, background)
    img = cover * value + (1 - cover) * background
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise > 0:
        img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------- sync


@dataclass(frozen=True)
class SyntheticSync:
    """RGB-D frames and DAVIS events with a known pulse offset.

    The Kinect (master) emits sync pulses every ``1/fps`` s from t = 0; its first
    frame comes at pulse ``delta`` (``frame_t_us[0] = delta / fps`` plus a few ms),
    so frame i pairs with event window ``i + delta``. ``window_start_us[k]`` is
    pulse k on the DAVIS clock (the DAVIS started on pulse 0).
    """

    frames: np.ndarray  # (N, H, W) uint8
    frame_t_us: np.ndarray  # (N,) int64, Kinect clock
    events: np.ndarray  # EVENT_DTYPE, DAVIS clock
    window_start_us: np.ndarray  # (K,) int64
    fps: float
    delta: int
    speed_px: np.ndarray = field(repr=False, default=None)  # (K,) target speed per pulse interval


def make_sync_sequence(*, n_frames: int = 90, fps: float = 30.0, delta: int = 7, seed: int = 0,
                       size: tuple[int, int] = (64, 48), events_per_px: float = 6.0,
                       noise_events: int = 20, first_frame_lag_us: int = 4000) -> SyntheticSync:
    """A bright square moving in bursts, seen by both sensors; see ``SyntheticSync``."""
    from rgbde.events import make_events

    rng = np.random.default_rng(seed)
    w, h = size
    k_total = n_frames + delta + 2
    period_us = US_PER_S / fps
    # bursts of random length and speed (1-4 px per interval) after random pauses:
    # no period, so only the true offset lines the two streams up
    speed = np.zeros(k_total)
    k = int(rng.integers(0, 4))
    while k < k_total:
        n = int(rng.integers(1, 7))
        speed[k:k + n] = rng.uniform(1.0, 4.0, size=len(speed[k:k + n]))
        k += n + int(rng.geometric(0.15))
    pos = np.concatenate([[0.0], np.cumsum(speed)])  # position at each pulse
    span = w - 16
    xpos = 4 + np.abs((pos % (2 * span)) - span)  # bounce between the borders
    frames = np.full((n_frames, h, w), 40, np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    for i in range(n_frames):
        x0 = xpos[i + delta]
        frames[i] = np.where((xx >= x0) & (xx < x0 + 12) & (yy >= h // 3) & (yy < h // 3 + 12), 220, 40)
    frame_t_us = np.rint((np.arange(n_frames) + delta) * period_us).astype(np.int64) + int(first_frame_lag_us)
    window_start_us = np.rint(np.arange(k_total) * period_us).astype(np.int64)
    xs, ys, ts, ps = [], [], [], []
    for k in range(k_total - 1):
        n_ev = int(rng.poisson(events_per_px * abs(xpos[k + 1] - xpos[k]) * 2 * 12 / 4)) + int(rng.poisson(noise_events))
        if n_ev == 0:
            continue
        xs.append(rng.integers(0, w, n_ev))
        ys.append(rng.integers(0, h, n_ev))
        ts.append(rng.integers(window_start_us[k], window_start_us[k + 1], n_ev))
        ps.append(rng.choice([-1, 1], n_ev))
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    events = make_events(np.concatenate(xs)[order], np.concatenate(ys)[order], t[order], np.concatenate(ps)[order])
    return SyntheticSync(frames, frame_t_us, events, window_start_us, float(fps), int(delta), speed)


# -------------------------------------------------------------------- events


def board_events(cam: CameraModel, T_cam_board_0: np.ndarray, T_cam_board_1: np.ndarray, target: Chessboard, *,
                 t0_us: int = 0, t1_us: int = 33_000, steps: int = 8, threshold: float = 0.2) -> np.ndarray:
    """Events (EVENT_DTYPE) of the board moving from pose 0 to pose 1 (linear in
    translation and rotation vector), by per-pixel log-intensity crossings of
    ``threshold`` over ``steps`` rendered frames (ESIM-like)."""
    from rgbde.events import make_events
    from rgbde.geometry import rotvec_from_matrix

    r0, r1 = rotvec_from_matrix(T_cam_board_0[:3, :3]), rotvec_from_matrix(T_cam_board_1[:3, :3])
    p0, p1 = T_cam_board_0[:3, 3], T_cam_board_1[:3, 3]
    ref = np.log(render_board_image(cam, T_cam_board_0, target).astype(np.float64) + 1.0)
    xs, ys, ts, ps = [], [], [], []
    for k in range(1, steps + 1):
        a = k / steps
        T = make_pose(matrix_from_rotvec((1 - a) * r0 + a * r1), (1 - a) * p0 + a * p1)
        cur = np.log(render_board_image(cam, T, target).astype(np.float64) + 1.0)
        diff = cur - ref
        n = np.floor(np.abs(diff) / threshold).astype(int)
        yy, xx = np.nonzero(n > 0)
        if yy.size:
            reps = n[yy, xx]
            xs.append(np.repeat(xx, reps))
            ys.append(np.repeat(yy, reps))
            ts.append(np.full(reps.sum(), int(t0_us + a * (t1_us - t0_us))))
            ps.append(np.repeat(np.sign(diff[yy, xx]), reps))
            ref[yy, xx] += np.sign(diff[yy, xx]) * reps * threshold
    if not xs:
        return make_events(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    return make_events(np.concatenate(xs), np.concatenate(ys), np.concatenate(ts), np.concatenate(ps))


__all__ = [
    "AS_BUILT",
    "BuildError",
    "DepthBias",
    "NOMINAL",
    "SyntheticRig",
    "SyntheticSync",
    "board_events",
    "camera_rays",
    "default_cameras",
    "default_extrinsics",
    "make_sync_sequence",
    "make_synthetic_rig",
    "paper_board",
    "plane_depth",
    "random_board_pose",
    "render_board_image",
]
