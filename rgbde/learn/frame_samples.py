"""RGB-D training pairs for the frame network, as Garon et al. (ECCV 2018) made them.

A sample is a pair of 4-channel crops and the pose delta between them:

- **A**, the *render*: the object alone at the prior pose ``T_prior``, fixed
  light, no background, rendered directly into the crop of the prior pose;
- **B**, the *observation*: the object at the perturbed pose ``T_next =
  apply_delta(T_prior, t_d, rotvec_d)`` with a random light over a background
  photo, seen through the **same** crop (the tracker crops the new frame around
  its previous estimate), then degraded like a Kinect frame: hand-like
  occluders, HSV jitter, Gaussian blur and noise, depth downsampling, and
  with some probability one channel group hidden;
- **label**: ``(t_d / trans_range_m, rotvec_d / rot_range_rad)`` (6,), the
  delta of ``rgbde.geometry.delta`` normalised for a tanh output.

Channels (both A and B), (4, S, S) float16: ``R, G, B`` in [0, 1] (uint8 / 255)
and the **relative depth** ``depth - z_prior`` [m], where ``z_prior`` is the
camera z of the object origin at the prior pose; pixels without depth hold
``MISSING_DEPTH_M``. Garon's code uses 5 m (5000 mm) for missing depth; we use
1 m: it still lies beyond every relative depth a crop sees of the object
(+-0.09 m for the duck), of an occluder, or of a background up to 1 m behind
the object, while a 5 m constant would make the per-channel standard deviation
(mostly empty pixels in A) so large that the object's relief shrinks to a few
hundredths of a unit after normalisation. Relative depths are clipped to
``[-MISSING_DEPTH_M, MISSING_DEPTH_M]``.

The same preprocessing serves the tracker at run time:
``frame_input_from_observation`` renders A at the prior and crops B out of a
real (or simulated) RGB-D frame with ``crop_resize`` (linear for RGB, nearest
for depth) and the same ``to_network_input``; rendering B straight into the
crop (training) equals cropping a full render (``CropWindow.camera``).

Randomness: every draw comes from the ``rng`` argument, in a fixed order, so the
same seed gives the same sample. Units: metres, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rgbde.errors import InputError, check_shape
from rgbde.geometry import apply_delta, box_crop, crop_resize, delta_between, make_pose
from rgbde.geometry.conventions import deg_from_rad, rad_from_deg
from rgbde.geometry.crop import CropWindow

#: Relative depth [m] given to pixels with no depth measurement (see module docstring).
MISSING_DEPTH_M = 1.0

#: Light of image A: the renderer's headlight with half ambient, half diffuse.
RENDER_LIGHT_DIR = (0.0, 0.0, -1.0)
RENDER_AMBIENT_RATIO = 0.5


@dataclass(frozen=True)
class FrameDataConfig:
    """How RGB-D training pairs are drawn (defaults: the paper / Garon et al.).

    Attributes:
        input_size: side S of both network inputs [px] (paper: 184).
        trans_range_m: largest translation delta [m]; label 1.0 per axis
            (Garon: 2 cm, the motion the net can recover between frames).
        rot_range_rad: largest rotation delta [rad]; label 1.0 per axis. Garon's
            papers use 15-20 deg; we take 20 deg, the upper end, so that a
            fast rotation between frames is still inside the label range
            (the registry's ``frame`` kind uses the same ranges).
        radius_range_m: distance of the viewpoint from the object [m], uniform.
            Garon sampled viewpoints on a sphere of about 0.8-1.4 m; the
            paper tracks objects 0.45-0.8 m from the Kinect (and our
            synthetic sequences at 0.6 m), so we draw U(0.4, 1.0) m: it covers
            the tracking distances with a margin on each side for drift. The
            crop is scale-normalised (side = object width at its depth), so
            distance mainly changes resolution and perspective.
        background_gap_m: the background plane lies this far behind the back of
            the object (its origin depth + half the width + the largest
            delta), uniform [m].
        ambient_range: ambient/diffuse ratio of B's light, uniform.
        light_cone_rad: B's light direction is uniform in this cone around the
            headlight [rad].
        occluder_prob: probability of a hand-like occluder in B (Garon: 0.75
            with real hand images; we draw synthetic skin-coloured blobs).
        hsv_prob, hue_jitter_deg, sat_jitter, val_jitter: HSV jitter of B
            (probability, hue shift +-deg, saturation and value factors 1 +- x).
        blur_prob, blur_sigma_max_px: Gaussian blur of B's colour (sigma in
            pixels at S = 184, scaled with S).
        rgb_noise_max, depth_noise_max_m: Gaussian noise std of B, drawn
            U(0, max) per sample (colour in [0, 1] units, depth in metres).
        noise_prob: probability of each noise.
        depth_downsample_prob, depth_downsample_max: B's depth is resampled
            through a grid coarser by a factor U(1, max) (nearest), like the
            Kinect's lower-resolution depth camera registered to colour.
        edge_dropout_prob: probability of losing depth along silhouettes
            (Kinect's missing pixels at depth edges).
        channel_hide_prob: probability of hiding B's colour (set to 0) or its
            depth (set missing), each half the time (Garon: 0.25).
        hand3d_prob: probability of a 3D hand (``rgbde.synth.hand``) grasping the
            object in B, rendered with it in colour and depth (it then replaces
            the 2D occluder). The real-world effects below are off by default and
            draw nothing then, so older configs give the same samples.
        rolling_shutter_prob, readout_s, frame_interval_s: B's rows seen at their
            own times over a ``readout_s`` readout, the delta taken as the motion
            over ``frame_interval_s`` (the tracker's frame period) continued at
            constant velocity.
        depth_offset_max_s: B's depth rendered ``U(-max, max)`` seconds off the
            colour's time (the depth camera's own timing).
        depth_artifacts_prob: probability of the depth camera's parallax holes,
            flying pixels, dark and grazing dropouts (``rgbde.synth.depth_artifacts``)
            in B, before the augmentations above.
    """

    input_size: int = 184
    trans_range_m: float = 0.02
    rot_range_rad: float = float(rad_from_deg(20.0))
    radius_range_m: tuple[float, float] = (0.4, 1.0)
    background_gap_m: tuple[float, float] = (0.05, 0.8)
    ambient_range: tuple[float, float] = (0.2, 0.9)
    light_cone_rad: float = float(rad_from_deg(60.0))
    occluder_prob: float = 0.5
    hsv_prob: float = 0.5
    hue_jitter_deg: float = 5.0
    sat_jitter: float = 0.15
    val_jitter: float = 0.2
    blur_prob: float = 0.4
    blur_sigma_max_px: float = 1.5
    noise_prob: float = 0.95
    rgb_noise_max: float = 0.03
    depth_noise_max_m: float = 0.003
    depth_downsample_prob: float = 0.7
    depth_downsample_max: float = 2.5
    edge_dropout_prob: float = 0.5
    channel_hide_prob: float = 0.25
    hand3d_prob: float = 0.0
    rolling_shutter_prob: float = 0.0
    readout_s: float = 0.02
    frame_interval_s: float = 1.0 / 30.0
    depth_offset_max_s: float = 0.0
    depth_artifacts_prob: float = 0.0

    def __post_init__(self):
        if int(self.input_size) < 32:
            raise InputError("input_size", f"must be at least 32 px, got {self.input_size}")
        if not self.trans_range_m > 0 or not self.rot_range_rad > 0:
            raise InputError("trans_range_m/rot_range_rad", "ranges must be positive")
        lo, hi = self.radius_range_m
        if not 0 < lo <= hi:
            raise InputError("radius_range_m", f"need 0 < min <= max, got {self.radius_range_m}")
        object.__setattr__(self, "input_size", int(self.input_size))
        for name in ("hand3d_prob", "rolling_shutter_prob", "depth_artifacts_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(name, f"must be a probability in [0, 1], got {getattr(self, name)}")
        if not (self.readout_s >= 0 and self.frame_interval_s > 0 and self.depth_offset_max_s >= 0):
            raise InputError("readout_s/frame_interval_s/depth_offset_max_s", "need readout >= 0, interval > 0, "
                             "offset >= 0")
        for name in ("radius_range_m", "background_gap_m", "ambient_range"):
            object.__setattr__(self, name, tuple(float(x) for x in getattr(self, name)))


    @property
    def realistic(self) -> bool:
        """Whether any real-world effect is on (their draws happen only then)."""
        return bool(self.hand3d_prob or self.rolling_shutter_prob or self.depth_offset_max_s
                    or self.depth_artifacts_prob)


# ------------------------------------------------------------------ pose sampling


def uniform_directions(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Unit vectors uniform on the sphere, (3,) or (n, 3).

    As Garon et al. and the paper: theta ~ U(-pi, pi), phi = arccos(2x - 1),
    x ~ U(0, 1).
    """
    shape = () if n is None else (int(n),)
    theta = rng.uniform(-math.pi, math.pi, size=shape)
    phi = np.arccos(2.0 * rng.uniform(0.0, 1.0, size=shape) - 1.0)
    return np.stack([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)], axis=-1)


