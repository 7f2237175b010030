"""Learned trackers with oracle networks: the paper's equations, checked on known motion."""

import numpy as np
import pytest

from rgbde.events import EVENT_DTYPE
from rgbde.geometry import make_pose
from rgbde.rig import default_rig
from rgbde.synth.trajectory import random_trajectory
from rgbde.track.base import Observation
from rgbde.track.learned import (
    CascadeTracker,
    EventTracker,
    FrameTracker,
    OracleEventPredictor,
    OracleFramePredictor,
)
from rgbde.track.protocol import kept_frames, run_protocol

RIG = default_rig()
FPS = 30.0


def fast_truth(n):
    tr = random_trajectory(2, max_speed_m_s=1.5, max_angular_speed_deg_s=300.0)
    t_us = np.rint(np.arange(n) * 1e6 / FPS).astype(np.int64)
    return tr, t_us, tr.poses(t_us / 1e6)


def run(tracker, frame_oracle, t_us, T_gt, fps):
    def step(k, i, prev):
        if frame_oracle is not None:
            frame_oracle.set_frame(i)
        obs = Observation(np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32), np.zeros(0, EVENT_DTYPE),
                          int(t_us[i]) - 33_333, int(t_us[i]), i)
        return tracker.step(obs)

    return run_protocol(step, tracker.reset, T_gt, kept_frames(len(T_gt), FPS, fps), fps=fps)


@pytest.mark.parametrize("fps", [30, 15, 10])
def test_oracle_cascade_never_fails(fps):
    tr, t_us, T_gt = fast_truth(61)
    frame = OracleFramePredictor(lambda i: T_gt[i], max_m=0.02, max_rad=np.deg2rad(20))
    ev = OracleEventPredictor(lambda t: tr.pose(t / 1e6), RIG.T_event_rgb)
    cascade = CascadeTracker(ev, frame, RIG.rgb_camera, RIG.T_event_rgb)
    result = run(cascade, frame, t_us, T_gt, fps)
    assert result.failures == 0
    assert result.trans_err_m.max() < 1e-9


def test_event_delta_is_brought_into_the_rgb_frame():
    """The event oracle alone tracks exactly: the delta's change of camera is right."""
    tr, t_us, T_gt = fast_truth(31)
    ev = OracleEventPredictor(lambda t: tr.pose(t / 1e6), RIG.T_event_rgb)
    result = run(EventTracker(ev, RIG.rgb_camera, RIG.T_event_rgb), None, t_us, T_gt, 30)
    assert result.trans_err_m.max() < 1e-9 and result.rot_err_deg.max() < 1e-6


def test_range_limited_frame_tracker_fails_on_fast_motion_and_cascade_does_not():
    """A frame net that recovers at most 2 cm / 20 deg per frame loses a 1.5 m/s object; the cascade holds it."""
    tr, t_us, T_gt = fast_truth(61)
    frame = OracleFramePredictor(lambda i: T_gt[i], max_m=0.006, max_rad=np.deg2rad(5))  # 3 iterations: 1.8 cm
    frame_only = run(FrameTracker(frame, RIG.rgb_camera), frame, t_us, T_gt, 10)
    ev = OracleEventPredictor(lambda t: tr.pose(t / 1e6), RIG.T_event_rgb)
    cascade = run(CascadeTracker(ev, frame, RIG.rgb_camera, RIG.T_event_rgb), frame, t_us, T_gt, 10)
    assert frame_only.failures > 0
    assert cascade.failures == 0


def test_trackers_survive_empty_events_no_depth_and_leaving_the_view():
    class ZeroEvent:
        def predict(self, events, t0, t1, T):
            return np.zeros(3), np.zeros(3)

    frame = OracleFramePredictor(lambda i: make_pose(np.eye(3), [0, 0, 0.6]))
    T0 = make_pose(np.eye(3), [0, 0, 0.6])
    empty = Observation(None, None, np.zeros(0, EVENT_DTYPE), 0, 33_333)
    for tracker in (FrameTracker(frame, RIG.rgb_camera), EventTracker(ZeroEvent(), RIG.rgb_camera, RIG.T_event_rgb),
                    CascadeTracker(ZeroEvent(), frame, RIG.rgb_camera, RIG.T_event_rgb)):
        tracker.reset(T0)
        assert np.allclose(tracker.step(empty), T0)
        gone = make_pose(np.eye(3), [5.0, 0, 0.6])
        tracker.reset(gone)
        tracker.step(empty)
        assert tracker.lost
