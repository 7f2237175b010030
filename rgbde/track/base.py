"""One interface for every tracker: ``reset(T_rgb_obj)``, ``step(observation) -> T_rgb_obj``, ``lost``.

Poses are ``T_rgb_obj`` (4, 4): the object in the RGB camera frame, OpenCV
axes, metres. An ``Observation`` is what the rig delivers for one frame: the
RGB-D frame (depth registered to the RGB camera) and the events of the window
that pairs with it (see ``rgbde.track.protocol``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rgbde.events import EVENT_DTYPE


@dataclass(frozen=True)
class Observation:
    """One frame of input.

    Attributes:
        rgb: (H, W, 3) uint8, RGB camera.
        depth: (H, W) float32 [m] registered to the RGB camera, 0 = missing.
        events: structured event array (x, y, t [us], p) of ``[t0_us, t1_us)``.
        t0_us, t1_us: the event window [us]; ``t1_us`` is the frame time.
        index: frame index in the sequence (for logging and oracles).
    """

    rgb: np.ndarray | None
    depth: np.ndarray | None
    events: np.ndarray
    t0_us: int
    t1_us: int
    index: int = -1

    @classmethod
    def empty_events(cls) -> np.ndarray:
        return np.zeros(0, dtype=EVENT_DTYPE)


class Tracker(Protocol):
    """What every tracker offers."""

    name: str
    lost: bool  # True when the last step could not produce a trustworthy pose

    def reset(self, T_rgb_obj: np.ndarray) -> None: ...

    def step(self, observation: Observation) -> np.ndarray: ...


def object_in_view(camera, T_cam_obj: np.ndarray, *, margin_px: float = 0.0) -> bool:
    """Whether the object origin projects inside ``camera``'s image and lies in front of it."""
    z = T_cam_obj[2, 3]
    if not z > 0:
        return False
    u, v = camera.project(T_cam_obj[:3, 3])
    return bool(-margin_px <= u <= camera.width - 1 + margin_px and -margin_px <= v <= camera.height - 1 + margin_px)