def sample_delta(rng: np.random.Generator, cfg: FrameDataConfig) -> tuple[np.ndarray, np.ndarray]:
    """A random delta: uniform directions, magnitudes U(0, range).

    Returns ``(t_d (3,) [m], rotvec_d (3,) [rad])``; ``|t_d| <= trans_range_m``
    and ``|rotvec_d| <= rot_range_rad``, so the normalised label is in [-1, 1].
    """
    t_dir = uniform_directions(rng)
    t_mag = rng.uniform(0.0, cfg.trans_range_m)
    r_dir = uniform_directions(rng)
    r_mag = rng.uniform(0.0, cfg.rot_range_rad)
    return t_dir * t_mag, r_dir * r_mag


def sample_prior_pose(rng: np.random.Generator, cfg: FrameDataConfig) -> np.ndarray:
    """``T_cam_obj`` (4, 4) of a random viewpoint on the sphere around the object.

    The camera sits at distance r ~ U(radius_range_m) in a direction uniform on
    the object's sphere, looks at the object origin (which is therefore on the
    optical axis, at z = r) and is rolled by U(-pi, pi) about its axis: the
    object's orientation in the camera frame is then uniform over rotations.
    """
    view_dir = uniform_directions(rng)  # camera centre direction, object frame
    radius = rng.uniform(*cfg.radius_range_m)
    roll = rng.uniform(-math.pi, math.pi)
    # Camera axes in the object frame: z looks from the camera to the origin.
    z = -view_dir
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll), math.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    R_obj_cam = np.stack([x, y, z], axis=1)
    return make_pose(R_obj_cam.T, np.array([0.0, 0.0, radius]))


