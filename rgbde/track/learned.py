"""The learned trackers: frame (RGB-D net), event (event net) and their cascade (RGB-D-E).

The networks sit behind two small predictor interfaces so that the trackers
are the paper's equations and nothing else:

* an ``EventDeltaPredictor`` turns the events of a window and the previous
  pose *in the event camera frame* into a delta in the event camera frame;
* a ``FrameDeltaPredictor`` turns an RGB-D frame and the previous pose in the
  RGB frame into a delta in the RGB frame (it renders r(P) itself).

Deltas follow ``rgbde.geometry.delta`` (rotation about the object centre in
camera axes, translation added in the camera frame). The cascade is the
paper's eqs. 3-4: ``P'_t = (T^RGB_Event f_e(e)) P_{t-1}``, then
``P_t = f_f(f_t, r(P'_t)) P'_t`` iterated. The dual cascade (``check=``) also
refines ``P_{t-1}`` (and, where the events saw only part of the interval, a
constant-velocity guess) and keeps the start the measured depth agrees with most.

An event window longer than the net's (``--protocol continuous`` at 15 or
10 fps: every event since the previous frame) is stepped through in
consecutive pieces of about the net's 33 ms (``event_pieces``, at most
``MAX_PIECES``), each prediction applied before the next crop is taken.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import apply_delta, compose, delta_between, invert, rotate_delta
from rgbde.geometry.conventions import rad_from_deg
from rgbde.track.base import Observation, object_in_view
from rgbde.track.protocol import WINDOW_US

if TYPE_CHECKING:
    from rgbde.track.depth_check import DepthCheck


class EventDeltaPredictor(Protocol):
    def predict(self, events: np.ndarray, t0_us: int, t1_us: int,
                T_event_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class FrameDeltaPredictor(Protocol):
    def predict(self, rgb: np.ndarray, depth: np.ndarray,
                T_rgb_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class _PoseTracker:
    name = "base"

    def __init__(self, rgb_camera):
        self.rgb_camera = rgb_camera
        self.T_rgb_obj = np.eye(4)
        self.lost = False

    @property
    def T(self) -> np.ndarray:
        """The old name of ``T_rgb_obj`` (kept for one release)."""
        return self.T_rgb_obj

    @T.setter
    def T(self, value: np.ndarray) -> None:
        self.T_rgb_obj = value

    def reset(self, T_rgb_obj: np.ndarray) -> None:
        """Start again from ``T_rgb_obj`` (4, 4), forgetting the motion so far."""
        self.T_rgb_obj = np.array(T_rgb_obj, dtype=np.float64)
        self.lost = False

    def correct(self, T_rgb_obj: np.ndarray) -> None:
        """Replace this step's estimate by a refinement of it (ICP), keeping the motion so far."""
        self.T_rgb_obj = np.array(T_rgb_obj, dtype=np.float64)
        self.lost = False

    def _accept(self, T_new: np.ndarray) -> np.ndarray:
        """Keep a finite pose in front of the camera; otherwise keep the old one and flag lost."""
        if np.all(np.isfinite(T_new)) and T_new[2, 3] > 0:
            self.T_rgb_obj = T_new
        self.lost = not object_in_view(self.rgb_camera, self.T_rgb_obj)
        return self.T_rgb_obj.copy()


@dataclass(frozen=True)
class EarlyExit:
    """Stop the RGB-D iterations once they have converged.

    After ``min_iterations`` passes, a pass whose delta is below both
    ``translation_m`` and ``rotation_rad`` ends the refinement: a further pass
    would move the pose by about the net's own per-frame error. Slow frames then
    cost ``min_iterations`` passes and only fast or badly started ones the full
    count. The defaults are the live cascade's (docs/live.md, "Speed": on the
    ten clean benchmark sequences 0 / 6 / 27 failures against the full three
    passes' 0 / 6 / 26, 2.45 passes per frame at 10 fps).
    """

    min_iterations: int = 2
    translation_m: float = 0.003
    rotation_rad: float = float(rad_from_deg(2.0))


def refine_with_frames(predictor: FrameDeltaPredictor, observation: Observation, T: np.ndarray,
                       iterations: int, early_exit: EarlyExit | None = None) -> np.ndarray:
    """Apply the frame net up to ``iterations`` times (Garon et al. use 3), fewer as ``early_exit`` allows."""
    for k in range(iterations):
        t_d, r_d = predictor.predict(observation.rgb, observation.depth, T)
        T = apply_delta(T, t_d, r_d)
        if (early_exit is not None and k + 1 >= early_exit.min_iterations
                and np.linalg.norm(t_d) < early_exit.translation_m and np.linalg.norm(r_d) < early_exit.rotation_rad):
            break
    return T


