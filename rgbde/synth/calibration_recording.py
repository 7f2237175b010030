"""A calibration recording with known truth: a chessboard or circle grid shown to the RGB-D-E rig, events, frames, IMUs.

``simulate_calibration(out, config)`` writes into the folder ``out``:

- ``events.aedat4`` (dv-processing's writer, DAVIS346 layout): the events of the
  board views, one APS frame per view, and the DAVIS IMU (accelerometer [g],
  gyroscope [deg/s], DV's units), all on the **DAVIS clock**;
- ``kinect.mkv``: a Kinect-like Matroska file with a COLOR track (MJPEG, one frame
  per view) and an IMU track (k4arecorder's 40-byte samples: m/s^2, rad/s, ns) on
  the **Kinect device clock**, and the simulated Kinect's factory calibration
  attached as ``calibration.json`` (its colour camera in 720p, of which the COLOR
  track is the image scaled by ``rgb_scale``, its depth camera in NFOV unbinned
  and ``T_rgb_depth``, as in the truth; ideal IMUs mounted as the depth camera);
- ``rgb/view000.png``, ``ir/view000.png``, ``aps/view000.png``: the colour (grey),
  Kinect IR and APS images of every view (rendered with the board lit), numbered by
  view so ``calibrate rig`` pairs them;
- ``truth.json``: cameras (``event_camera: {fx, fy, cx, cy, width, height, model,
  dist}``, ``rgb_camera``, ``depth_camera``), ``T_event_rgb`` and ``T_event_depth``,
  the board (``board.type``: ``chessboard``, ``circles`` or ``acircles``, also as
  ``target``), every view's ``T_event_board`` with its time span on the DAVIS clock,
  and the clock truth ``offset_us``, ``drift_ppm``, ``ref_kinect_us``.

Patterns. ``blinking``: the board is shown on a screen that is still during a view
and switches between the board and dark ``blinks`` times at ``blink_hz`` (each
switch a 2 ms ramp, as an LCD's response); between views the screen is moved in the
dark (the simulator restarts from the new view: those events are not modelled).
``moving``: a printed board is swept by hand through each view's pose: a smooth
(raised-cosine) translation of ``sweep_m`` and a turn of ``sweep_deg`` over
``sweep_ms``, rendered every ``render_step_us``; the board is held still between
sweeps (no events).

Targets (``target``): OpenCV's chessboard (``cols x rows`` inner corners, one white
square's margin), or a circle grid (``circles``, ``acircles``: black circles of
``CircleGrid.radius_m`` on white, one nearest-centre distance of margin).

Images come from the project's renderer (``rgbde.render.Renderer``): the board is a
textured rectangle (``rgbde.synth.distractor.rectangle_mesh``) rendered through a
pinhole camera at ``supersample`` times the resolution that covers the lens's
field, then remapped through the camera's distortion and box-filtered to the
sensor's pixels. Events come from ``rgbde.events.EventSimulator`` with a random
initial reference per pixel and DAVIS white noise.

Clocks (``docs/calibration.md``, IMU sync): the Kinect device clock is the
reference; the DAVIS clock reads

    t_davis_us = t_kinect_us + offset_us + drift_ppm * 1e-6 * (t_kinect_us - ref_kinect_us)

The rig is still during the board views and waved by hand for ``imu_seconds``
afterwards (angular velocity: band-limited noise, 0.5-8 Hz, about 2 rad/s RMS),
so the IMUs cover the whole recording. The DAVIS IMU frame is rotated against the
Kinect's (``R_davis_kinect`` in the truth); the two gyroscopes measure the same
angular speed.

Lengths in metres, times in integer microseconds unless a name says otherwise.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from rgbde.calib.synthetic import camera_rays, default_cameras, default_extrinsics, random_board_pose
from rgbde.calib.targets import TARGET_KINDS, Chessboard, CircleGrid, Target, parse_board
from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE
from rgbde.geometry.conventions import US_PER_S, deg_from_rad, ratio_from_ppm, s_from_ms, s_from_us, us_from_s
from rgbde.recordings.imu_aedat4 import STANDARD_GRAVITY_M_S2
from rgbde.geometry import CameraModel, compose, invert, make_pose, matrix_from_rotvec, rad_from_deg, transform_points

PATTERNS = ("blinking", "moving")
#: Grey levels (linear intensity, 0-255) of the scene.
BOARD_BLACK, BOARD_WHITE, SCREEN_DARK, BACKGROUND = 50.0, 200.0, 35.0, 110.0
#: Texels per board square (circle grids: per centre spacing).
TEXELS_PER_SQUARE = 48
#: Sub-samples per texel side where a circle's edge crosses a texel (its grey is the covered fraction).
CIRCLE_EDGE_SUBSAMPLES = 8
#: An LCD's switching time between board and dark [us].
SCREEN_RAMP_US = 2000
KINECT_IMU_RATE_HZ = 1600.0
DAVIS_IMU_RATE_HZ = 1000.0


@dataclass(frozen=True)
class CalibrationRecordingConfig:
    """What ``simulate_calibration`` records (see the module docstring)."""

    pattern: str = "blinking"
    target: str = "chessboard"
    views: int = 20
    seed: int = 0
    cols: int = 6
    rows: int = 4
    square_m: float = 0.03
    distance_m: tuple = (0.28, 0.5)
    max_tilt_deg: float = 40.0
    blinks: int = 2
    blink_hz: float = 10.0
    sweep_ms: float = 120.0
    sweep_m: float = 0.03
    sweep_deg: float = 6.0
    render_step_us: int = 1000
    gap_us: int = 200_000
    contrast: float = 0.18
    noise: bool = True
    supersample: int = 3
    rgb_scale: float = 0.5
    imu_seconds: float = 60.0
    offset_us: int = 1_234_567
    drift_ppm: float = 40.0
    ref_kinect_us: int = 0
    gyro_noise_rad_s: float = 0.004
    acc_noise_m_s2: float = 0.02

    def __post_init__(self):
        if self.pattern not in PATTERNS:
            raise InputError("--pattern", f"must be one of {PATTERNS}, got {self.pattern!r}")
        if self.target not in TARGET_KINDS:
            raise InputError("--target", f"must be one of {TARGET_KINDS}, got {self.target!r}")
        if self.views < 1:
            raise InputError("--views", f"must be at least 1, got {self.views}")
        if self.offset_us < 0:
            raise InputError("--offset-us", f"must be >= 0 (the DAVIS clock reads positive times), got {self.offset_us}")
        if self.imu_seconds < 0:
            raise InputError("--imu-seconds", f"must be >= 0, got {self.imu_seconds}")

    @property
    def board(self) -> Target:
        return parse_board(f"{self.cols}x{self.rows}", self.square_m, kind=self.target)


def davis_time_us(t_kinect_us, offset_us: float, drift_ppm: float, ref_kinect_us: float = 0.0):
    """Kinect device time -> DAVIS time [us] (float), by the clock model of the module docstring."""
    t = np.asarray(t_kinect_us, dtype=np.float64)
    return t + offset_us + ratio_from_ppm(drift_ppm) * (t - ref_kinect_us)


def kinect_time_us(t_davis_us, offset_us: float, drift_ppm: float, ref_kinect_us: float = 0.0):
    """DAVIS time -> Kinect device time [us] (float): the inverse of ``davis_time_us``."""
    t = np.asarray(t_davis_us, dtype=np.float64)
    d = float(ratio_from_ppm(drift_ppm))
    return (t - offset_us + d * ref_kinect_us) / (1.0 + d)


# ------------------------------------------------------------------ rendering


def board_texture(board: Target, *, black: float = BOARD_BLACK, white: float = BOARD_WHITE) -> np.ndarray:
    """(H, W, 3) uint8 texture of the printed area (squares and a one-square white margin), row 0 at board y0."""
    if isinstance(board, CircleGrid):
        return circle_grid_texture(board, black=black, white=white)
    n_x, n_y = board.cols + 3, board.rows + 3  # squares -1..cols plus the margin on both sides
    k = TEXELS_PER_SQUARE
    j, i = np.mgrid[0:n_y * k, 0:n_x * k] // k  # square index from the margin's corner
    sq_x, sq_y = i - 2, j - 2  # the square [sq s, (sq + 1) s) of the board frame
    inside = (sq_x >= -1) & (sq_x <= board.cols - 1) & (sq_y >= -1) & (sq_y <= board.rows - 1)
    white_sq = (sq_x + sq_y) % 2 == 1  # the square touching inner corner 0 from (-s, -s) is black
    grey = np.where(inside & ~white_sq, black, white)
    return np.repeat(np.clip(np.rint(grey), 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def circle_grid_texture(board: CircleGrid, *, black: float = BOARD_BLACK, white: float = BOARD_WHITE) -> np.ndarray:
    """(H, W, 3) uint8 texture of a circle grid's printed area (``CircleGrid.extent``), row 0 at board y0.

    ``TEXELS_PER_SQUARE`` texels per centre spacing; a texel's grey is ``white`` minus the fraction of it a
    circle covers (``CIRCLE_EDGE_SUBSAMPLES``^2 samples) times ``white - black``, so the circles' edges are
    anti-aliased and their centroids exact in the texture.
    """
    x0, y0, _, _ = board.extent()
    texel_m = board.square_m / TEXELS_PER_SQUARE
    ny, nx = circle_grid_texture_shape(board)
    ss = CIRCLE_EDGE_SUBSAMPLES
    cover = np.zeros((ny, nx))
    r = board.radius_m
    offs = (np.arange(ss) + 0.5) / ss
    for cx, cy, _ in board.object_points():
        i0, i1 = int(np.floor((cx - r - x0) / texel_m)) - 1, int(np.ceil((cx + r - x0) / texel_m)) + 1
        j0, j1 = int(np.floor((cy - r - y0) / texel_m)) - 1, int(np.ceil((cy + r - y0) / texel_m)) + 1
        i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, nx), min(j1, ny)
        sx = x0 + (np.arange(i0, i1)[:, None] + offs[None, :]).ravel() * texel_m  # sample x of each sub-texel
        sy = y0 + (np.arange(j0, j1)[:, None] + offs[None, :]).ravel() * texel_m
        inside = (sx[None, :] - cx) ** 2 + (sy[:, None] - cy) ** 2 <= r * r
        cover[j0:j1, i0:i1] += inside.reshape(j1 - j0, ss, i1 - i0, ss).mean(axis=(1, 3))
    grey = white - np.clip(cover, 0.0, 1.0) * (white - black)
    return np.repeat(np.clip(np.rint(grey), 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def board_extent(board: Target) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) [m] of the printed area in the board frame."""
    if isinstance(board, CircleGrid):
        x0, y0, _, _ = board.extent()
        texel_m = board.square_m / TEXELS_PER_SQUARE
        tex = circle_grid_texture_shape(board)
        return (x0, y0, x0 + tex[1] * texel_m, y0 + tex[0] * texel_m)  # whole texels, as the texture has them
    s = board.square_m
    return (-2 * s, -2 * s, (board.cols + 1) * s, (board.rows + 1) * s)