def normalise_label(t_d: np.ndarray, rotvec_d: np.ndarray, cfg) -> np.ndarray:
    """Delta -> label (..., 6) float32: ``(t_d / trans_range_m, rotvec_d / rot_range_rad)``."""
    t = np.asarray(t_d, dtype=np.float64) / cfg.trans_range_m
    r = np.asarray(rotvec_d, dtype=np.float64) / cfg.rot_range_rad
    return np.concatenate([t, r], axis=-1).astype(np.float32)


def denormalise_label(label: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Label (..., 6) -> ``(t_d (..., 3) [m], rotvec_d (..., 3) [rad])``, float64."""
    label = np.asarray(label, dtype=np.float64)
    check_shape("label", label, (..., 6))
    return label[..., :3] * cfg.trans_range_m, label[..., 3:] * cfg.rot_range_rad


# ------------------------------------------------------------ shared preprocessing


def to_network_input(rgb: np.ndarray, depth_m: np.ndarray, z_ref_m: float) -> np.ndarray:
    """One crop -> network input (4, S, S) float16.

    Args:
        rgb: (S, S, 3) uint8, or float in [0, 1].
        depth_m: (S, S) camera z [m], 0 where missing.
        z_ref_m: camera z of the object origin at the prior pose [m].

    Returns:
        channels R, G, B in [0, 1] and ``depth - z_ref`` [m] (missing:
        ``MISSING_DEPTH_M``; clipped to +-``MISSING_DEPTH_M``).
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth_m, dtype=np.float32)
    check_shape("rgb", rgb, (None, None, 3))
    check_shape("depth_m", depth, rgb.shape[:2])
    colour = rgb.astype(np.float32) / 255.0 if rgb.dtype == np.uint8 else np.clip(rgb.astype(np.float32), 0.0, 1.0)
    rel = np.where(depth > 0, depth - np.float32(z_ref_m), np.float32(MISSING_DEPTH_M))
    rel = np.clip(rel, -MISSING_DEPTH_M, MISSING_DEPTH_M)
    out = np.empty((4,) + depth.shape, dtype=np.float16)
    out[:3] = np.moveaxis(colour, -1, 0)
    out[3] = rel
    return out