#: The dual cascade adds a constant-velocity start where the event window covers less than this share of
#: the time since the previous frame (the paper's pairing at 15 and 10 fps; never at 30 fps or continuous).
VELOCITY_START_COVERAGE = 2.0 / 3.0
#: ... and only when the last step was this close in length to the current one (dropped frames: no guess).
VELOCITY_START_INTERVAL_TOLERANCE = 0.1

#: A piece whose length is within this fraction of the net's window is used as it is.
PIECE_TOLERANCE = 0.01
#: At most this many event-net steps per frame: a longer window (a real-time tracker that fell
#: behind and dropped frames) gets longer pieces instead, so a step's cost stays bounded.
MAX_PIECES = 3


def event_pieces(t0_us: int, t1_us: int, window_us: int = WINDOW_US, max_pieces: int = MAX_PIECES) -> np.ndarray:
    """(n, 2) int64 consecutive half-open pieces tiling ``[t0_us, t1_us)``, each about ``window_us`` long.

    ``n = min(max_pieces, max(1, round((t1 - t0) / window_us)))``: a 33 ms
    window is one piece, the 100 ms between two frames at 10 fps three.
    """
    t0, t1 = int(t0_us), int(t1_us)
    if t1 < t0:
        raise InputError("event window", f"ends before it starts: [{t0}, {t1}) us")
    n = min(int(max_pieces), max(1, int(round((t1 - t0) / int(window_us)))))
    edges = t0 + np.rint(np.arange(n + 1) * ((t1 - t0) / n)).astype(np.int64)
    return np.stack([edges[:-1], edges[1:]], axis=1)


def event_step(predictor: EventDeltaPredictor, observation: Observation, T_rgb_obj: np.ndarray,
               T_event_rgb: np.ndarray) -> np.ndarray:
    """Event-net updates in the RGB frame: predict in the event frame, rotate the delta to RGB.

    One update per piece of the observation's window (``event_pieces`` with the
    predictor's ``window_us``). A piece that is not the net's window length
    (beyond ``PIECE_TOLERANCE``) gets the delta scaled by the ratio of the two:
    constant velocity over the window.
    """
    window_us = int(getattr(predictor, "window_us", WINDOW_US))
    T_rgb_event = invert(T_event_rgb)
    T = T_rgb_obj
    for a, b in event_pieces(observation.t0_us, observation.t1_us, window_us):
        t_e, r_e = predictor.predict(observation.events, int(a), int(b), compose(T_event_rgb, T))
        ratio = (b - a) / window_us
        if abs(ratio - 1.0) > PIECE_TOLERANCE:
            t_e, r_e = np.asarray(t_e) * ratio, np.asarray(r_e) * ratio
        t_rgb, r_rgb = rotate_delta(T_rgb_event, t_e, r_e)
        T = apply_delta(T, t_rgb, r_rgb)
    return T


class FrameTracker(_PoseTracker):
    """Garon et al.'s RGB-D tracker: the frame net, ``iterations`` times per frame."""

    name = "frame"

    def __init__(self, predictor: FrameDeltaPredictor, rgb_camera, *, iterations: int = 3):
        super().__init__(rgb_camera)
        self.predictor = predictor
        self.iterations = iterations

    def step(self, observation: Observation) -> np.ndarray:
        if observation.rgb is None or observation.depth is None or not object_in_view(self.rgb_camera, self.T_rgb_obj):
            self.lost = True
            return self.T_rgb_obj.copy()
        return self._accept(refine_with_frames(self.predictor, observation, self.T_rgb_obj, self.iterations))


class EventTracker(_PoseTracker):
    """The event net alone on the last window of events."""

    name = "event"

    def __init__(self, predictor: EventDeltaPredictor, rgb_camera, T_event_rgb: np.ndarray):
        super().__init__(rgb_camera)
        self.predictor = predictor
        self.T_event_rgb = np.asarray(T_event_rgb, dtype=np.float64)

    def step(self, observation: Observation) -> np.ndarray:
        return self._accept(event_step(self.predictor, observation, self.T_rgb_obj, self.T_event_rgb))


