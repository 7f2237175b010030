"""Event-net training samples, as the RGB-D-E paper generates them (section 4.1).

One sample: the object at ``d ~ U(0.45, 0.8)`` m on the event camera's optical
axis with a uniformly random orientation, moved by a random pose change over
33 ms (translation and rotation-axis directions uniform on the sphere, with
``theta ~ U(-180, 180)`` deg and ``phi = arccos(2x - 1)``; magnitudes
``U(0, 0.04)`` m and ``U(0, 35)`` deg), in front of a background photo on a
plane orthogonal to the optical axis. The motion is linear in the delta
parameterisation of ``rgbde.geometry.delta`` (``T(s) = apply_delta(T0, s t_d,
s rotvec_d)``, ``s`` in [0, 1] over the window). Events are simulated with
ESIM-style adaptive sampling (``motion_sample_times``: no model point moves
more than half a pixel between renders), a contrast threshold
``~ N(0.18, 0.03)`` and an ambient/diffuse ratio ``~ U(0, 1)``; the 9-bin
spike tensor is cropped to the projected 0.207 m box (the paper's box, not the
object's own width; ``box_width_m=None`` takes the object's diameter) around
the *prior* pose (what a tracker knows), with its centre moved by the paper's
``N(0, 25)`` px offset, and resized bilinearly to ``input_size``. DAVIS white
noise is added as the paper says: ``k`` events per polarity from the fitted
Gaussian, uniform over the (t, x, y) of the cropped input volume
(``noise_in="crop"``; ``"sensor"`` instead spreads the full-sensor count over
the sensor before cropping, the physically faithful variant).

The label is the pose change ``(t_d, rotvec_d)`` in the event camera frame,
divided by the kind's ranges (0.04 m, 35 deg) so it lies in [-1, 1].

Only the sensor pixels under the crop (plus a one-pixel margin for the
bilinear taps) are rendered and simulated: the simulator is per pixel, so this
equals simulating the whole sensor and cropping, at a fraction of the cost
(the background photo is resampled to the full sensor first and then cut, so
each pixel sees the same photo texel either way).

Randomness: every draw comes from the ``numpy.random.Generator`` passed in,
in a fixed order, so the same generator state gives the same sample.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import CameraModel, CropWindow, box_crop, make_pose, matrix_from_rotvec
from rgbde.geometry.conventions import S_PER_US, US_PER_S, deg_from_rad, rad_from_deg
from rgbde.geometry.delta import apply_delta

#: The kind's label ranges (see ``rgbde.learn.registry``).
TRANS_RANGE_M = 0.04
ROT_RANGE_RAD = float(rad_from_deg(35.0))


@dataclass(frozen=True)
class EventDataConfig:
    """How event samples are made. Units: metres, degrees, microseconds, pixels.

    The defaults are the paper's; ``background_distance_m`` (not given in the
    paper) is ours.
    """

    input_size: int = 150
    bins: int = 9
    window_us: int = 33_333
    distance_min_m: float = 0.45
    distance_max_m: float = 0.8
    max_translation_m: float = 0.04
    max_rotation_deg: float = 35.0
    box_width_m: float | None = 0.207  # None: the object's diameter
    crop_offset_sigma_px: float = 25.0
    contrast_mean: float = 0.18
    contrast_std: float = 0.03
    contrast_min: float = 0.05  # clamp of the N(0.18, 0.03) draw (never reached in practice)
    ambient_min: float = 0.0
    ambient_max: float = 1.0
    background_distance_min_m: float = 1.0
    background_distance_max_m: float = 1.5
    noise: bool = True
    noise_in: str = "crop"  # "crop" (the paper) or "sensor"
    max_px_per_render: float = 0.5
    max_renders: int = 200
    # Real-world effects (docs/training.md, "Training for real recordings"); all off by default,
    # and off they draw nothing, so older configs give the same samples.
    hand_prob: float = 0.0  # a 3D hand grasping the object, moving with it
    distractor_prob: float = 0.0  # a textured surface passing behind the object
    distractor_speed_m_s: tuple[float, float] = (0.5, 1.6)
    flicker_prob: float = 0.0  # mains flicker over the whole crop
    flicker_depth_max: float = 0.15
    mismatch_std_max: float = 0.0  # per-pixel threshold mismatch, std ~ U(0, max)
    hot_pixels: int = 0  # hot pixels over the full sensor (scaled to the crop)
    hot_pixel_rate_hz: float = 300.0
    refractory_us_max: int = 0  # refractory period ~ U(0, max)

    def __post_init__(self):
        if int(self.input_size) < 16:
            raise InputError("input_size", f"must be >= 16 px, got {self.input_size}")
        if not 0 < self.distance_min_m <= self.distance_max_m:
            raise InputError("distance_min_m/distance_max_m", "need 0 < min <= max")
        if self.noise_in not in ("crop", "sensor"):
            raise InputError("noise_in", f"expected 'crop' or 'sensor', got {self.noise_in!r}")
        if not self.background_distance_min_m >= self.distance_max_m + 0.15:
            raise InputError("background_distance_min_m", "background must lie well behind the object")
        for name in ("hand_prob", "distractor_prob", "flicker_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(name, f"must be a probability in [0, 1], got {getattr(self, name)}")
        for name in ("flicker_depth_max", "mismatch_std_max", "hot_pixel_rate_hz"):
            if not getattr(self, name) >= 0:
                raise InputError(name, f"must be >= 0, got {getattr(self, name)}")
        if int(self.hot_pixels) < 0 or int(self.refractory_us_max) < 0:
            raise InputError("hot_pixels/refractory_us_max", "must be >= 0")
        object.__setattr__(self, "distractor_speed_m_s", tuple(float(v) for v in self.distractor_speed_m_s))

    @property
    def realistic(self) -> bool:
        """Whether any real-world effect is on (their draws happen only then)."""
        return bool(self.hand_prob or self.distractor_prob or self.flicker_prob or self.mismatch_std_max
                    or self.hot_pixels or self.refractory_us_max)


@dataclass(frozen=True)
class PoseChange:
    """One sampled motion: prior pose, delta (camera frame) and its magnitudes."""

    T_cam_obj: np.ndarray  # (4, 4) prior pose [m]
    t_d: np.ndarray  # (3,) translation [m]
    rotvec_d: np.ndarray  # (3,) rotation vector [rad]
    distance_m: float


def sphere_direction(rng: np.random.Generator) -> np.ndarray:
    """A unit (3,) vector uniform on the sphere: theta ~ U(-pi, pi), phi = arccos(2x - 1)."""
    theta = rng.uniform(-np.pi, np.pi)
    phi = np.arccos(2.0 * rng.uniform(0.0, 1.0) - 1.0)
    return np.array([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A (3, 3) rotation uniform on SO(3) (normalised Gaussian quaternion)."""
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def sample_pose_change(rng: np.random.Generator, cfg: EventDataConfig) -> PoseChange:
    """The paper's prior pose and 33 ms pose change (four draws groups, fixed order)."""
    d = rng.uniform(cfg.distance_min_m, cfg.distance_max_m)
    R = random_rotation(rng)
    t_dir = sphere_direction(rng)
    r_dir = sphere_direction(rng)
    t_mag = rng.uniform(0.0, cfg.max_translation_m)
    r_mag = rad_from_deg(rng.uniform(0.0, cfg.max_rotation_deg))
    return PoseChange(make_pose(R, np.array([0.0, 0.0, d])), t_dir * t_mag, r_dir * r_mag, float(d))