def prior_window(camera, T_prior: np.ndarray, ctx) -> CropWindow:
    """The crop of the prior pose: a square of the object's width at its origin."""
    return box_crop(camera, T_prior, ctx.object_model.diameter_m)


def render_input(ctx, camera, T_prior: np.ndarray, size: int, window: CropWindow | None = None):
    """Image A: the object alone at ``T_prior``, fixed light, rendered into the crop.

    Returns the ``RenderResult`` (rgb, depth, mask), (size, size).
    """
    if window is None:
        window = prior_window(camera, T_prior, ctx)
    return ctx.renderer.render_crop(
        ctx.mesh, T_prior, camera, window, int(size),
        light_dir=RENDER_LIGHT_DIR, ambient_ratio=RENDER_AMBIENT_RATIO,
    )


def frame_input_from_observation(rgb: np.ndarray, depth_m: np.ndarray, camera, T_prior: np.ndarray, ctx,
                                 size: int) -> tuple[np.ndarray, np.ndarray]:
    """The tracker's network inputs for one RGB-D frame and a prior pose.

    Args:
        rgb: (H, W, 3) uint8 colour frame (RGB order) of ``camera``.
        depth_m: (H, W) float depth [m] registered to the colour camera, 0 = missing.
        camera: the colour camera (its pinhole part is what the renderer uses;
            pass undistorted frames).
        T_prior: (4, 4) ``T_rgb_obj`` prior estimate.
        ctx: a ``GenerationContext`` (renderer and object).
        size: network input side S [px].

    Returns:
        ``(a, b)``, each (4, S, S) float16 as in ``to_network_input``.
    """
    T_prior = np.asarray(T_prior, dtype=np.float64)
    check_shape("T_prior", T_prior, (4, 4))
    check_shape("rgb", np.asarray(rgb), (camera.height, camera.width, 3))
    check_shape("depth_m", np.asarray(depth_m), (camera.height, camera.width))
    window = prior_window(camera, T_prior, ctx)
    z_ref = float(T_prior[2, 3])
    ren = render_input(ctx, camera, T_prior, size, window)
    a = to_network_input(ren.rgb, ren.depth, z_ref)
    rgb_crop = crop_resize(np.asarray(rgb, dtype=np.uint8), window, int(size), interpolation="linear")
    depth_crop = crop_resize(np.asarray(depth_m, dtype=np.float32), window, int(size), interpolation="nearest")
    b = to_network_input(rgb_crop, depth_crop, z_ref)
    return a, b


# ------------------------------------------------------------------ observation B


