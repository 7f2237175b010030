"""The depth check and the dual cascade (``cascade-dual``), against rendered depth of the duck at known poses."""

import numpy as np
import pytest

from test_track_icp import scene  # noqa: F401  (the rendered duck of the ICP tracker's tests)
from test_track_refine_icp import occluded_depth

from oracles import OracleFramePredictor
from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE
from rgbde.geometry import apply_delta, invert, make_pose, rotate_delta, translation_error_m
from rgbde.rig import default_rig
from rgbde.track.base import Observation
from rgbde.track.depth_check import DepthCheck
from rgbde.track.learned import CascadeTracker

RIG = default_rig()


def check_for(scene):
    cam, obj, renderer, _, _ = scene
    return DepthCheck(obj.mesh, obj.diameter_m, cam, renderer=renderer)


def hand_in_front(frame, dz_m=0.01):
    """The depth with a flat occluder ``dz_m`` in front of the object's median depth over its left half
    (nearer surfaces stay: the occluder hides what is behind it, not what is in front)."""
    depth = occluded_depth(frame, dz_m)
    return np.where(frame.depth > 0, np.minimum(depth, frame.depth), depth)


def test_agreement_is_highest_at_the_true_pose(scene):
    """Clean rendered depth confirms the true pose almost everywhere, and less the further a pose is off:
    strongly in translation (5 mm and 1 cm aside, 1.5 cm deeper), more weakly in rotation (a depth image
    hardly changes under a 5 deg turn of a rounded object, and where a turned model sinks behind the measured
    surface it is hidden, not contradicted)."""
    _, _, _, T_gt, frame = scene
    check = check_for(scene)
    at_truth = check.agreement(frame.depth, T_gt)
    assert at_truth > 0.97

    def off(t=(0, 0, 0), r=(0, 0, 0), depth=frame.depth):
        return check.agreement(depth, apply_delta(T_gt, np.array(t, float), np.deg2rad(np.array(r, float))))

    assert at_truth - 0.05 > off(t=(0.005, 0, 0)) > off(t=(0.01, 0, 0)) + 0.1
    assert off(t=(0, 0, 0.015)) < 0.05
    assert at_truth > off(r=(0, 5, 0)) > off(r=(0, 10, 0)) > off(r=(0, 20, 0))
    assert off(r=(0, 20, 0)) < at_truth - 0.05
    for r in ((20, 0, 0), (0, 0, 20)):
        assert off(r=r) < at_truth - 0.25
    # a hand-like occluder 1 cm in front of half the object hides pixels without contradicting the truth
    hidden = hand_in_front(frame)
    assert check.agreement(hidden, T_gt) > at_truth - 0.02
    assert check.agreement(hidden, T_gt) > off(t=(0.005, 0, 0), depth=hidden) + 0.05
    # a pose the measured surface hides almost entirely is not confirmed by the few pixels left
    assert off(t=(0, 0, 0.04), depth=hidden) < 0.05


def test_agreement_without_depth_or_object(scene):
    cam, _, _, T_gt, frame = scene
    check = check_for(scene)
    assert check.agreement(None, T_gt) == 0.0
    assert check.agreement(np.zeros_like(frame.depth), T_gt) == 0.0
    behind = T_gt.copy()
    behind[2, 3] = -0.5
    assert check.agreement(frame.depth, behind) == 0.0
    aside = T_gt.copy()
    aside[0, 3] = 5.0  # far outside the image: the crop holds no measured depth
    assert check.agreement(frame.depth, aside) == 0.0


@pytest.mark.parametrize("kwargs, flag", [({"tolerance_m": 0.0}, "tolerance_m"), ({"size_px": 4}, "size_px")])
def test_bad_settings_name_the_setting(scene, kwargs, flag):
    cam, obj, renderer, _, _ = scene
    with pytest.raises(InputError, match=flag):
        DepthCheck(obj.mesh, obj.diameter_m, cam, renderer=renderer, **kwargs)


class FixedEventDelta:
    """An event net that always predicts the same delta, given in the RGB frame (so tests read in RGB axes)."""

    window_us = 33_333

    def __init__(self, t_rgb):
        self.t_event, self.r_event = rotate_delta(RIG.T_event_rgb, np.asarray(t_rgb, float), np.zeros(3))

    def predict(self, events, t0_us, t1_us, T_event_obj):
        return self.t_event.copy(), self.r_event.copy()


def track(scene, poses, event_delta_rgb, *, dual: bool):
    """Track rendered frames of the duck at ``poses`` with a fixed event delta and a frame net of 5 mm per pass."""
    cam, obj, renderer, _, _ = scene
    depths = [renderer.render(obj.mesh, T, cam).depth for T in poses]
    frame_net = OracleFramePredictor(lambda i: poses[i], max_m=0.005)
    tracker = CascadeTracker(FixedEventDelta(event_delta_rgb), frame_net, cam, RIG.T_event_rgb,
                             check=check_for(scene) if dual else None)
    tracker.reset(poses[0])
    out = [poses[0]]
    for i in range(1, len(poses)):
        frame_net.set_frame(i)
        rgb = np.zeros(depths[i].shape + (3,), np.uint8)
        out.append(tracker.step(Observation(rgb, depths[i], np.zeros(0, EVENT_DTYPE), i * 33_333 - 33_333,
                                            i * 33_333, i)))
    return tracker, out