class CascadeTracker(_PoseTracker):
    """RGB-D-E: the event delta first (brought into the RGB frame), then the frame net refines.

    With a ``check`` (``rgbde.track.depth_check.DepthCheck``: the dual
    cascade, ``cascade-dual``) the frame net also refines the previous pose,
    and the step keeps whichever of the refined poses the measured depth
    agrees with most (the event net's on a tie). Where the events cover too
    little of the time since the previous frame (the paper's pairing at 15
    and 10 fps) and ``velocity_start`` is on, a third start is the previous
    pose moved once more by the last step's delta (constant velocity).
    ``starts`` counts which start was kept (``"event"`` / ``"previous"`` /
    ``"velocity"``).
    """

    name = "cascade"

    def __init__(self, event_predictor: EventDeltaPredictor, frame_predictor: FrameDeltaPredictor, rgb_camera,
                 T_event_rgb: np.ndarray, *, iterations: int = 3, early_exit: EarlyExit | None = None,
                 check: DepthCheck | None = None, velocity_start: bool = True):
        super().__init__(rgb_camera)
        self.event_predictor = event_predictor
        self.frame_predictor = frame_predictor
        self.T_event_rgb = np.asarray(T_event_rgb, dtype=np.float64)
        self.iterations = iterations
        self.early_exit = early_exit
        self.check = check
        self.velocity_start = velocity_start
        self.starts: Counter = Counter()
        # The last step's motion, for the velocity start: the pose before it (None after a reset),
        # its frame time and its length [us].
        self.T_before: np.ndarray | None = None
        self.t_frame_us: int | None = None
        self.interval_us: int | None = None

    def reset(self, T_rgb_obj: np.ndarray) -> None:
        super().reset(T_rgb_obj)
        self.T_before = None

    def step(self, observation: Observation) -> np.ndarray:
        T_before, t1 = self.T_rgb_obj.copy(), int(observation.t1_us)
        interval = None if self.t_frame_us is None else t1 - self.t_frame_us
        T = event_step(self.event_predictor, observation, self.T_rgb_obj, self.T_event_rgb)
        if observation.rgb is not None and observation.depth is not None and object_in_view(self.rgb_camera, T):
            T = refine_with_frames(self.frame_predictor, observation, T, self.iterations, self.early_exit)
            if self.check is not None:
                T = self._better_start(observation, T, interval)
        T = self._accept(T)
        self.T_before, self.t_frame_us, self.interval_us = T_before, t1, interval
        return T

    def _velocity_guess(self, observation: Observation, interval_us: int | None) -> np.ndarray | None:
        """The previous pose moved once more by the last step's delta, when the events saw too little.

        Only where the event window covers less than ``VELOCITY_START_COVERAGE`` of the time since the
        previous frame (the paper's pairing at 15 and 10 fps: 33 ms of events per 67 or 100 ms), and the
        last step was as long as this one (within ``VELOCITY_START_INTERVAL_TOLERANCE``), and the guess
        keeps the object in view; else ``None``.
        """
        if not self.velocity_start or self.T_before is None or not interval_us or not self.interval_us:
            return None
        if observation.t1_us - observation.t0_us >= VELOCITY_START_COVERAGE * interval_us:
            return None
        if abs(self.interval_us - interval_us) > VELOCITY_START_INTERVAL_TOLERANCE * interval_us:
            return None
        t_d, r_d = delta_between(self.T_before, self.T_rgb_obj)
        T = apply_delta(self.T_rgb_obj, t_d, r_d)
        return T if object_in_view(self.rgb_camera, T) else None

    def _better_start(self, observation: Observation, T_event: np.ndarray, interval_us: int | None) -> np.ndarray:
        """Of the refined starts (the event-net guess, the previous pose and, where the events saw too
        little, the velocity guess), the one the depth agrees with most."""
        if not object_in_view(self.rgb_camera, self.T_rgb_obj):
            return T_event
        starts = {"event": T_event,
                  "previous": refine_with_frames(self.frame_predictor, observation, self.T_rgb_obj,
                                                 self.iterations, self.early_exit)}
        T_velocity = self._velocity_guess(observation, interval_us)
        if T_velocity is not None:
            starts["velocity"] = refine_with_frames(self.frame_predictor, observation, T_velocity,
                                                    self.iterations, self.early_exit)
        scores = {k: self.check.agreement(observation.depth, T) for k, T in starts.items()}
        best = max(scores, key=lambda k: scores[k])  # the first (the event net's) on a tie
        self.starts[best] += 1
        return starts[best]