def _background(rng: np.random.Generator, ctx, size: int, distance_m: float):
    """A random photo patch (random sub-window, flip) on a plane at ``distance_m``."""
    import cv2

    from rgbde.render import Background

    photo = ctx.photos[int(rng.integers(len(ctx.photos)))]
    h, w = photo.shape[:2]
    frac = rng.uniform(0.3, 1.0)
    side = max(8, int(frac * min(h, w)))
    top = int(rng.integers(0, h - side + 1))
    left = int(rng.integers(0, w - side + 1))
    patch = photo[top:top + side, left:left + side]
    if rng.uniform() < 0.5:
        patch = patch[:, ::-1]
    patch = cv2.resize(np.ascontiguousarray(patch), (size, size), interpolation=cv2.INTER_AREA)
    return Background(patch, distance_m)


def _random_light(rng: np.random.Generator, cfg: FrameDataConfig) -> np.ndarray:
    """A direction uniform (in solid angle) in the cone around the headlight (-z)."""
    cos_max = math.cos(cfg.light_cone_rad)
    cos_t = rng.uniform(cos_max, 1.0)
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    az = rng.uniform(-math.pi, math.pi)
    return np.array([sin_t * math.cos(az), sin_t * math.sin(az), -cos_t])


def render_observation(rng: np.random.Generator, cfg: FrameDataConfig, ctx, camera, T_prior: np.ndarray,
                       T_next: np.ndarray, window: CropWindow, effects: "_PairEffects | None" = None):
    """Image B before degradation: the object at ``T_next`` over a photo, random light.

    Rendered through the prior's ``window`` at ``cfg.input_size``. Returns a
    ``RenderResult`` (rgb uint8, depth [m], mask of the object). ``effects``
    adds the real-world effects drawn for this pair.
    """
    size = cfg.input_size
    z_back = float(T_prior[2, 3]) + 0.5 * ctx.object_model.diameter_m + cfg.trans_range_m
    distance = z_back + rng.uniform(*cfg.background_gap_m)
    background = _background(rng, ctx, size, distance)
    light = _random_light(rng, cfg)
    ambient = rng.uniform(*cfg.ambient_range)

    def render(T, extras=()):
        return ctx.renderer.render_crop(ctx.mesh, T, camera, window, size, light_dir=light,
                                        ambient_ratio=float(ambient), background=background, extras=extras)

    if effects is None:
        return render(T_next)
    return effects.observe(render, cfg, camera, window)


@dataclass
class _PairEffects:
    """One pair's draws of the real-world effects and how B is rendered with them."""

    T_prior: np.ndarray
    t_d: np.ndarray
    rotvec_d: np.ndarray
    hand: object = None  # rgbde.synth.hand.Hand
    readout_s: float = 0.0  # 0: global shutter
    depth_offset_s: float = 0.0
    artifacts: object = None  # rgbde.synth.depth_artifacts.DepthArtifacts
    rng: np.random.Generator | None = None

    def pose_at(self, s: float) -> np.ndarray:
        """The pose at fraction ``s`` of the delta (1 = ``T_next``; beyond 1: the motion continued)."""
        return apply_delta(self.T_prior, s * self.t_d, s * self.rotvec_d)

    def extras(self, T: np.ndarray) -> list:
        return [] if self.hand is None else self.hand.extras(T)

    def observe(self, render, cfg: FrameDataConfig, camera, window: CropWindow):
        from rgbde.render.renderer import RenderResult
        from rgbde.synth.depth_artifacts import T_depth_rgb, apply_depth_artifacts
        from rgbde.synth.intensity import luminance

        T_next = self.pose_at(1.0)
        main = render(T_next, self.extras(T_next))
        rgb, depth = main.rgb, main.depth
        size = cfg.input_size
        if self.readout_s > 0:
            rgb = rgb.copy()
            edges = np.rint(np.linspace(0, size, 5)).astype(int)  # four bands over the crop
            for a, b in zip(edges[:-1], edges[1:]):
                row = window.top + 0.5 * (a + b) * window.side / size  # image row of the band's middle
                dt = ((row + 0.5) / camera.height - 0.5) * self.readout_s
                T = self.pose_at(1.0 + dt / cfg.frame_interval_s)
                rgb[a:b] = render(T, self.extras(T)).rgb[a:b]
        s_depth = 1.0 + self.depth_offset_s / cfg.frame_interval_s
        T_depth = T_next
        if self.depth_offset_s != 0:
            T_depth = self.pose_at(s_depth)
            depth = render(T_depth, self.extras(T_depth)).depth
        if self.artifacts is not None:
            T_dep = T_depth_rgb(self.artifacts)
            seen = render(T_dep @ T_depth, [(m, T_dep @ T) for m, T in self.extras(T_depth)]).depth
            depth = apply_depth_artifacts(depth, depth, luminance(rgb), window.camera(camera, size), self.rng,
                                          self.artifacts, depth_seen=seen)
        return RenderResult(rgb=rgb, depth=depth, mask=main.mask)