def test_dual_cascade_keeps_the_previous_pose_when_the_event_delta_is_wrong(scene):
    """A still object and an event net that says 4 cm per frame: the cascade ends 2.5 cm off after one frame
    (three 5 mm passes back) and worse after more; the dual cascade keeps the previous pose, exactly."""
    _, _, _, T_gt, _ = scene
    poses = [T_gt] * 4
    plain, est = track(scene, poses, [0.04, 0.0, 0.0], dual=False)
    assert translation_error_m(est[1], T_gt) == pytest.approx(0.025, abs=1e-6)
    assert translation_error_m(est[-1], T_gt) > 0.04
    dual, est = track(scene, poses, [0.04, 0.0, 0.0], dual=True)
    assert max(translation_error_m(T, T_gt) for T in est) < 1e-9
    assert dual.starts == {"previous": 3}


def test_dual_cascade_keeps_the_event_guess_when_it_is_right(scene):
    """The object moves 3 cm per frame and the event net says so: from the event guess the frame net lands on
    the truth, from the previous pose it gets 1.5 cm of the way; the dual cascade keeps the event start."""
    _, _, _, T_gt, _ = scene
    step = np.array([0.03, 0.0, 0.0])
    poses = [make_pose(T_gt[:3, :3], T_gt[:3, 3] + k * step) for k in range(4)]
    dual, est = track(scene, poses, step, dual=True)
    assert max(translation_error_m(T, G) for T, G in zip(est, poses)) < 1e-9
    assert dual.starts == {"event": 3}
    assert np.allclose(invert(est[-1]) @ poses[-1], np.eye(4), atol=1e-9)


def track_at(scene, poses, event_delta_rgb, *, frame_us: int, window_us: int = 33_333, velocity_start=True):
    """``track`` at another frame interval: events of the last ``window_us`` before each frame only."""
    cam, obj, renderer, _, _ = scene
    depths = [renderer.render(obj.mesh, T, cam).depth for T in poses]
    frame_net = OracleFramePredictor(lambda i: poses[i], max_m=0.005)
    tracker = CascadeTracker(FixedEventDelta(event_delta_rgb), frame_net, cam, RIG.T_event_rgb,
                             check=check_for(scene), velocity_start=velocity_start)
    tracker.reset(poses[0])
    out = [poses[0]]
    for i in range(1, len(poses)):
        frame_net.set_frame(i)
        rgb = np.zeros(depths[i].shape + (3,), np.uint8)
        out.append(tracker.step(Observation(rgb, depths[i], np.zeros(0, EVENT_DTYPE), i * frame_us - window_us,
                                            i * frame_us, i)))
    return tracker, out


def test_velocity_start_follows_motion_the_events_did_not_see(scene):
    """10 fps with the paper's pairing: 3 cm per frame, the event net sees the last third (1 cm) and the frame
    net reaches 1.5 cm: the event and previous starts fall behind; the constant-velocity start (the last
    step's delta once more) lands on the truth once two steps' lengths are known (the tracker learns a
    frame's time at its first step)."""
    _, _, _, T_gt, _ = scene
    step = np.array([0.03, 0.0, 0.0])
    poses = [make_pose(T_gt[:3, :3], T_gt[:3, 3] + k * step) for k in range(6)]
    dual, est = track_at(scene, poses, step / 3, frame_us=100_000, velocity_start=False)
    assert translation_error_m(est[-1], poses[-1]) > 0.004  # two starts: behind, and falling further
    tri, est = track_at(scene, poses, step / 3, frame_us=100_000)
    assert translation_error_m(est[1], poses[1]) == pytest.approx(0.005, abs=1e-6)  # no motion known yet
    errors = [translation_error_m(T, G) for T, G in zip(est, poses)]
    assert errors[2] == pytest.approx(0.01, abs=1e-6)
    assert max(errors[3:]) < 1e-9
    assert tri.starts["velocity"] == 3 and tri.starts["event"] == 2


def test_velocity_start_only_where_the_events_saw_too_little(scene):
    """At 30 fps the events cover the whole interval: no velocity start, the same poses as without it; after
    a reset the tracker knows no motion, so the first step after it has no velocity start either."""
    _, _, _, T_gt, _ = scene
    step = np.array([0.01, 0.0, 0.0])
    poses = [make_pose(T_gt[:3, :3], T_gt[:3, 3] + k * step) for k in range(4)]
    with_v, est_v = track_at(scene, poses, step, frame_us=33_333)
    without, est = track_at(scene, poses, step, frame_us=33_333, velocity_start=False)
    assert "velocity" not in with_v.starts
    assert all(np.array_equal(a, b) for a, b in zip(est_v, est))
    with_v.reset(poses[0])
    assert with_v.T_before is None and with_v._velocity_guess(
        Observation(None, None, np.zeros(0, EVENT_DTYPE), 0, 33_333), 100_000) is None
