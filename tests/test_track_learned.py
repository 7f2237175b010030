"""Learned trackers with oracle networks: the paper's equations, checked on known motion."""

import numpy as np
import pytest

from rgbde.events import EVENT_DTYPE
from rgbde.geometry import make_pose
from rgbde.rig import default_rig
from rgbde.synth.trajectory import random_trajectory
from rgbde.track.base import Observation
from rgbde.track.learned import CascadeTracker, EventTracker, FrameTracker
from rgbde.track.protocol import kept_frames, run_protocol

from oracles import OracleEventPredictor, OracleFramePredictor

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


class MotionOracle:
    """The true motion of the object during ``[t0, t1)``, as the event net is trained to predict it.

    Unlike ``OracleEventPredictor`` (which corrects to the truth at ``t1``), its
    delta does not depend on the current estimate: a tracker fed windows that
    miss part of the motion drifts, as the real net would.
    """

    window_us = 33_333

    def __init__(self, pose_at, T_event_rgb):
        self.pose_at = pose_at
        self.T_event_rgb = T_event_rgb
        self.calls = []

    def predict(self, events, t0_us, t1_us, T_event_obj):
        from rgbde.geometry import compose, delta_between

        self.calls.append((t0_us, t1_us))
        return delta_between(compose(self.T_event_rgb, self.pose_at(t0_us)),
                             compose(self.T_event_rgb, self.pose_at(t1_us)))


class ConstantNet:
    """An event predictor that always returns the translation ``t`` [m] for its ``window_us``; counts its calls."""

    def __init__(self, window_us, t):
        self.window_us, self.t, self.calls = window_us, np.asarray(t, dtype=np.float64), 0

    def predict(self, events, t0, t1, T):
        self.calls += 1
        return self.t.copy(), np.zeros(3)


def test_event_pieces_tile_the_window():
    from rgbde.track.learned import event_pieces

    np.testing.assert_array_equal(event_pieces(1_000, 34_333), [[1_000, 34_333]])
    p = event_pieces(0, 100_000)  # 10 fps: three pieces
    assert len(p) == 3 and p[0, 0] == 0 and p[-1, 1] == 100_000
    np.testing.assert_array_equal(p[1:, 0], p[:-1, 1])
    assert np.all(np.abs(np.diff(p, axis=1) - 33_333) <= 1)
    assert len(event_pieces(0, 66_667)) == 2 and len(event_pieces(0, 45_000)) == 1
    np.testing.assert_array_equal(event_pieces(5, 5), [[5, 5]])
    from rgbde.errors import InputError

    with pytest.raises(InputError, match="ends before it starts"):
        event_pieces(100, 50)


@pytest.mark.parametrize("fps", [15, 10])
def test_continuous_protocol_sees_all_motion_between_frames(fps):
    """With every event since the previous frame, chained 33 ms steps follow the truth exactly;
    the paper's pairing (the 33 ms before each frame) misses the rest of the motion and drifts."""
    from rgbde.track.evaluate import make_step
    from rgbde.track.protocol import Protocol, event_windows

    tr, t_us, T_gt = fast_truth(61)
    kept = kept_frames(61, FPS, fps)

    class Seq:
        def frame(self, i):
            return np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32)

        def events_between(self, t0, t1):
            return np.zeros(0, EVENT_DTYPE)

    runs = {}
    for name in ("paper", "continuous"):
        protocol = Protocol.named(name)
        oracle = MotionOracle(lambda t: tr.pose(t / 1e6), RIG.T_event_rgb)
        tracker = EventTracker(oracle, RIG.rgb_camera, RIG.T_event_rgb)
        step = make_step(tracker, Seq(), event_windows(t_us, kept, protocol), kept)
        runs[name] = run_protocol(step, tracker.reset, T_gt, kept, protocol=protocol, fps=fps)
        if name == "continuous":  # the net only ever sees 33 ms pieces, tiling the time between frames
            calls = np.array(oracle.calls)
            assert np.all(np.abs(calls[:, 1] - calls[:, 0] - 33_333) <= 1)
            assert len(calls) == (len(kept) - 1) * round(FPS / fps)
    assert runs["continuous"].failures == 0
    assert runs["continuous"].trans_err_m.max() < 1e-9 and runs["continuous"].rot_err_deg.max() < 1e-6
    assert runs["paper"].failures > 0