def _draw_pair_effects(rng: np.random.Generator, cfg: FrameDataConfig, ctx, T_prior, t_d, rotvec_d,
                       T_next) -> _PairEffects:
    """The effects of one pair (fixed draw order; only called when ``cfg.realistic``)."""
    from rgbde.synth.depth_artifacts import DepthArtifacts
    from rgbde.synth.hand import Hand, draw_grasp

    fx = _PairEffects(T_prior, np.asarray(t_d, float), np.asarray(rotvec_d, float), rng=rng)
    u = rng.uniform(size=3)
    if u[0] < cfg.hand3d_prob:
        fx.hand = Hand(draw_grasp(rng, T_next, 0.5 * ctx.object_model.diameter_m))
    if u[1] < cfg.rolling_shutter_prob:
        fx.readout_s = cfg.readout_s
    fx.depth_offset_s = float(rng.uniform(-cfg.depth_offset_max_s, cfg.depth_offset_max_s))  # 0 when max is 0
    if u[2] < cfg.depth_artifacts_prob:
        fx.artifacts = DepthArtifacts(parallax=True, flying_prob=float(rng.uniform(0.0, 0.5)),
                                      dark_level=float(rng.uniform(0.0, 0.1)),
                                      grazing_deg=float(rng.uniform(70.0, 85.0)))
    return fx


def _hand_occluder(rng: np.random.Generator, size: int, z_front_m: float):
    """A hand-like blob: a palm ellipse and 0-4 finger ellipses, skin colour, a depth plane.

    Returns ``(mask (S, S) bool, rgb (S, S, 3) float32 [0, 1], depth (S, S) [m])``.
    """
    import cv2

    mask = np.zeros((size, size), dtype=np.uint8)
    # Palm centre anywhere around the crop, biased outward so that it covers
    # part of the object but rarely all of it.
    ang = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(0.25, 0.7) * size
    cx, cy = size / 2 + dist * math.cos(ang), size / 2 + dist * math.sin(ang)
    ax = rng.uniform(0.12, 0.3) * size
    ay = ax * rng.uniform(0.6, 1.0)
    rot = rng.uniform(0, 180)
    cv2.ellipse(mask, (int(cx), int(cy)), (int(ax), int(ay)), rot, 0, 360, 1, -1)
    for _ in range(int(rng.integers(0, 5))):
        fa = rng.uniform(-math.pi, math.pi)
        length = rng.uniform(0.15, 0.35) * size
        width = rng.uniform(0.025, 0.05) * size
        fx, fy = cx + (ax + 0.4 * length) * math.cos(fa), cy + (ay + 0.4 * length) * math.sin(fa)
        cv2.ellipse(mask, (int(fx), int(fy)), (int(length / 2), int(width)), float(deg_from_rad(fa)), 0, 360, 1, -1)
    # Skin tone in HSV (OpenCV: H in [0, 180)), with a shading gradient.
    hsv = np.array([[[rng.uniform(3, 14), rng.uniform(50, 150), rng.uniform(80, 240)]]], dtype=np.float32)
    base = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32) / 255.0
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    g = rng.uniform(-0.3, 0.3, size=2).astype(np.float32)
    shade = 1.0 + g[0] * (xx - 0.5) + g[1] * (yy - 0.5)
    rgb = np.clip(base[None, None, :] * shade[..., None], 0.0, 1.0)
    # A slightly tilted depth plane in front of the object.
    tilt = rng.uniform(-0.05, 0.05, size=2)
    depth = (z_front_m + tilt[0] * (xx - 0.5) + tilt[1] * (yy - 0.5)).astype(np.float32)
    return mask.astype(bool), rgb, depth