def normalise_label(t_d: np.ndarray, rotvec_d: np.ndarray, trans_range_m: float = TRANS_RANGE_M,
                    rot_range_rad: float = ROT_RANGE_RAD) -> np.ndarray:
    """(..., 3) m and (..., 3) rad -> (..., 6) float32 label ``(t / range_t, r / range_r)``."""
    return np.concatenate([np.asarray(t_d) / trans_range_m, np.asarray(rotvec_d) / rot_range_rad],
                          axis=-1).astype(np.float32)


def denormalise_label(label: np.ndarray, trans_range_m: float = TRANS_RANGE_M,
                      rot_range_rad: float = ROT_RANGE_RAD) -> tuple[np.ndarray, np.ndarray]:
    """(..., 6) label -> ``(t_d (..., 3) [m], rotvec_d (..., 3) [rad])`` float64."""
    label = np.asarray(label, dtype=np.float64)
    return label[..., :3] * trans_range_m, label[..., 3:] * rot_range_rad


@dataclass
class _BackgroundDraw:
    """A photo resampled to the full sensor, and its plane distance (shared by consecutive samples)."""

    sensor_image: np.ndarray  # (H, W, 3) uint8
    distance_m: float
    photo_index: int


def draw_background(rng: np.random.Generator, cfg: EventDataConfig, ctx) -> _BackgroundDraw:
    """A random background photo stretched to the event sensor, at a random plane distance."""
    import cv2

    index = int(rng.integers(len(ctx.photo_names)))
    distance = float(rng.uniform(cfg.background_distance_min_m, cfg.background_distance_max_m))
    cam = ctx.event_camera
    image = cv2.resize(ctx.photos[index], (cam.width, cam.height), interpolation=cv2.INTER_AREA)
    return _BackgroundDraw(image, distance, index)


