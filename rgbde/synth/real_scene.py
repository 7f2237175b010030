"""One sequence's draws of the realism effects, and how each camera's image is made with them.

``RealScene`` turns a ``RealismConfig`` and a seed into this sequence's grasp,
lighting, passer-by and rig error (each from its own random stream, so turning
one effect on never changes another's draws, and ``CLEAN`` draws nothing), and
gives the renderer what each camera sees at a time: the extra meshes, the
colour frame (rolling shutter, motion blur, flicker integrated per row), the
depth frame (its own timing and the depth camera's artifacts), the event
camera's luminance (flicker at each instant) and the render times the moving
scene needs. Times: microseconds for timestamps, seconds in durations.
"""

from __future__ import annotations

import math

import numpy as np

from rgbde.geometry import compose
from rgbde.geometry.conventions import US_PER_MS, US_PER_S, s_from_us
from rgbde.synth.depth_artifacts import DepthArtifacts, T_depth_rgb, apply_depth_artifacts
from rgbde.synth.distractor import Distractor, draw_distractor, rectangle_mesh
from rgbde.synth.hand import Hand, draw_grasp
from rgbde.synth.intensity import luminance
from rgbde.synth.lighting import Lighting, apply_gain, draw_lighting
from rgbde.synth.realism import RealismConfig
from rgbde.rig import Rig
from rgbde.synth.rig_error import RigError, perturb_rig
from rgbde.synth.rolling_shutter import exact_row_times_s, rolling_shutter_image

#: Child streams of the realism seed, one per effect (order fixed: appending is safe).
_STREAMS = ("hand", "lighting", "distractor", "depth", "rig", "davis")

#: Grasps tried to meet ``hand_occlusion`` at the first frame; the closest is kept otherwise.
GRASP_TRIES = 24


def occluded_fraction(full_mask: np.ndarray, visible_mask: np.ndarray) -> float:
    """Share of the object's silhouette hidden by other meshes (0 when it is out of view)."""
    full = int(full_mask.sum())
    return 0.0 if full == 0 else 1.0 - float(visible_mask.sum()) / full