def circle_grid_texture_shape(board: CircleGrid) -> tuple[int, int]:
    """(H, W) texels of ``circle_grid_texture(board)``."""
    x0, y0, x1, y1 = board.extent()
    texel_m = board.square_m / TEXELS_PER_SQUARE
    return int(round((y1 - y0) / texel_m)), int(round((x1 - x0) / texel_m))


def pose_proxy(board: Target) -> Chessboard:
    """A chessboard with ``board``'s points' bounding box, for ``random_board_pose`` (which turns a board about the
    middle of its ``cols x rows`` grid): an asymmetric grid's rows span ``2 cols - 1`` spacings."""
    if isinstance(board, CircleGrid) and board.asymmetric:
        return Chessboard(2 * board.cols, board.rows, board.square_m)
    return Chessboard(board.cols, board.rows, board.square_m)


class BoardRenderer:
    """Grey images of a board (or a dark screen) through a camera's distortion, by the GL renderer.

    ``image(cam, T_cam_board, lit=True)`` -> (H, W) float64 linear intensity [0-255].
    """

    def __init__(self, board: Target, *, supersample: int = 3):
        from rgbde.render import Renderer
        from rgbde.synth.distractor import rectangle_mesh

        self.board = board
        self.supersample = int(supersample)
        x0, y0, x1, y1 = board_extent(board)
        self.T_board_mesh = make_pose(np.eye(3), np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0]))
        self.meshes = {
            True: rectangle_mesh(x1 - x0, y1 - y0, board_texture(board)),
            False: rectangle_mesh(x1 - x0, y1 - y0, np.full((8, 8, 3), int(SCREEN_DARK), np.uint8)),
        }
        self.renderer = Renderer()
        self._maps = {}

    def _pinhole_and_maps(self, cam: CameraModel):
        import cv2

        key = (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.distortion, tuple(cam.coeffs))
        if key not in self._maps:
            ss = self.supersample
            xy = camera_rays(cam).reshape(cam.height, cam.width, 2)
            # rays of the sub-pixel sample centres: pixel centre +- (k + 0.5) / ss - 0.5
            fine = CameraModel(cam.width * ss, cam.height * ss, cam.fx * ss, cam.fy * ss, (cam.cx + 0.5) * ss - 0.5,
                               (cam.cy + 0.5) * ss - 0.5, cam.distortion, tuple(cam.coeffs))
            xy_fine = camera_rays(fine).reshape(fine.height, fine.width, 2)
            if not np.all(np.isfinite(xy)):
                raise InputError("camera", "distortion cannot be inverted over the whole image")
            xy_fine = np.where(np.isfinite(xy_fine), xy_fine, 0.0)
            f = max(cam.fx, cam.fy) * ss * 1.05
            lo, hi = xy_fine.reshape(-1, 2).min(0), xy_fine.reshape(-1, 2).max(0)
            w, h = int(np.ceil((hi[0] - lo[0]) * f)) + 4, int(np.ceil((hi[1] - lo[1]) * f)) + 4
            cx, cy = -lo[0] * f + 2, -lo[1] * f + 2
            pinhole = CameraModel(w, h, f, f, cx, cy)
            map_x = (xy_fine[..., 0] * f + cx).astype(np.float32)
            map_y = (xy_fine[..., 1] * f + cy).astype(np.float32)
            self._maps[key] = (pinhole, map_x, map_y, cv2)
        return self._maps[key]

    def image(self, cam: CameraModel, T_cam_board: np.ndarray, *, lit: bool = True) -> np.ndarray:
        from rgbde.render import Background

        pinhole, map_x, map_y, cv2 = self._pinhole_and_maps(cam)
        bg = Background(np.full((4, 4, 3), int(BACKGROUND), np.uint8), 3.0)
        res = self.renderer.render(self.meshes[lit], compose(T_cam_board, self.T_board_mesh), pinhole,
                                   ambient_ratio=1.0, background=bg)
        grey = res.rgb[..., 0].astype(np.float32)
        fine = cv2.remap(grey, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ss = self.supersample
        out = fine.reshape(cam.height, ss, cam.width, ss).mean(axis=(1, 3))  # box filter: the pixel's area
        return out.astype(np.float64)


# ------------------------------------------------------------------ poses


def draw_views(config: CalibrationRecordingConfig, cameras: dict, T_cam_event: dict,
               rng: np.random.Generator) -> list[np.ndarray]:
    """``T_event_board`` of each view: every corner inside every camera (8 px margin) after a sweep's reach."""
    board = config.board
    obj = board.object_points()
    poses, tries = [], 0
    while len(poses) < config.views:
        tries += 1
        if tries > 500 * config.views:
            raise InputError("--views", f"could not place {config.views} board views inside every camera")
        T = random_board_pose(rng, pose_proxy(board), distance_m=config.distance_m, max_tilt_deg=config.max_tilt_deg,
                              max_offset=0.2)
        ok = True
        for c, cam in cameras.items():
            px = cam.project(transform_points(compose(T_cam_event[c], T), obj))
            margin = 12.0 + (0.0 if config.pattern == "blinking" else cam.fx * config.sweep_m / T[2, 3])
            if not (np.all(np.isfinite(px)) and px[:, 0].min() >= margin and px[:, 1].min() >= margin
                    and px[:, 0].max() <= cam.width - 1 - margin and px[:, 1].max() <= cam.height - 1 - margin):
                ok = False
                break
        if ok:
            poses.append(T)
    return poses


def sweep_pose(T_mid: np.ndarray, s: float, direction: np.ndarray, axis: np.ndarray, config) -> np.ndarray:
    """The board's pose at sweep phase ``s`` in [-0.5, 0.5]: ``T_mid`` at 0, moved smoothly (s + sin(2 pi s)/(2 pi))."""
    a = s + np.sin(2 * np.pi * s) / (2 * np.pi)  # smooth start and stop, fastest at the middle
    R = matrix_from_rotvec(axis * rad_from_deg(config.sweep_deg) * a) @ T_mid[:3, :3]
    return make_pose(R, T_mid[:3, 3] + direction * config.sweep_m * a)


def moving_board_pose(view: dict, t_davis_us, config) -> np.ndarray:
    """``T_event_board`` (4, 4) of a moving-pattern view (an entry of truth.json's ``views``) at DAVIS time ``t_davis_us``.

    The truth of a window of events: the board's pose at the window's reference time, as the sweep placed it.
    """
    t0, t1 = view["t_start_davis_us"], view["t_end_davis_us"]
    s = float(np.clip((float(t_davis_us) - t0) / (t1 - t0), 0.0, 1.0)) - 0.5
    return sweep_pose(np.asarray(view["T_event_board"], np.float64), s, np.asarray(view["sweep_direction"]),
                      np.asarray(view["sweep_axis"]), config)


# ------------------------------------------------------------------ IMU


def rig_angular_velocity(t_s: np.ndarray, rng: np.random.Generator, *, rms_rad_s: float = 2.0) -> np.ndarray:
    """(N, 3) angular velocity [rad/s] of a rig waved by hand: band-limited (0.5-8 Hz) noise, smooth in t."""
    n_comp = 40
    freqs = rng.uniform(0.5, 8.0, (3, n_comp))
    phases = rng.uniform(0, 2 * np.pi, (3, n_comp))
    amps = rng.uniform(0.5, 1.0, (3, n_comp)) / np.sqrt(n_comp / 2)
    w = np.stack([np.sin(2 * np.pi * freqs[i][None, :] * t_s[:, None] + phases[i][None, :]) @ amps[i]
                  for i in range(3)], axis=1)
    return w * rms_rad_s / np.sqrt(3 * np.mean(amps ** 2) * n_comp / 2)


@dataclass
class ImuTruth:
    """The rig's motion on the physical (= Kinect device) clock: angular velocity and gravity in the Kinect frame."""

    t_start_us: int
    t_still_until_us: int
    t_end_us: int
    seed: int
    R_davis_kinect: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False)

    def omega(self, t_us: np.ndarray) -> np.ndarray:
        """(N, 3) angular velocity [rad/s] in the Kinect IMU frame: still, then waved (a 1 s fade-in)."""
        t_s = s_from_us(np.asarray(t_us, np.float64) - self.t_still_until_us)
        w = rig_angular_velocity(t_s, np.random.default_rng(self.seed))
        fade = np.clip(t_s, 0.0, 1.0)
        fade = 0.5 - 0.5 * np.cos(np.pi * fade)
        return w * fade[:, None]

    def gravity(self, t_us: np.ndarray) -> np.ndarray:
        """(N, 3) specific force of gravity [m/s^2] in the Kinect IMU frame (orientation integrated at 200 Hz)."""
        if "grid" not in self._cache:
            grid = np.arange(self.t_start_us, self.t_end_us + 10_000, 5000, dtype=np.float64)
            w = self.omega(grid)
            R = np.eye(3)
            g0 = np.array([0.0, 0.0, STANDARD_GRAVITY_M_S2])  # up in the world, as an accelerometer at rest reads it
            g = np.empty((grid.size, 3))
            for k in range(grid.size):
                g[k] = R.T @ g0
                R = R @ matrix_from_rotvec(w[k] * 0.005)
            self._cache["grid"] = (grid, g)
        grid, g = self._cache["grid"]
        t = np.asarray(t_us, np.float64)
        return np.stack([np.interp(t, grid, g[:, i]) for i in range(3)], axis=1)