def _sub_window(window: CropWindow, out_size: int, width: int, height: int) -> tuple[int, int, int, int]:
    """Sensor pixel rectangle [x0, x1) x [y0, y1) holding every bilinear tap of the crop."""
    a = window.side / out_size
    lo_u, hi_u = window.left + 0.5 * a, window.left + window.side - 0.5 * a
    lo_v, hi_v = window.top + 0.5 * a, window.top + window.side - 0.5 * a
    x0, x1 = max(0, int(math.floor(lo_u))), min(width, int(math.floor(hi_u)) + 2)
    y0, y1 = max(0, int(math.floor(lo_v))), min(height, int(math.floor(hi_v)) + 2)
    return x0, x1, y0, y1


def generate_event_sample(rng: np.random.Generator, cfg: EventDataConfig, ctx, *,
                          background: _BackgroundDraw | None = None, return_info: bool = False) -> dict:
    """One training sample: ``{"spikes": (bins, S, S) float16 raw counts, "label": (6,) float32}``.

    ``spikes`` holds positive-minus-negative counts after the bilinear resize (not
    yet divided by the dataset's maximum; the data loader does that).
    ``background`` reuses a ``draw_background`` result (the paper's 10 samples
    per background); None draws one from ``rng`` first. With ``return_info`` the
    dict also has ``"info"``: distance, magnitudes, threshold, ambient ratio,
    render count.
    """
    from rgbde.events import EventSimulator, random_crop_offset, simulate_to_tensor, spike_tensor
    from rgbde.events.noise import NoiseParams, noise_events
    from rgbde.events.spike_tensor import crop_tensor
    from rgbde.render import Background
    from rgbde.synth.sequence import luminance, motion_sample_times

    if background is None:
        background = draw_background(rng, cfg, ctx)
    cam: CameraModel = ctx.event_camera
    S = int(cfg.input_size)
    change = sample_pose_change(rng, cfg)
    contrast = max(cfg.contrast_min, float(rng.normal(cfg.contrast_mean, cfg.contrast_std)))
    ambient = float(rng.uniform(cfg.ambient_min, cfg.ambient_max))
    du, dv = random_crop_offset(rng, cfg.crop_offset_sigma_px)
    sim_seed = int(rng.integers(2**31))
    effects = _draw_effects(rng, cfg, ctx, change) if cfg.realistic else _SampleEffects()

    width_m = ctx.object_model.diameter_m if cfg.box_width_m is None else float(cfg.box_width_m)
    window = box_crop(cam, change.T_cam_obj, width_m).shifted(du, dv)
    x0, x1, y0, y1 = _sub_window(window, S, cam.width, cam.height)
    tensor = np.zeros((cfg.bins, S, S), dtype=np.float32)
    renders = 0
    if x1 > x0 and y1 > y0:
        sub_cam = CameraModel(width=x1 - x0, height=y1 - y0, fx=cam.fx, fy=cam.fy, cx=cam.cx - x0, cy=cam.cy - y0)
        bg = Background(background.sensor_image[y0:y1, x0:x1], background.distance_m)
        mesh = ctx.renderer.upload(ctx.object_model.mesh)

        def poses(t_us):
            s = np.clip(np.asarray(t_us, dtype=np.float64) / cfg.window_us, 0.0, 1.0)[:, None]
            return apply_delta(np.broadcast_to(change.T_cam_obj, (s.shape[0], 4, 4)), s * change.t_d,
                               s * change.rotvec_d)

        vertices = np.asarray(ctx.object_model.mesh.vertices, dtype=np.float64)
        probe = vertices[:: max(1, len(vertices) // 256)]
        times = motion_sample_times(poses, cam, probe, 0, cfg.window_us, max_px=cfg.max_px_per_render,
                                    max_steps=cfg.max_renders)
        times = effects.render_times(times, cfg.window_us, cam)
        pose_at = poses(times)

        def frames():
            for t, T in zip(times, pose_at):
                out = ctx.renderer.render(mesh, T, sub_cam, ambient_ratio=ambient, background=bg,
                                          extras=effects.extras(T, int(t)))
                yield luminance(out.rgb)

        renders = len(times)
        sim = EventSimulator(sub_cam.width, sub_cam.height, c_pos=contrast, c_neg=contrast, seed=sim_seed,
                             **effects.simulator_options())
        frame_iter, sample_times = effects.flickered(frames(), times)
        # Last sample at t = window_us: shift by one so it lands in the last bin of [0, window).
        sub = simulate_to_tensor(frame_iter, np.minimum(sample_times, cfg.window_us - 1), sim, t0_us=0,
                                 window_us=cfg.window_us, bins=cfg.bins)
        if cfg.noise and cfg.noise_in == "sensor":
            noise = noise_events(0, cfg.window_us, cam.width, cam.height, rng, NoiseParams())
            keep = (noise["x"] >= x0) & (noise["x"] < x1) & (noise["y"] >= y0) & (noise["y"] < y1)
            noise = noise[keep]
            noise["x"] -= x0
            noise["y"] -= y0
            spike_tensor(noise, sub_cam.width, sub_cam.height, t0_us=0, window_us=cfg.window_us, bins=cfg.bins,
                         out=sub)
        tensor = crop_tensor(sub, CropWindow(window.left - x0, window.top - y0, window.side), S)
    if cfg.noise and cfg.noise_in == "crop":
        params = dataclasses.replace(NoiseParams(), width=S, height=S, **effects.hot_pixel_params(S, cam))
        noise = noise_events(0, cfg.window_us, S, S, rng, params)
        spike_tensor(noise, S, S, t0_us=0, window_us=cfg.window_us, bins=cfg.bins, out=tensor)
    sample = {
        "spikes": tensor.astype(np.float16),
        "label": normalise_label(change.t_d, change.rotvec_d),
    }
    if return_info:
        sample["info"] = {
            "distance_m": change.distance_m,
            "translation_m": float(np.linalg.norm(change.t_d)),
            "rotation_deg": float(deg_from_rad(np.linalg.norm(change.rotvec_d))),
            "contrast": contrast,
            "ambient": ambient,
            "renders": renders,
            "photo_index": background.photo_index,
        }
        if cfg.realistic:
            sample["info"].update(effects.info())
    return sample


# ------------------------------------------------------------------ real-world effects


@dataclass
class _SampleEffects:
    """One sample's draws of the real-world effects (none by default) and how they enter the simulation."""

    hand: object = None  # rgbde.synth.hand.Hand, posed with the object
    distractor: object = None  # rgbde.synth.distractor.Distractor in the event camera frame (times in us)
    distractor_mesh: object = None
    flicker: object = None  # rgbde.synth.lighting.Lighting
    mismatch_std: float = 0.0
    refractory_us: int = 0
    hot_pixels: int = 0
    hot_pixel_rate_hz: float = 0.0

    def extras(self, T_cam_obj: np.ndarray, t_us: int) -> list:
        out = [] if self.hand is None else self.hand.extras(T_cam_obj)
        if self.distractor is not None:
            out.append((self.distractor_mesh, self.distractor.pose_rgb(t_us * S_PER_US)))
        return out

    def render_times(self, times: np.ndarray, window_us: int, camera) -> np.ndarray:
        """Add render times so the passer-by moves at most one pixel between renders."""
        if self.distractor is None:
            return times
        px = abs(self.distractor.speed_m_s) * camera.fx / self.distractor.depth_m * window_us * S_PER_US
        grid = np.rint(np.linspace(0, window_us, int(math.ceil(px)) + 1)).astype(np.int64)
        return np.unique(np.concatenate([times, grid]))

    def simulator_options(self) -> dict:
        if not (self.flicker or self.mismatch_std or self.refractory_us):
            return {}
        # A running sensor's references sit at random phases (see rgbde.synth.sequence).
        return {"sigma_mismatch": self.mismatch_std, "refractory_us": self.refractory_us,
                "random_initial_reference": True}

    def flickered(self, frames, times: np.ndarray):
        """``(frames, times)`` with the flicker applied at 12 samples per period, between renders linearly."""
        if self.flicker is None:
            return frames, times
        from rgbde.synth.intensity import interpolated_luminance

        spacing = self.flicker.sample_spacing_s() * US_PER_S
        t0, t1 = int(times[0]), int(times[-1])
        grid = np.rint(np.linspace(t0, t1, int(math.ceil((t1 - t0) / spacing)) + 1)).astype(np.int64)
        samples = np.unique(np.concatenate([times, grid]))
        lum = dict(zip((int(t) for t in times), frames))
        out = [interpolated_luminance(lum, times, int(t)) * np.float32(self.flicker.gain(t * S_PER_US))
               for t in samples]
        return out, samples

    def hot_pixel_params(self, size: int, camera) -> dict:
        if not self.hot_pixels:
            return {}
        n = int(round(self.hot_pixels * size * size / (camera.width * camera.height)))
        return {"hot_pixels": n, "hot_pixel_rate_hz": self.hot_pixel_rate_hz}

    def info(self) -> dict:
        return {"hand": float(self.hand is not None), "distractor": float(self.distractor is not None),
                "flicker": 0.0 if self.flicker is None else float(self.flicker.flicker_depth),
                "mismatch": self.mismatch_std}


def _draw_effects(rng: np.random.Generator, cfg: EventDataConfig, ctx, change: PoseChange) -> _SampleEffects:
    """The effects of one sample (fixed draw order; only called when ``cfg.realistic``)."""
    from rgbde.synth.distractor import Distractor, rectangle_mesh
    from rgbde.synth.hand import Hand, draw_grasp
    from rgbde.synth.lighting import Lighting

    fx = _SampleEffects()
    u = rng.uniform(size=3)
    if u[0] < cfg.hand_prob:
        fx.hand = Hand(draw_grasp(rng, change.T_cam_obj, 0.5 * ctx.object_model.diameter_m))
    if u[1] < cfg.distractor_prob:
        depth = float(rng.uniform(change.distance_m + 0.15, cfg.background_distance_min_m - 0.05))
        speed = float(rng.uniform(*cfg.distractor_speed_m_s)) * (1.0 if rng.uniform() < 0.5 else -1.0)
        width = float(rng.uniform(0.15, 0.5))
        # Its edge crosses the object's line of sight during the window.
        x_mid = float(rng.uniform(-0.5, 0.5)) * width
        t_mid = 0.5 * cfg.window_us * S_PER_US
        photo = ctx.photos[int(rng.integers(len(ctx.photos)))]
        fx.distractor = Distractor(t_mid, x_mid, speed, float(rng.uniform(-0.1, 0.1)), depth, width, 1.7)
        fx.distractor_mesh = rectangle_mesh(width, 1.7, photo)
    if u[2] < cfg.flicker_prob:
        fx.flicker = Lighting(flicker_hz=float(rng.choice([100.0, 120.0])),
                              flicker_depth=float(rng.uniform(0.0, cfg.flicker_depth_max)),
                              flicker_phase=float(rng.uniform(0.0, 2 * math.pi)))
    if cfg.mismatch_std_max > 0:
        fx.mismatch_std = float(rng.uniform(0.0, cfg.mismatch_std_max))
    if cfg.refractory_us_max > 0:
        fx.refractory_us = int(rng.integers(0, int(cfg.refractory_us_max) + 1))
    fx.hot_pixels, fx.hot_pixel_rate_hz = int(cfg.hot_pixels), float(cfg.hot_pixel_rate_hz)
    return fx

