"""Test doubles of the learned trackers' predictors: they return the true delta.

``OracleEventPredictor`` and ``OracleFramePredictor`` satisfy
``rgbde.track.learned.EventDeltaPredictor`` / ``FrameDeltaPredictor`` from the
ground truth, so tracker and protocol tests check the paper's equations
without a network (and give upper bounds). They live with the tests, not in
the product module they imitate.
"""

from __future__ import annotations

import numpy as np

from rgbde.geometry import compose, delta_between


class OracleEventPredictor:
    """Returns the true delta of the window (tests and upper bounds).

    ``pose_at(t_us) -> T_rgb_obj`` gives the ground truth at any time.
    """

    def __init__(self, pose_at, T_event_rgb: np.ndarray):
        self.pose_at = pose_at
        self.T_event_rgb = np.asarray(T_event_rgb, dtype=np.float64)

    def predict(self, events, t0_us, t1_us, T_event_obj):
        return delta_between(T_event_obj, compose(self.T_event_rgb, self.pose_at(t1_us)))


class OracleFramePredictor:
    """Returns the delta to the true pose of the current frame, clipped to ``max_m``/``max_rad``.

    The clip models the frame net's range (Garon's net cannot recover more than
    about 2 cm between frames). ``pose_at(index)`` gives the frame's truth;
    call ``set_frame(index)`` before each step.
    """

    def __init__(self, pose_of_frame, *, max_m: float = np.inf, max_rad: float = np.inf):
        self.pose_of_frame = pose_of_frame
        self.max_m = max_m
        self.max_rad = max_rad
        self.index = 0

    def set_frame(self, index: int) -> None:
        self.index = index

    def predict(self, rgb, depth, T_rgb_obj):
        t_d, r_d = delta_between(T_rgb_obj, self.pose_of_frame(self.index))
        n_t, n_r = np.linalg.norm(t_d), np.linalg.norm(r_d)
        if n_t > self.max_m:
            t_d = t_d * (self.max_m / n_t)
        if n_r > self.max_rad:
            r_d = r_d * (self.max_rad / n_r)
        return t_d, r_d


class StillTracker:
    """Keeps the pose it was reset to: the no-motion baseline a real tracker must beat."""

    name = "still"
    lost = False

    def reset(self, T_rgb_obj: np.ndarray) -> None:
        self.T_rgb_obj = np.array(T_rgb_obj, dtype=np.float64)

    def step(self, observation) -> np.ndarray:
        return self.T_rgb_obj.copy()