class RealScene:
    """The effects of one sequence (see the module docstring)."""

    def __init__(self, realism: RealismConfig, seed: int, *, rig, rgb_camera, trajectory, obj, renderer,
                 photos: list[np.ndarray], seconds: float):
        self.realism = realism
        self.trajectory = trajectory
        self.renderer = renderer
        self.obj = obj
        self.rig = rig
        streams = dict(zip(_STREAMS, (np.random.default_rng(s) for s in
                                      np.random.SeedSequence([int(seed), 0x5EA1]).spawn(len(_STREAMS)))))
        self.depth_rng = streams["depth"]
        self.hand: Hand | None = None
        self.grasp_occlusion: float | None = None
        if realism.hand:
            self.hand, self.grasp_occlusion = self._choose_grasp(streams["hand"], rgb_camera)
        self.lighting = Lighting()
        if "lighting" in realism.effects:
            self.lighting = draw_lighting(streams["lighting"], flicker_hz=realism.flicker_hz,
                                          flicker_depth=realism.flicker_depth, slow_depth=realism.light_change,
                                          slow_period_s=realism.light_period_s)
        self.distractor: Distractor | None = None
        if realism.distractor:
            rng = streams["distractor"]
            half_fov_tan = (rgb_camera.width / 2.0) / rgb_camera.fx
            self.distractor = draw_distractor(rng, seconds, half_fov_tan,
                                              speed_range_m_s=(0.8 * realism.distractor_speed_m_s,
                                                               1.2 * realism.distractor_speed_m_s))
            photo = photos[int(rng.integers(len(photos)))]
            self.distractor_mesh = rectangle_mesh(self.distractor.width_m, self.distractor.height_m, photo)
        self.artifacts = DepthArtifacts(parallax=realism.parallax_holes, flying_prob=realism.flying_pixels,
                                        dark_level=realism.dark_level, grazing_deg=realism.grazing_deg)
        error = RigError(realism.calib_translation_m, realism.calib_rotation_deg, realism.calib_focal_fraction,
                         realism.calib_principal_px, int(round(realism.clock_offset_max_ms * US_PER_MS)))
        # The colour camera as written is at the sequence's scale, so a rig error is in its pixels.
        self.written_rig = Rig(rgb_camera, rig.event_camera, rig.T_event_rgb)
        self.clock_offset_us, self.rig_truth = 0, None
        if error.any:
            self.written_rig, self.clock_offset_us, self.rig_truth = perturb_rig(self.written_rig, streams["rig"],
                                                                                 error)
        self.davis_seed = int(streams["davis"].integers(2**31))

    # ------------------------------------------------------------ the scene

    def _choose_grasp(self, rng: np.random.Generator, camera) -> tuple[Hand, float]:
        """The first grasp that hides ``hand_occlusion`` of the object at t = 0, else the closest one."""
        lo, hi = self.realism.hand_occlusion
        small = camera.scaled(0.25)
        T0 = self.trajectory.pose(0.0)
        full = self.renderer.render(self.obj.mesh, T0, small).mask
        best = None
        for _ in range(GRASP_TRIES):
            hand = Hand(draw_grasp(rng, T0, 0.5 * self.obj.diameter_m))
            frac = occluded_fraction(full, self.renderer.render(self.obj.mesh, T0, small,
                                                                extras=hand.extras(T0)).mask)
            gap = max(lo - frac, frac - hi, 0.0)
            if best is None or gap < best[0]:
                best = (gap, hand, frac)
            if gap == 0.0:
                break
        return best[1], best[2]

    def extras(self, t_us: float, T_cam_rgb: np.ndarray | None = None) -> list:
        """The other meshes at ``t_us`` in the camera ``T_cam_rgb`` maps the colour frame into."""
        out = []
        T_cam_rgb = np.eye(4) if T_cam_rgb is None else T_cam_rgb
        if self.hand is not None:
            out += self.hand.extras(self.trajectory.pose(t_us / US_PER_S), T_cam_rgb)
        if self.distractor is not None:
            out.append((self.distractor_mesh, T_cam_rgb @ self.distractor.pose_rgb(s_from_us(t_us))))
        return out

    def occluded_fraction(self, camera, t_us: int) -> float:
        """Share of the object's silhouette in ``camera`` the hand hides at ``t_us`` (from the two masks)."""
        T = self.trajectory.pose(t_us / US_PER_S)
        full = self.renderer.render(self.obj.mesh, T, camera).mask
        visible = self.renderer.render(self.obj.mesh, T, camera, extras=self.hand.extras(T)).mask
        return round(occluded_fraction(full, visible), 4)

    def render_rgb_camera(self, camera, t_us: float, *, ambient_ratio: float, background):
        """The colour camera's ``RenderResult`` at ``t_us`` (object, hand, passer-by, background)."""
        return self.renderer.render(self.obj.mesh, self.trajectory.pose(t_us / US_PER_S), camera,
                                    ambient_ratio=ambient_ratio, background=background, extras=self.extras(t_us))

    def render_event_camera(self, camera, t_us: float, *, ambient_ratio: float, background):
        """The event camera's ``RenderResult`` at ``t_us``, rendered with the true rig."""
        T = compose(self.rig.T_event_rgb, self.trajectory.pose(t_us / US_PER_S))
        return self.renderer.render(self.obj.mesh, T, camera, ambient_ratio=ambient_ratio, background=background,
                                    extras=self.extras(t_us, self.rig.T_event_rgb))

    # ------------------------------------------------------------ colour

    def rgb_frame(self, camera, t_us: int, *, exposure_s: float, subframes: int, ambient_ratio: float,
                  background_at) -> np.ndarray:
        """(H, W, 3) uint8 colour frame at ``t_us`` with rolling shutter, blur and flicker."""
        readout = self.realism.readout_s

        def render(t_s: float) -> np.ndarray:
            t = t_s * US_PER_S
            return self.render_rgb_camera(camera, t, ambient_ratio=ambient_ratio,
                                          background=background_at(int(round(t)))).rgb

        t_s = s_from_us(t_us)
        bands = self.realism.rs_bands if readout > 0 else 1
        if readout > 0 and exposure_s > 0:
            # Sub-frames on the bands' time grid, so neighbouring bands share renders.
            step = readout / bands
            n_sub = max(1, int(round(exposure_s / step)))
        else:
            step, n_sub = (exposure_s / max(1, subframes - 1), subframes) if exposure_s > 0 else (0.0, 1)
        img = _banded_blur(render, t_s, camera.height, readout, bands, step, n_sub)
        if not self.lighting.constant:
            rows = exact_row_times_s(t_s, camera.height, readout)
            half = 0.5 * exposure_s
            gain = self.lighting.mean_gain(rows - half, rows + half) if exposure_s > 0 else self.lighting.gain(rows)
            return apply_gain(img, gain)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)

    # ------------------------------------------------------------ depth

    def depth_frame(self, camera, t_us: int, *, rgb: np.ndarray, depth_model, correction, depth_rng,
                    background_at, ambient_ratio: float, frame_depth: np.ndarray) -> np.ndarray:
        """(H, W) float32 measured depth at ``t_us`` (+ ``depth_delay_s``) with the sensor model and artifacts.

        ``frame_depth`` is the true depth of the colour render at ``t_us``
        (reused when the depth camera has no delay).
        """
        t_depth = t_us + self.realism.depth_delay_s * US_PER_S
        z_true = frame_depth
        if self.realism.depth_delay_s != 0:
            z_true = self.render_rgb_camera(camera, t_depth, ambient_ratio=ambient_ratio,
                                            background=background_at(int(round(t_depth)))).depth
        depth = z_true if depth_model is None else depth_model.apply(z_true, depth_rng)
        if correction is not None:
            depth = correction.apply(depth)
        if not self.artifacts.any:
            return depth
        seen = None
        if self.artifacts.parallax:
            T_dep = T_depth_rgb(self.artifacts)
            T_obj = T_dep @ self.trajectory.pose(t_depth / US_PER_S)
            seen = self.renderer.render(self.obj.mesh, T_obj, camera, ambient_ratio=ambient_ratio,
                                        background=background_at(int(round(t_depth))),
                                        extras=self.extras(t_depth, T_dep)).depth
        return apply_depth_artifacts(depth, z_true, luminance(rgb), camera, self.depth_rng, self.artifacts,
                                     depth_seen=seen)

    # ------------------------------------------------------------ events

    def event_render_times(self, times: np.ndarray, t0_us: int, t1_us: int, event_camera,
                           max_px: float = 1.0) -> np.ndarray:
        """``times`` plus render times so the passer-by moves at most ``max_px`` event pixels between renders."""
        if self.distractor is None:
            return times
        d = self.distractor
        speed_px = abs(d.speed_m_s) * event_camera.fx / d.depth_m
        n = int(math.ceil(speed_px * s_from_us(t1_us - t0_us) / max_px))
        if n <= len(times) - 1:
            return times
        grid = np.rint(np.linspace(t0_us, t1_us, n + 1)).astype(np.int64)
        return np.unique(np.concatenate([times, grid]))

    def event_sample_times(self, render_times: np.ndarray) -> np.ndarray:
        """Render times plus the samples the flicker needs (12 per period); all int64 us, increasing."""
        spacing = self.lighting.sample_spacing_s() * US_PER_S
        if not math.isfinite(spacing):
            return render_times
        t0, t1 = int(render_times[0]), int(render_times[-1])
        n = int(math.ceil((t1 - t0) / spacing))
        grid = np.rint(np.linspace(t0, t1, n + 1)).astype(np.int64)
        return np.unique(np.concatenate([render_times, grid]))


def _banded_blur(render, t_s: float, height: int, readout_s: float, bands: int, step_s: float, n_sub: int):
    """Rolling-shutter frame (float32) whose bands each average ``n_sub`` renders ``step_s`` apart."""
    if readout_s <= 0:
        offsets = (np.arange(n_sub) - 0.5 * (n_sub - 1)) * step_s
        acc = None
        for dt in offsets:
            img = np.asarray(render(t_s + dt), dtype=np.float32)
            acc = img if acc is None else acc + img
        return acc / n_sub
    exposure = step_s * (n_sub - 1)
    return rolling_shutter_image(render, t_s, height, readout_s, bands, exposure_s=exposure, subframes=n_sub)
