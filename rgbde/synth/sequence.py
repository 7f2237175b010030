"""Rendered RGB-D-E sequences with known truth: frames, events, APS, poses.

The default object moves along a smooth random trajectory in front of the
default rig (``rgbde.rig``), over a background photo on a plane orthogonal to
each camera's optical axis (each camera sees its own plane at the same distance:
with the default rig's 2 deg toe-in the two planes differ by under 2 deg). The
background is static, so it makes no events, unless ``background_sway_px_s``
sways it horizontally (a hand-held rig or moving clutter): then it fires
events everywhere and the render times also bound its motion to half a pixel. RGB and depth are
rendered at the frame rate; the event camera's view is rendered often enough
that the object moves at most half a pixel between renders (ESIM's flow rule,
``motion_sample_times``) and turned into events by ``rgbde.events.simulator``,
with the paper's DAVIS noise added. Depth is ideal or, with ``kinect_depth``,
goes through the Kinect-like sensor model and then (``depth_calibrated``, the
default) the correction a depth calibration of that sensor finds, as a calibrated
rig's recordings are converted.
Everything is streamed into an HDF5 sequence (bounded memory) and is
deterministic by seed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from rgbde.assets import background_photo, background_photos, load_object
from rgbde.geometry import compose
from rgbde.geometry.conventions import US_PER_S, s_from_us
from rgbde.rig import Rig, default_rig
from rgbde.synth.intensity import interpolated_luminance, luminance  # noqa: F401 (luminance: public here too)
from rgbde.synth.kinect_depth import KinectDepthModel, calibrated_correction
from rgbde.synth.realism import CLEAN, RealismConfig
from rgbde.synth.trajectory import motion_trajectory, random_trajectory


@dataclass(frozen=True)
class SequenceConfig:
    """What to simulate. Units: seconds, metres, degrees per second, Hz."""

    seconds: float = 1.0
    seed: int = 0
    fps: float = 30.0
    motion: str = "custom"  # a name in rgbde.synth.trajectory.MOTIONS, or "custom" (the two speeds below)
    distance_m: float = 0.6
    max_speed_m_s: float = 0.3
    max_angular_speed_deg_s: float = 90.0
    background_distance_m: float = 1.2
    ambient_ratio: float = 0.5
    contrast_threshold: float = 0.18
    noise: bool = True
    rgb_scale: float = 1.0  # 0.5 renders the colour camera at 640x360
    exposure_s: float = 0.0  # RGB motion blur: sub-frame renders averaged over this exposure
    blur_subframes: int = 5
    kinect_depth: bool = False  # bias, distance-dependent noise, holes at edges, mm quantisation
    # With kinect_depth: remove the bias a depth calibration of the sensor finds
    # (paper section 3.2; rgbde.synth.kinect_depth.calibrated_correction), as a
    # calibrated rig's conversion does. False keeps an uncalibrated sensor's bias.
    depth_calibrated: bool = True
    background_sway_px_s: float = 0.0  # peak speed of a swaying background [event-camera px/s]; 0 = static
    background_sway_period_s: float = 2.0  # period of the sway (horizontal, sinusoidal) [s]
    realism: RealismConfig = CLEAN  # effects of real hand-held recordings (rgbde.synth.realism)


def background_offset_px(config: SequenceConfig, t_us) -> np.ndarray:
    """Horizontal shift [event-camera px] of the swaying background at ``t_us``: ``A sin(2 pi t / T)``.

    The amplitude is chosen so that the peak speed is ``background_sway_px_s``:
    ``A = v T / (2 pi)`` (a hand-held camera's sway, or clutter moving behind the object).
    """
    if config.background_sway_px_s <= 0:
        return np.zeros(np.shape(t_us))
    period = float(config.background_sway_period_s)
    amp = config.background_sway_px_s * period / (2.0 * np.pi)
    return amp * np.sin(2.0 * np.pi * s_from_us(t_us) / period)


def _background_at(photo: np.ndarray, config: SequenceConfig, t_us: int, sensor_width_px: int, distance_m: float):
    """The background plane at ``t_us``: the photo shifted by the sway (sub-pixel, mirrored at its edges)."""
    import cv2

    from rgbde.render import Background

    if config.background_sway_px_s <= 0:
        return Background(photo, distance_m)
    shift = float(background_offset_px(config, t_us)) * photo.shape[1] / float(sensor_width_px)
    M = np.array([[1.0, 0.0, shift], [0.0, 1.0, 0.0]])
    moved = cv2.warpAffine(photo, M, (photo.shape[1], photo.shape[0]), flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REFLECT_101)
    return Background(moved, distance_m)


def _with_background_samples(times: np.ndarray, config: SequenceConfig, t0_us: int, t1_us: int,
                             max_px: float = 0.5) -> np.ndarray:
    """Add render times so that the swaying background moves at most ``max_px`` between renders too."""
    if config.background_sway_px_s <= 0:
        return times
    n = int(np.ceil(config.background_sway_px_s * s_from_us(t1_us - t0_us) / max_px))
    if n <= len(times) - 1:
        return times
    grid = np.rint(np.linspace(t0_us, t1_us, n + 1)).astype(np.int64)
    return np.unique(np.concatenate([times, grid]))


def motion_sample_times(poses_fn, camera, points_obj: np.ndarray, t0_us: int, t1_us: int, *,
                        max_px: float = 0.5, max_steps: int = 200, probes: int = 8) -> np.ndarray:
    """Sample times over ``[t0_us, t1_us]`` so no object point moves more than ``max_px`` between samples.

    ESIM's optical-flow rule, which suits rendered scenes: brightness changes at a
    silhouette are jumps that no time step makes small, but bounding the image
    motion bounds how far an edge moves between samples. The peak image speed is
    measured on ``probes`` sub-intervals from the projected ``points_obj`` (P, 3).

    Args:
        poses_fn: ``t_us (K,) -> T_cam_obj (K, 4, 4)`` in ``camera``'s frame.
        camera: the camera whose pixels bound the motion.

    Returns:
        (S,) int64 strictly increasing times from ``t0_us`` to ``t1_us`` inclusive.
    """
    from rgbde.geometry import transform_points

    probe_t = np.linspace(t0_us, t1_us, probes + 1)
    T = poses_fn(probe_t)
    px = camera.project(transform_points(T, points_obj[None]))  # (probes + 1, P, 2)
    step = np.linalg.norm(np.diff(px, axis=0), axis=-1)  # (probes, P)
    peak = np.nanmax(step, initial=0.0) * probes  # worst case: the fastest sub-interval all along
    n = int(np.clip(np.ceil(peak / max_px), 1, max_steps))
    n = min(n, int(t1_us - t0_us))
    return np.unique(np.rint(np.linspace(t0_us, t1_us, n + 1)).astype(np.int64))


def simulate_sequence(path: str | os.PathLike, config: SequenceConfig = SequenceConfig(), *,
                      rig: Rig | None = None, trajectory=None,
                      overwrite: bool = False, progress: bool = True, object_ref: str | None = None) -> Path:
    """Render and simulate a sequence into our HDF5 layout at ``path``; returns the path.

    The object is ``object_ref`` (``rgbde.assets.load_object``: an embedded name
    or a user's object folder; default: the duck); its name, diameter and mesh
    SHA-256 go into the sequence's metadata.

    Frame ``i`` is at ``t_i = round(i / fps)`` us; the events between frames
    ``i - 1`` and ``i`` are simulated with adaptive sampling, so the event
    stream is continuous; APS frames (grey, uint8) are the event camera's view
    at each frame time. Ground truth ``T_rgb_obj`` comes from the trajectory.

    ``config.realism`` adds the effects of real hand-held recordings
    (``rgbde.synth.realism``; ``CLEAN`` adds none and gives today's bytes):
    the metadata then holds the realism config, the hand's grasp and per-frame
    occluded fraction, the lighting, the passer-by, and, with a rig error,
    the true rig and event clock offset (the written cameras, extrinsic and
    event timestamps are the erroneous ones a user's files would hold).
    """
    from rgbde.events.bandwidth import PhotoreceptorLowPass
    from rgbde.events.noise import NoiseParams, add_white_noise
    from rgbde.events.simulator import EventSimulator
    from rgbde.io import H5SequenceWriter
    from rgbde.render import Background, Renderer
    from rgbde.synth.real_scene import RealScene

    rig = default_rig() if rig is None else rig
    rng = np.random.default_rng(config.seed)
    if trajectory is None and config.motion != "custom":
        trajectory = motion_trajectory(config.motion, config.seed, config.seconds, distance_m=config.distance_m)
    trajectory = trajectory or random_trajectory(
        config.seed,
        distance_m=config.distance_m,
        max_speed_m_s=config.max_speed_m_s,
        max_angular_speed_deg_s=config.max_angular_speed_deg_s,
    )
    depth_model = KinectDepthModel() if config.kinect_depth else None
    correction = calibrated_correction(depth_model) if depth_model is not None and config.depth_calibrated else None
    depth_rng = np.random.default_rng(np.random.SeedSequence(config.seed).spawn(3)[2])
    photo_name = background_photos()[rng.integers(len(background_photos()))]
    photo = background_photo(photo_name)
    background = Background(photo, config.background_distance_m)
    rgb_camera = rig.rgb_camera if config.rgb_scale == 1.0 else rig.rgb_camera.scaled(config.rgb_scale)
    ev_cam = rig.event_camera
    obj = load_object(object_ref)
    renderer = Renderer()
    realism = config.realism
    real = bool(realism.effects)
    scene = None
    if real:
        scene = RealScene(realism, config.seed, rig=rig, rgb_camera=rgb_camera, trajectory=trajectory, obj=obj,
                          renderer=renderer, photos=[background_photo(n) for n in background_photos()],
                          seconds=config.seconds)

    def background_at(t_us: int):
        if config.background_sway_px_s <= 0:
            return background
        return _background_at(photo, config, int(t_us), ev_cam.width, config.background_distance_m)

    def render_event_view(t_us: int):
        if scene is not None:
            return scene.render_event_camera(ev_cam, t_us, ambient_ratio=config.ambient_ratio,
                                             background=background_at(t_us))
        T_event_obj = compose(rig.T_event_rgb, trajectory.pose(t_us / US_PER_S))
        return renderer.render(obj.mesh, T_event_obj, ev_cam, ambient_ratio=config.ambient_ratio,
                               background=background_at(t_us))

    last = {}  # the latest render: the simulator's last sample is the APS frame's time

    def intensity(t_us: int) -> np.ndarray:
        t_us = int(t_us)
        if last.get("t") != t_us:
            last["t"], last["img"] = t_us, luminance(render_event_view(t_us).rgb)
        return last["img"]

    def event_poses(t_us: np.ndarray) -> np.ndarray:
        return compose(rig.T_event_rgb, trajectory.poses(np.asarray(t_us) / US_PER_S))

    # A few hundred model points are plenty to bound the image motion.
    vertices = np.asarray(obj.mesh.vertices, dtype=np.float64)
    probe_points = vertices[:: max(1, len(vertices) // 256)]

    n_frames = int(np.floor(config.seconds * config.fps)) + 1
    frame_t_us = np.rint(np.arange(n_frames) * (US_PER_S / config.fps)).astype(np.int64)
    sim_options = {}
    noise_params = NoiseParams() if config.noise else None
    lowpass = None
    if real and ("davis" in realism.effects or "lighting" in realism.effects):
        # A running sensor's reference levels sit at random phases, not at the first frame's level:
        # without this, a flicker smaller than twice the threshold would never fire.
        sim_options["random_initial_reference"] = True
    if real and "davis" in realism.effects:
        sim_options.update(sigma_mismatch=realism.threshold_mismatch, refractory_us=realism.refractory_us)
        if noise_params is not None and realism.hot_pixels > 0:
            noise_params = NoiseParams(hot_pixels=realism.hot_pixels, hot_pixel_rate_hz=realism.hot_pixel_rate_hz,
                                       hot_pixel_seed=scene.davis_seed)
        if realism.bandwidth_hz > 0:
            lowpass = PhotoreceptorLowPass(realism.bandwidth_hz)
    sim = EventSimulator(ev_cam.width, ev_cam.height, c_pos=config.contrast_threshold,
                         c_neg=config.contrast_threshold, seed=config.seed, **sim_options)
    noise_rng = np.random.default_rng(np.random.SeedSequence(config.seed).spawn(1)[0])
    meta = {
        "generator": "rgbde.synth.sequence",
        "config": {k: getattr(config, k) for k in config.__dataclass_fields__ if k != "realism"},
        "object": obj.name,
        "object_diameter_m": obj.diameter_m,
        "object_sha256": obj.mesh_sha256,
        "background_photo": photo_name,
        "sync_offset_frames": 0,
        "motion": config.motion,
        "depth_correction": None if correction is None else correction.to_dict(),
    }
    if scene is not None:
        occluded = [scene.occluded_fraction(rgb_camera, int(t)) for t in frame_t_us] if scene.hand else []
        meta.update(_realism_meta(scene, occluded))
    written = Rig(rgb_camera, ev_cam, rig.T_event_rgb) if scene is None else scene.written_rig
    clock_us = 0 if scene is None else scene.clock_offset_us

    def event_luminances(t_prev: int, t: int):
        """(time, luminance) of each simulator sample in (t_prev, t]: renders, flicker, low-pass."""
        times = motion_sample_times(event_poses, ev_cam, probe_points, t_prev, t)
        times = _with_background_samples(times, config, t_prev, t)
        if scene is None:
            for ts in times[1:]:
                yield int(ts), intensity(ts)
            return
        times = scene.event_render_times(times, t_prev, t, ev_cam)
        samples = scene.event_sample_times(times)
        lum = {int(ts): intensity(ts) for ts in times}
        for ts in samples[1:]:
            ts = int(ts)
            frame = interpolated_luminance(lum, times, ts)
            if not scene.lighting.constant:
                frame = frame * np.float32(scene.lighting.gain(s_from_us(ts)))
            if lowpass is not None:
                frame = lowpass(frame, ts)
            yield ts, frame

    with H5SequenceWriter(path, rgb_camera=written.rgb_camera, event_camera=written.event_camera,
                          T_event_rgb=written.T_event_rgb, meta=meta, overwrite=overwrite) as writer:
        for i in tqdm(range(n_frames), desc="simulating", unit="frame", disable=not progress):
            t = int(frame_t_us[i])
            T_rgb_obj = trajectory.pose(t / US_PER_S)
            if scene is None:
                frame = renderer.render(obj.mesh, T_rgb_obj, rgb_camera, ambient_ratio=config.ambient_ratio,
                                        background=background_at(t))
                rgb = frame.rgb
                if config.exposure_s > 0 and config.blur_subframes > 1:
                    rgb = _blurred_rgb(renderer, obj.mesh, trajectory, rgb_camera, t, config, background_at)
                depth = frame.depth if depth_model is None else depth_model.apply(frame.depth, depth_rng)
                if correction is not None:
                    depth = correction.apply(depth)
            else:
                frame = scene.render_rgb_camera(rgb_camera, t, ambient_ratio=config.ambient_ratio,
                                                background=background_at(t))
                rgb = scene.rgb_frame(rgb_camera, t, exposure_s=config.exposure_s, subframes=config.blur_subframes,
                                      ambient_ratio=config.ambient_ratio, background_at=background_at)
                depth = scene.depth_frame(rgb_camera, t, rgb=rgb, depth_model=depth_model, correction=correction,
                                          depth_rng=depth_rng, background_at=background_at,
                                          ambient_ratio=config.ambient_ratio, frame_depth=frame.depth)
            if i == 0:
                first = intensity(t)
                if scene is not None and not scene.lighting.constant:
                    first = first * np.float32(scene.lighting.gain(s_from_us(t)))
                if lowpass is not None:
                    first = lowpass(first, t)
                sim.reset(first, t)
            else:
                t_prev = int(frame_t_us[i - 1])
                events = np.concatenate([sim.step(img, ts) for ts, img in event_luminances(t_prev, t)])
                if noise_params is not None:
                    events, _ = add_white_noise(events, t_prev, t, ev_cam.width, ev_cam.height, noise_rng,
                                                noise_params)
                if clock_us:
                    events = events.copy()
                    events["t"] += clock_us
                writer.add_events(events)
            writer.add_frame(rgb, depth, t, T_rgb_obj)
            aps = intensity(t)
            if scene is not None and not scene.lighting.constant:
                aps = aps * np.float32(scene.lighting.gain(s_from_us(t)))
            writer.add_aps(np.clip(aps * 255 + 0.5, 0, 255).astype(np.uint8), t + clock_us)
    return Path(path)


def _realism_meta(scene, occluded: list[float]) -> dict:
    """What a realistic sequence's metadata adds: the config, each effect's draws, the truth of the rig."""
    out = {"realism": scene.realism.to_dict()}
    if scene.hand is not None:
        out["hand"] = {"grasp": scene.hand.grasp.to_dict(), "occluded_fraction_first_frame": scene.grasp_occlusion,
                       "occluded_fraction": occluded}
    if not scene.lighting.constant:
        out["lighting"] = {k: getattr(scene.lighting, k) for k in scene.lighting.__dataclass_fields__}
    if scene.distractor is not None:
        out["distractor"] = scene.distractor.to_dict()
    if scene.rig_truth is not None:
        out["rig_truth"] = scene.rig_truth
    return out


def _blurred_rgb(renderer, mesh, trajectory, camera, t_us: int, config: SequenceConfig, background_at) -> np.ndarray:
    """Motion blur: the mean of ``blur_subframes`` renders spread over the exposure centred on ``t_us``.

    ``background_at(t_us)`` gives the background plane at each sub-frame time.
    The ground-truth pose of the frame is the pose at ``t_us``, the exposure's middle.
    """
    half = 0.5 * config.exposure_s * US_PER_S
    acc = None
    for ts in np.linspace(t_us - half, t_us + half, config.blur_subframes):
        img = renderer.render(mesh, trajectory.pose(ts / US_PER_S), camera, ambient_ratio=config.ambient_ratio,
                              background=background_at(int(round(ts)))).rgb.astype(np.float32)
        acc = img if acc is None else acc + img
    return np.clip(acc / config.blur_subframes + 0.5, 0, 255).astype(np.uint8)