def degrade_observation(rng: np.random.Generator, cfg: FrameDataConfig, rgb: np.ndarray, depth_m: np.ndarray,
                        z_obj_m: float, radius_m: float, *, occluder: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Garon's augmentations of B, applied in the crop.

    Args:
        rgb: (S, S, 3) uint8; depth_m: (S, S) [m], 0 = missing (not modified).
        z_obj_m: depth of the object origin [m]; radius_m: half its width [m].
        occluder: False leaves out the 2D hand-like occluder and its draws (B has a 3D hand).

    Returns ``(rgb (S, S, 3) float32 in [0, 1], depth (S, S) float32 [m], 0 = missing)``.
    """
    import cv2

    size = rgb.shape[0]
    colour = rgb.astype(np.float32) / 255.0
    depth = np.array(depth_m, dtype=np.float32, copy=True)

    # Hand-like occluder in front of the object.
    if occluder and rng.uniform() < cfg.occluder_prob:
        z_front = z_obj_m - radius_m - rng.uniform(0.0, 0.25)
        z_front = max(z_front, 0.1)
        occ, occ_rgb, occ_depth = _hand_occluder(rng, size, z_front)
        colour[occ] = occ_rgb[occ]
        depth[occ] = occ_depth[occ]

    # HSV jitter (OpenCV float HSV: H in degrees [0, 360), S and V in [0, 1]).
    if rng.uniform() < cfg.hsv_prob:
        dh = rng.uniform(-cfg.hue_jitter_deg, cfg.hue_jitter_deg)
        fs = 1.0 + rng.uniform(-cfg.sat_jitter, cfg.sat_jitter)
        fv = 1.0 + rng.uniform(-cfg.val_jitter, cfg.val_jitter)
        hsv = cv2.cvtColor(colour, cv2.COLOR_RGB2HSV)
        hsv[..., 0] = np.mod(hsv[..., 0] + dh, 360.0)
        hsv[..., 1] = np.clip(hsv[..., 1] * fs, 0.0, 1.0)
        hsv[..., 2] = np.clip(hsv[..., 2] * fv, 0.0, 1.0)
        colour = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)

    # Gaussian blur of the colour (motion / defocus).
    if rng.uniform() < cfg.blur_prob:
        sigma = rng.uniform(0.3, cfg.blur_sigma_max_px) * size / 184.0
        colour = cv2.GaussianBlur(colour, (0, 0), sigmaX=max(sigma, 0.1))

    # Depth: lower-resolution sensor resampled to the colour grid (nearest).
    if rng.uniform() < cfg.depth_downsample_prob:
        factor = rng.uniform(1.0, cfg.depth_downsample_max)
        small = max(8, int(round(size / factor)))
        depth = cv2.resize(cv2.resize(depth, (small, small), interpolation=cv2.INTER_NEAREST),
                           (size, size), interpolation=cv2.INTER_NEAREST)

    # Missing depth along silhouettes (large depth jumps).
    if rng.uniform() < cfg.edge_dropout_prob:
        gy, gx = np.gradient(depth)
        edges = (np.abs(gx) + np.abs(gy)) > 0.03
        edges = cv2.dilate(edges.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        drop = edges & (rng.uniform(size=edges.shape) < rng.uniform(0.2, 0.8))
        depth[drop] = 0.0

    # Gaussian noise.
    if rng.uniform() < cfg.noise_prob:
        std = rng.uniform(0.0, cfg.rgb_noise_max)
        colour = np.clip(colour + rng.normal(0.0, std, size=colour.shape).astype(np.float32), 0.0, 1.0)
    if rng.uniform() < cfg.noise_prob:
        std = rng.uniform(0.0, cfg.depth_noise_max_m)
        valid = depth > 0
        depth[valid] += rng.normal(0.0, std, size=int(valid.sum())).astype(np.float32)

    # Channel hiding: no colour (zeros) or no depth (all missing).
    if rng.uniform() < cfg.channel_hide_prob:
        if rng.uniform() < 0.5:
            colour[:] = 0.0
        else:
            depth[:] = 0.0
    return colour, depth


# ------------------------------------------------------------------ the sample


@dataclass(frozen=True, eq=False)
class FramePair:
    """Everything behind one sample (for tests and inspection).

    Attributes:
        T_prior, T_next: (4, 4) poses in the camera frame.
        t_d, rotvec_d: (3,) delta [m], [rad].
        window: the prior's crop.
        render: A's ``RenderResult``; observation: B's before degradation.
        a, b: (4, S, S) float16 network inputs; label: (6,) float32.
    """

    T_prior: np.ndarray
    T_next: np.ndarray
    t_d: np.ndarray
    rotvec_d: np.ndarray
    window: CropWindow
    render: object
    observation: object
    a: np.ndarray
    b: np.ndarray
    label: np.ndarray


def make_frame_pair(rng: np.random.Generator, cfg: FrameDataConfig, ctx, *, T_prior: np.ndarray | None = None,
                    delta: tuple[np.ndarray, np.ndarray] | None = None, degrade: bool = True) -> FramePair:
    """Draw (or take) a prior pose and a delta, render A and B, degrade B.

    ``T_prior`` and ``delta`` default to ``sample_prior_pose`` / ``sample_delta``;
    ``degrade=False`` skips ``degrade_observation`` (B is then the clean render).
    """
    camera = ctx.rgb_camera
    if T_prior is None:
        T_prior = sample_prior_pose(rng, cfg)
    T_prior = np.asarray(T_prior, dtype=np.float64)
    t_d, rotvec_d = sample_delta(rng, cfg) if delta is None else (np.asarray(delta[0], float), np.asarray(delta[1], float))
    T_next = apply_delta(T_prior, t_d, rotvec_d)
    window = prior_window(camera, T_prior, ctx)
    z_ref = float(T_prior[2, 3])
    ren = render_input(ctx, camera, T_prior, cfg.input_size, window)
    effects = _draw_pair_effects(rng, cfg, ctx, T_prior, t_d, rotvec_d, T_next) if cfg.realistic else None
    obs = render_observation(rng, cfg, ctx, camera, T_prior, T_next, window, effects)
    if degrade:
        colour, depth = degrade_observation(rng, cfg, obs.rgb, obs.depth, float(T_next[2, 3]),
                                            0.5 * ctx.object_model.diameter_m,
                                            occluder=effects is None or effects.hand is None)
    else:
        colour, depth = obs.rgb, obs.depth
    # The label is the delta as delta_between recovers it (rotation vector with
    # angle in [0, pi]); it equals (t_d, rotvec_d) for angles below pi.
    t_lab, r_lab = delta_between(T_prior, T_next)
    return FramePair(
        T_prior=T_prior, T_next=T_next, t_d=t_lab, rotvec_d=r_lab, window=window, render=ren, observation=obs,
        a=to_network_input(ren.rgb, ren.depth, z_ref), b=to_network_input(colour, depth, z_ref),
        label=normalise_label(t_lab, r_lab, cfg),
    )


def generate_frame_sample(rng: np.random.Generator, cfg: FrameDataConfig, ctx) -> dict:
    """One training sample for the registry's ``frame`` kind.

    Returns ``{"a": (4, S, S) float16, "b": (4, S, S) float16, "label": (6,) float32}``,
    label in [-1, 1]. Deterministic given the generator's state.
    """
    pair = make_frame_pair(rng, cfg, ctx)
    return {"a": pair.a, "b": pair.b, "label": pair.label}
