"""An imperfect rig: the calibration a user wrote down differs from the rig that took the images.

Simulated sequences are rendered with the true rig, but a real user's rig
file comes from a calibration with residual error, and the event camera's
clock is synchronised only up to a residual offset. ``perturb_rig`` draws the
rig file a sequence is written with: the extrinsic ``T_event_rgb`` moved by
exactly ``translation_m`` in a random direction and rotated by exactly
``rotation_deg`` about a random axis, each focal length scaled by ``1 +/-
focal_fraction`` (random signs), each principal point moved by
``principal_px`` in a random direction. The sizes are those of a good
calibration (about 1 mm / 0.1 deg extrinsic, 0.2 % focal, 0.5 px principal
point: the residuals of the paper's section 3 and of Kalibr-style rigs). The
clock offset is added to every event timestamp (the event camera's clock
runs ``clock_offset_us`` ahead of the frames'). Units: metres, degrees,
pixels, microseconds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rgbde.geometry import CameraModel, make_pose, matrix_from_rotvec
from rgbde.geometry.conventions import rad_from_deg
from rgbde.rig import Rig


@dataclass(frozen=True)
class RigError:
    """Sizes of the calibration and sync error (zero: a perfect rig file)."""

    translation_m: float = 0.0
    rotation_deg: float = 0.0
    focal_fraction: float = 0.0
    principal_px: float = 0.0
    clock_offset_max_us: int = 0

    @property
    def any(self) -> bool:
        return bool(self.translation_m or self.rotation_deg or self.focal_fraction or self.principal_px
                    or self.clock_offset_max_us)


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _perturb_camera(camera: CameraModel, rng: np.random.Generator, error: RigError) -> CameraModel:
    signs = rng.choice([-1.0, 1.0], size=2)
    angle = rng.uniform(0.0, 2 * math.pi)
    return dataclasses.replace(
        camera,
        fx=camera.fx * (1.0 + signs[0] * error.focal_fraction), fy=camera.fy * (1.0 + signs[1] * error.focal_fraction),
        cx=camera.cx + error.principal_px * math.cos(angle), cy=camera.cy + error.principal_px * math.sin(angle),
    )


def perturb_rig(rig: Rig, rng: np.random.Generator, error: RigError) -> tuple[Rig, int, dict]:
    """``(rig_written, clock_offset_us, truth)``: the rig file's cameras and extrinsic, and the true values.

    ``truth`` holds the true intrinsics, extrinsic and the offset, for the
    sequence's metadata.
    """
    dt = _unit(rng) * error.translation_m
    dR = matrix_from_rotvec(_unit(rng) * float(rad_from_deg(error.rotation_deg)))
    T_written = make_pose(dR, dt) @ rig.T_event_rgb
    rgb = _perturb_camera(rig.rgb_camera, rng, error)
    event = _perturb_camera(rig.event_camera, rng, error)
    offset = int(rng.integers(0, int(error.clock_offset_max_us) + 1)) if error.clock_offset_max_us > 0 else 0
    truth = {
        "T_event_rgb": rig.T_event_rgb.tolist(),
        "rgb_camera": {k: getattr(rig.rgb_camera, k) for k in ("width", "height", "fx", "fy", "cx", "cy")},
        "event_camera": {k: getattr(rig.event_camera, k) for k in ("width", "height", "fx", "fy", "cx", "cy")},
        "event_clock_offset_us": offset,
        "sizes": dataclasses.asdict(error),
    }
    return Rig(rgb, event, T_written), offset, truth