def imu_samples(truth: ImuTruth, rate_hz: float, clock, rng: np.random.Generator, *, gyro_noise: float,
                acc_noise: float, R_sensor_kinect: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples every 1/rate on a device clock: (t_device_us int64 (N,), gyro rad/s (N, 3), acc m/s^2 (N, 3)).

    ``clock``: device time -> Kinect (physical) time, applied to the sample times.
    """
    t0_dev, t1_dev = clock[1](truth.t_start_us), clock[1](truth.t_end_us)
    t_dev = np.arange(np.ceil(t0_dev), t1_dev, US_PER_S / rate_hz)
    t_dev = np.rint(t_dev).astype(np.int64)
    t_phys = clock[0](t_dev)
    gyro = truth.omega(t_phys) @ R_sensor_kinect.T + rng.normal(0, gyro_noise, (t_dev.size, 3))
    acc = truth.gravity(t_phys) @ R_sensor_kinect.T + rng.normal(0, acc_noise, (t_dev.size, 3))
    return t_dev, gyro, acc


# ------------------------------------------------------------------ the recording


def simulate_calibration(out: str | Path, config: CalibrationRecordingConfig, *, say=print) -> dict:
    """Write the recording of ``config`` into the folder ``out`` (created; see the module docstring); return the truth."""
    import cv2

    from rgbde.calib.kinect_factory import factory_calibration_from_cameras, kinect_calibration_json
    from rgbde.events import EventSimulator
    from rgbde.events.noise import noise_events
    from rgbde.recordings.imu_kinect import write_kinect_mkv

    out = Path(out)
    for sub in ("rgb", "ir", "aps"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(config.seed)
    rng_views, rng_sim, rng_noise, rng_imu = (np.random.default_rng(s) for s in
                                              np.random.SeedSequence(config.seed).spawn(4))
    cams = default_cameras()
    T_cam_depth = default_extrinsics()
    cameras = {"event": cams["event"], "rgb": cams["rgb"].scaled(config.rgb_scale), "depth": cams["depth"]}
    T_cam_event = {c: compose(T_cam_depth[c], invert(T_cam_depth["event"])) for c in cameras}
    poses = draw_views(config, cameras, T_cam_event, rng_views)
    rend = BoardRenderer(config.board, supersample=config.supersample)
    ev_cam = cameras["event"]
    sim = EventSimulator(ev_cam.width, ev_cam.height, c_pos=config.contrast, c_neg=config.contrast,
                         sigma_mismatch=0.02, log_eps=0.255, random_initial_reference=True, seed=config.seed)

    # the DAVIS clock starts where the Kinect's device time 0 maps; views from 0.5 s on the Kinect clock
    def to_davis(t_k):
        return davis_time_us(t_k, config.offset_us, config.drift_ppm, config.ref_kinect_us)

    def to_kinect(t_d):
        return kinect_time_us(t_d, config.offset_us, config.drift_ppm, config.ref_kinect_us)

    events, views, aps = [], [], []
    t = int(np.rint(to_davis(500_000)))
    blink_half_us = int(round(US_PER_S / config.blink_hz / 2))
    for v, T in enumerate(poses):
        lit = rend.image(ev_cam, T, lit=True)
        view = {"view": v, "T_event_board": T.tolist()}
        if config.pattern == "blinking":
            dark = rend.image(ev_cam, T, lit=False)
            sim.reset(dark, t)
            t_start = t
            state, edges = False, []
            t_edge = t + blink_half_us // 2
            for _ in range(2 * config.blinks):
                sim.step(lit if state else dark, t_edge)
                state = not state
                events.append(sim.step(lit if state else dark, t_edge + SCREEN_RAMP_US))
                edges.append([t_edge, "on" if state else "off"])
                t_edge += blink_half_us
            t_end = t_edge
            view.update(edges_davis_us=edges, t_mid_davis_us=(t_start + t_end) // 2)
            aps.append((edges[0][0] + blink_half_us // 2, lit))
        else:
            rng_dir = np.random.default_rng(config.seed * 1000 + v)
            d = rng_dir.normal(size=3)
            d[2] *= 0.3
            d /= np.linalg.norm(d)
            axis = rng_dir.normal(size=3)
            axis /= np.linalg.norm(axis)
            n_steps = int(round(int(us_from_s(s_from_ms(config.sweep_ms))) / config.render_step_us))
            t_start = t
            sim.reset(rend.image(ev_cam, sweep_pose(T, -0.5, d, axis, config)), t)
            for k in range(1, n_steps + 1):
                s = -0.5 + k / n_steps
                events.append(sim.step(rend.image(ev_cam, sweep_pose(T, s, d, axis, config)),
                                       t_start + k * config.render_step_us))
            t_end = t_start + n_steps * config.render_step_us
            t_mid = (t_start + t_end) // 2
            view.update(t_mid_davis_us=t_mid, sweep_direction=d.tolist(), sweep_axis=axis.tolist(),
                        note="T_event_board is the pose at t_mid_davis_us (mid-sweep)")
            aps.append((t_mid, lit))
        view.update(t_start_davis_us=t_start, t_end_davis_us=t_end)
        views.append(view)
        t = t_end + config.gap_us
    t_views_end_davis = t
    ev = np.concatenate(events) if events else np.zeros(0, dtype=EVENT_DTYPE)
    if config.noise:
        noise = noise_events(int(to_davis(500_000)) - config.gap_us, t_views_end_davis, ev_cam.width,
                             ev_cam.height, rng_noise)
        ev = np.concatenate([ev, noise])
        ev = ev[np.argsort(ev["t"], kind="stable")]
    say(f"{config.pattern}: {len(views)} views, {ev.size} events")

    # frames of the other cameras at each view's middle (Kinect clock for the colour track)
    frame_t_kinect = []
    for v, T in enumerate(poses):
        for c, sub in (("rgb", "rgb"), ("depth", "ir")):
            img = rend.image(cameras[c], compose(T_cam_event[c], T))
            cv2.imwrite(str(out / sub / f"view{v:03d}.png"), np.clip(np.rint(img), 0, 255).astype(np.uint8))
        cv2.imwrite(str(out / "aps" / f"view{v:03d}.png"), np.clip(np.rint(aps[v][1]), 0, 255).astype(np.uint8))
        frame_t_kinect.append(int(np.rint(to_kinect(views[v]["t_mid_davis_us"]))))
        views[v]["t_mid_kinect_us"] = frame_t_kinect[-1]

    # IMUs: still during the views, waved for imu_seconds after them
    R_davis_kinect = matrix_from_rotvec(rad_from_deg(np.array([2.0, -91.0, 1.5])))
    t_still = int(np.rint(to_kinect(t_views_end_davis)))
    truth_imu = ImuTruth(0, t_still, t_still + int(us_from_s(config.imu_seconds)), config.seed + 17, R_davis_kinect)
    ident = (lambda x: np.asarray(x, np.float64), lambda x: np.asarray(x, np.float64))
    k_t, k_gyro, k_acc = imu_samples(truth_imu, KINECT_IMU_RATE_HZ, ident, rng_imu,
                                     gyro_noise=config.gyro_noise_rad_s, acc_noise=config.acc_noise_m_s2,
                                     R_sensor_kinect=np.eye(3))
    d_t, d_gyro, d_acc = imu_samples(truth_imu, DAVIS_IMU_RATE_HZ, (to_kinect, to_davis), rng_imu,
                                     gyro_noise=config.gyro_noise_rad_s, acc_noise=config.acc_noise_m_s2,
                                     R_sensor_kinect=R_davis_kinect)
    colour = [cv2.cvtColor(cv2.imread(str(out / "rgb" / f"view{v:03d}.png"), cv2.IMREAD_GRAYSCALE),
                           cv2.COLOR_GRAY2RGB) for v in range(len(poses))]
    # the factory calibration of the simulated Kinect: the colour camera in 720p (the track's camera is it scaled by
    # rgb_scale, which is no Kinect mode) and the depth camera, as rendered; the rig has no serial number
    factory = factory_calibration_from_cameras(cams["rgb"], cameras["depth"], T_cam_depth["rgb"])
    write_kinect_mkv(out / "kinect.mkv", frames=list(zip(frame_t_kinect, colour)), imu_t_us=k_t, gyro_rad_s=k_gyro,
                     acc_m_s2=k_acc, calibration_json=kinect_calibration_json(factory))
    write_davis_aedat4(out / "events.aedat4", ev, ev_cam.size, aps, d_t, d_gyro, d_acc)

    def cam_dict(cam):
        return {"width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
                "model": cam.distortion, "dist": [float(c) for c in cam.opencv_distortion()]}

    truth = {
        "pattern": config.pattern,
        "target": config.target,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(config).items()},
        "event_camera": cam_dict(ev_cam), "rgb_camera": cam_dict(cameras["rgb"]),
        "depth_camera": cam_dict(cameras["depth"]),
        "T_event_rgb": invert(T_cam_event["rgb"]).tolist(),
        "T_event_depth": invert(T_cam_event["depth"]).tolist(),
        "board": config.board.to_dict(),
        "views": views,
        "clock": {"offset_us": config.offset_us, "drift_ppm": config.drift_ppm, "ref_kinect_us": config.ref_kinect_us,
                  "model": "t_davis_us = t_kinect_us + offset_us + drift_ppm * 1e-6 * (t_kinect_us - ref_kinect_us)"},
        "offset_us": config.offset_us, "drift_ppm": config.drift_ppm,
        "imu": {"still_until_kinect_us": t_still, "end_kinect_us": truth_imu.t_end_us,
                "R_davis_kinect": R_davis_kinect.tolist(), "kinect_rate_hz": KINECT_IMU_RATE_HZ,
                "davis_rate_hz": DAVIS_IMU_RATE_HZ},
        "files": {"events": "events.aedat4", "kinect": "kinect.mkv", "rgb": "rgb/view*.png", "ir": "ir/view*.png",
                  "aps": "aps/view*.png"},
    }
    (out / "truth.json").write_text(json.dumps(truth, indent=1))
    return truth


def write_davis_aedat4(path: Path, events: np.ndarray, size: tuple[int, int], aps: list, imu_t_us: np.ndarray,
                  gyro_rad_s: np.ndarray, acc_m_s2: np.ndarray) -> None:
    """Events, APS frames and the IMU (DV's units: g, deg/s) through dv-processing's DAVIS writer."""
    import dv_processing as dv

    writer = dv.io.MonoCameraWriter(str(path), dv.io.MonoCameraWriter.DAVISConfig("DAVIS346_rgbde", tuple(size)))
    gyro_deg = deg_from_rad(gyro_rad_s)
    acc_g = acc_m_s2 / STANDARD_GRAVITY_M_S2
    # one stream of packets in time order: events in 10 ms packets, frames and IMU samples between them
    items = [(int(t), 1, i) for i, (t, _) in enumerate(aps)]
    t_ev = events["t"]
    chunk = 10_000
    if t_ev.size:
        bounds = np.arange(int(t_ev[0]) // chunk * chunk, int(t_ev[-1]) + chunk + 1, chunk)
        cuts = np.searchsorted(t_ev, bounds)
        items += [(int(bounds[k]), 0, (cuts[k], cuts[k + 1])) for k in range(len(bounds) - 1) if cuts[k + 1] > cuts[k]]
    imu_t_us = np.asarray(imu_t_us, np.int64)
    imu_chunk = np.searchsorted(imu_t_us, np.arange(imu_t_us[0], imu_t_us[-1] + 50_001, 50_000)) if imu_t_us.size else []
    items += [(int(imu_t_us[imu_chunk[k]]), 2, (imu_chunk[k], imu_chunk[k + 1]))
              for k in range(len(imu_chunk) - 1) if imu_chunk[k + 1] > imu_chunk[k]]
    for _, kind, what in sorted(items, key=lambda it: (it[0], it[1])):
        if kind == 0:
            e = events[what[0]:what[1]]
            store = dv.EventStore()
            for tt, x, y, p in zip(e["t"].tolist(), e["x"].tolist(), e["y"].tolist(), (e["p"] > 0).tolist()):
                store.push_back(tt, x, y, p)
            writer.writeEvents(store)
        elif kind == 1:
            t_f, img = aps[what]
            writer.writeFrame(dv.Frame(int(t_f), np.ascontiguousarray(np.clip(np.rint(img), 0, 255).astype(np.uint8))))
        else:
            packet = dv.IMUPacket()
            for k in range(what[0], what[1]):
                packet.elements.append(dv.IMU(int(imu_t_us[k]), 30.0, *[float(a) for a in acc_g[k]],
                                              *[float(g) for g in gyro_deg[k]], 0.0, 0.0, 0.0))
            writer.writeImuPacket(packet)
    del writer


__all__ = ["BoardRenderer", "circle_grid_texture", "pose_proxy", "CalibrationRecordingConfig", "ImuTruth", "PATTERNS", "board_texture", "davis_time_us",
           "imu_samples", "kinect_time_us", "moving_board_pose", "simulate_calibration", "sweep_pose",
           "write_davis_aedat4"]