def test_short_piece_scales_the_delta_at_constant_velocity():
    """A window shorter than the net's (25 ms) gets the net's 33 ms delta scaled by 25 / 33.3."""
    from rgbde.geometry import make_pose
    from rgbde.track.learned import event_step

    net = ConstantNet(40_000, [0.04, 0.0, 0.0])
    T0 = make_pose(np.eye(3), [0, 0, 0.6])
    obs = Observation(None, None, np.zeros(0, EVENT_DTYPE), 0, 30_000)
    T = event_step(net, obs, T0, np.eye(4))
    np.testing.assert_allclose(T[:3, 3], [0.03, 0.0, 0.6], atol=1e-12)
    exact = Observation(None, None, np.zeros(0, EVENT_DTYPE), 0, 40_000)
    np.testing.assert_allclose(event_step(net, exact, T0, np.eye(4))[:3, 3], [0.04, 0.0, 0.6])


def test_event_pieces_are_capped_and_longer_pieces_scale_the_delta():
    """A 200 ms gap (a real-time tracker that fell behind) is three pieces, not six; each delta is scaled up."""
    from rgbde.geometry import make_pose
    from rgbde.track.learned import MAX_PIECES, event_pieces, event_step

    p = event_pieces(0, 200_000)
    assert len(p) == MAX_PIECES == 3 and p[-1, 1] == 200_000
    assert len(event_pieces(0, 200_000, max_pieces=6)) == 6

    net = ConstantNet(33_333, [0.0, 0.01, 0.0])
    T = event_step(net, Observation(None, None, np.zeros(0, EVENT_DTYPE), 0, 200_000),
                   make_pose(np.eye(3), [0, 0, 0.6]), np.eye(4))
    assert net.calls == 3
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.01 * 200_000 / 33_333, 0.6], atol=1e-6)


class HalvingPredictor:
    """A frame net that moves the pose towards the truth by half the remaining translation per pass."""

    def __init__(self, T_true):
        self.T_true, self.calls = T_true, 0

    def predict(self, rgb, depth, T):
        self.calls += 1
        return 0.5 * (self.T_true[:3, 3] - T[:3, 3]), np.zeros(3)


@pytest.mark.parametrize("start_mm, passes", [(1.5, 2), (3.0, 2), (6.0, 3), (40.0, 3)])
def test_early_exit_stops_the_rgbd_passes_once_converged(start_mm, passes):
    """After 2 passes the refinement stops when the last delta was under 1 mm; never beyond ``iterations``."""
    from rgbde.track.learned import EarlyExit, refine_with_frames

    T_true = make_pose(np.eye(3), [0.0, 0.0, 0.6])
    T0 = make_pose(np.eye(3), [start_mm * 1e-3, 0.0, 0.6])
    obs = Observation(np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32), np.zeros(0, EVENT_DTYPE), 0, 1, 0)
    net = HalvingPredictor(T_true)
    T = refine_with_frames(net, obs, T0, 3, EarlyExit(min_iterations=2, translation_m=0.001))
    # pass k moves start / 2**k: the 2nd pass's delta is start / 4, under 1 mm for starts below 4 mm
    assert net.calls == passes
    np.testing.assert_allclose(T[0, 3], start_mm * 1e-3 / 2 ** passes, atol=1e-12)
    full = HalvingPredictor(T_true)
    refine_with_frames(full, obs, T0, 3)
    assert full.calls == 3
