"""``frame+icp`` / ``cascade+icp``: a checked ICP correction after the learned tracker's step.

Known truth throughout: rendered depth of the object at a known pose, and a
short simulated sequence (Kinect depth model) tracked with oracle networks.
"""

import json

import numpy as np
import pytest

from test_track_icp import scene  # noqa: F401  (the rendered duck of the ICP tracker's tests)

from rgbde.assets import default_object
from rgbde.errors import InputError
from rgbde.geometry import apply_delta, make_pose, rotation_error_deg, translation_error_m
from rgbde.track.icp import Acceptance, refine_pose_icp
from rgbde.track.refine import IcpRefinedTracker

NO_BOUND = Acceptance(max_translation_m=1.0, max_rotation_deg=180.0)  # the fit test alone


def refine(scene, depth, T_init, accept):
    cam, obj, renderer, _, _ = scene
    return refine_pose_icp(depth, cam, obj.mesh, T_init, diameter_m=obj.diameter_m, renderer=renderer, accept=accept)


def occluded_depth(frame, dz_m=0.01):
    """The object's depth with a flat occluder ``dz_m`` in front of its median depth over its left half."""
    v, u = np.nonzero(frame.mask)
    depth = frame.depth.copy()
    depth[v.min() - 5:v.max() + 6, u.min() - 10:int(np.median(u))] = np.median(frame.depth[frame.mask]) - dz_m
    return depth


def test_accepts_a_correction_that_improves_the_fit(scene):
    """A learned pose 4 mm / 2 deg off on clean rendered depth: ICP's correction is kept and lands on the truth."""
    _, _, _, T_gt, frame = scene
    start = apply_delta(T_gt, np.array([0.003, -0.002, 0.002]), np.deg2rad(2.0) * np.array([0.6, 0.0, 0.8]))
    T, accepted, stats = refine(scene, frame.depth, start, Acceptance())
    assert translation_error_m(start, T_gt) > 0.004 and rotation_error_deg(start, T_gt) > 1.9
    assert accepted and stats.reason == "accepted"
    assert translation_error_m(T, T_gt) < 0.001 and rotation_error_deg(T, T_gt) < 0.2
    assert stats.ratio_after > stats.ratio_before and stats.residual_after_m < stats.residual_before_m
    assert stats.correction_m == pytest.approx(float(translation_error_m(T, start)))


def test_a_kept_correction_keeps_the_wrapped_trackers_motion(scene):
    """The kept ICP pose goes to the wrapped tracker through ``correct`` (its motion so far stays, which the
    dual cascade's velocity start needs), not ``reset`` (which forgets it)."""
    from rgbde.events import EVENT_DTYPE
    from rgbde.track.base import Observation

    cam, obj, renderer, T_gt, frame = scene
    start = apply_delta(T_gt, np.array([0.003, -0.002, 0.002]), np.zeros(3))

    class Recording:
        name, lost = "recording", False

        def __init__(self):
            self.calls = []

        def reset(self, T):
            self.calls.append("reset")

        def correct(self, T):
            self.calls.append("correct")
            self.T = T

        def step(self, observation):
            return start

    inner = Recording()
    refined = IcpRefinedTracker(inner, obj.mesh, obj.diameter_m, cam, renderer=renderer)
    rgb = np.zeros(frame.depth.shape + (3,), np.uint8)
    T = refined.step(Observation(rgb, frame.depth, np.zeros(0, EVENT_DTYPE), 0, 33_333))
    assert refined.last_stats.reason == "accepted" and inner.calls == ["correct"]
    assert np.array_equal(inner.T, T) and translation_error_m(T, T_gt) < 0.001


def test_rejects_a_correction_that_worsens_the_fit(scene):
    """An occluder 1 cm in front of half the object pulls ICP 26 deg away from the right pose; the fit
    test alone (no bound) sees fewer inliers and a larger residual and keeps the learned pose."""
    _, _, _, T_gt, frame = scene
    depth = occluded_depth(frame)
    pulled, accepted, _ = refine(scene, depth, T_gt, None)  # ICP's correction, unchecked
    assert accepted and rotation_error_deg(pulled, T_gt) > 10.0
    T, accepted, stats = refine(scene, depth, T_gt, NO_BOUND)
    assert not accepted and stats.reason == "worse fit"
    np.testing.assert_array_equal(T, T_gt)
    assert stats.ratio_after < stats.ratio_before and stats.residual_after_m > stats.residual_before_m
    # a turned duck in the depth is a better fit, not a worse one: the same test keeps that correction
    turned = apply_delta(T_gt, np.zeros(3), np.deg2rad(4.0) * np.array([0.0, 1.0, 0.0]))
    cam, obj, renderer, _, _ = scene
    T, accepted, stats = refine(scene, renderer.render(obj.mesh, turned, cam).depth, T_gt, Acceptance())
    assert accepted and rotation_error_deg(T, turned) < 0.5 and rotation_error_deg(T, T_gt) > 3.5


def test_bounded_correction(scene):
    """ICP recovers a 12 mm offset and a 7 deg turn exactly; a correction beyond the bound is refused."""
    _, _, _, T_gt, frame = scene
    tight = Acceptance(max_translation_m=0.01, max_rotation_deg=5.0)
    start = apply_delta(T_gt, np.array([0.012, 0.0, 0.0]), np.zeros(3))
    T, accepted, stats = refine(scene, frame.depth, start, tight)
    assert not accepted and stats.reason == "too large" and stats.correction_m > 0.0115
    np.testing.assert_array_equal(T, start)
    T, accepted, _ = refine(scene, frame.depth, start, Acceptance())  # the default bound: 2 cm / 15 deg
    assert accepted and translation_error_m(T, T_gt) < 0.001
    turned = apply_delta(T_gt, np.zeros(3), np.deg2rad(7.0) * np.array([0.0, 0.0, 1.0]))
    T, accepted, stats = refine(scene, frame.depth, turned, tight)
    assert not accepted and stats.reason == "too large" and stats.correction_deg > 5.0
    np.testing.assert_array_equal(T, turned)
    T, accepted, _ = refine(scene, frame.depth, turned, Acceptance())
    assert accepted and rotation_error_deg(T, T_gt) < 0.5


def test_no_depth_or_out_of_view_keeps_the_pose(scene):
    _, _, _, T_gt, frame = scene
    for depth, reason in ((None, "no depth"), (np.zeros_like(frame.depth), "few points")):
        T, accepted, stats = refine(scene, depth, T_gt, Acceptance())
        assert not accepted and stats.reason == reason and np.array_equal(T, T_gt)
    gone = make_pose(np.eye(3), [2.0, 0.0, 0.6])
    T, accepted, stats = refine(scene, frame.depth, gone, Acceptance())
    assert not accepted and stats.reason == "out of view" and np.array_equal(T, gone)


# --- on a simulated sequence, with oracle networks --------------------------------------------------------


@pytest.fixture(scope="module")
def seq_path(tmp_path_factory):
    from rgbde.synth.sequence import SequenceConfig, simulate_sequence

    cfg = SequenceConfig(seconds=0.4, seed=3, motion="fast", rgb_scale=0.5, kinect_depth=True)
    return simulate_sequence(tmp_path_factory.mktemp("refine") / "fast.h5", cfg, progress=False)


def oracle_cascade(seq, bias_t_m, bias_rotvec_rad):
    """The cascade with an exact event oracle and an RGB-D oracle that lands ``bias`` off the truth."""
    from oracles import OracleEventPredictor, OracleFramePredictor
    from rgbde.track.learned import CascadeTracker

    t_us = np.asarray(seq.frame_t_us)
    frame = OracleFramePredictor(lambda i: apply_delta(seq.T_rgb_obj[i], bias_t_m, bias_rotvec_rad))
    event = OracleEventPredictor(lambda t: seq.T_rgb_obj[int(np.searchsorted(t_us, t))], seq.T_event_rgb)
    tracker = CascadeTracker(event, frame, seq.rgb_camera, seq.T_event_rgb)
    tracker.before_step = frame.set_frame
    return tracker


@pytest.mark.parametrize("bias_mm, bias_deg", [(4.0, 2.0), (0.0, 0.0)])
def test_oracle_cascade_with_icp_never_does_worse_than_the_cascade(seq_path, bias_mm, bias_deg):
    """Kinect-model depth, the paper's protocol at 30 and 10 fps and a reset before every frame: the
    refined cascade fails no more often than the cascade. An RGB-D net 4 mm / 2 deg off is corrected on
    every frame, to under 1 mm on average; an exact one is left alone on most frames (unchecked ICP moves
    every one by the depth noise, 0.1-0.3 mm) and never moved by more than 0.5 mm."""
    from rgbde.io import load_sequence
    from rgbde.track.evaluate import track_sequence

    obj = default_object()
    bias_t = np.array([0.6, -0.64, 0.48]) * 1e-3 * bias_mm
    bias_r = np.deg2rad(bias_deg) * np.array([0.0, 0.6, 0.8])
    with load_sequence(seq_path) as seq:
        for fps, every in ((30, True), (30, False), (10, False)):
            cascade = oracle_cascade(seq, bias_t, bias_r)
            base = track_sequence(cascade, seq, fps=fps, reset_every_frame=every, before_step=cascade.before_step)
            refined = IcpRefinedTracker(oracle_cascade(seq, bias_t, bias_r), obj.mesh, obj.diameter_m,
                                        seq.rgb_camera)
            run = track_sequence(refined, seq, fps=fps, reset_every_frame=every, before_step=refined.before_step)
            assert run.failures <= base.failures == 0
            te, te_base = run.trans_err_m[1:], base.trans_err_m[1:]
            if bias_mm:
                assert np.all(te < te_base) and np.all(run.rot_err_deg[1:] < base.rot_err_deg[1:])
                assert te_base.mean() > 3.9e-3 and te.mean() < 1e-3 and run.rot_err_deg[1:].mean() < 0.6
            else:
                assert te_base.max() < 1e-9
                assert np.mean(te > 1e-6) <= 0.25 and te.max() < 5e-4 and run.rot_err_deg[1:].max() < 0.5
                assert refined.reasons["worse fit"] >= 0.75 * (len(run.kept) - 1)


def test_tracker_names_through_the_factory(seq_path):
    from rgbde.io import load_sequence
    from rgbde.track.factory import TRACKERS, tracker_factory
    from rgbde.track.learned import CascadeTracker, FrameTracker

    assert {"frame+icp", "cascade+icp", "cascade-dual+icp"} <= set(TRACKERS)
    with load_sequence(seq_path) as seq:
        for name, inner in (("cascade+icp", CascadeTracker), ("frame+icp", FrameTracker),
                            ("cascade-dual+icp", CascadeTracker)):
            tracker = tracker_factory(name, threads=1)(seq)
            assert isinstance(tracker, IcpRefinedTracker) and isinstance(tracker.tracker, inner)
            assert tracker.name == name
        assert tracker.tracker.check is not None and tracker_factory("cascade", threads=1)(seq).check is None
    with pytest.raises(InputError, match="unknown tracker 'event\\+icp'"):
        tracker_factory("event+icp")


def test_evaluate_track_and_stream_take_plus_names(seq_path, tmp_path, capsys):
    """``rgbde evaluate --trackers icp,cascade+icp``: JSON keys, plots and video; ``rgbde track``; streaming."""
    from rgbde.cli.main import main
    from rgbde.io import load_sequence
    from rgbde.track.evaluate import track_sequence
    from rgbde.track.factory import tracker_factory
    from rgbde.track.protocol import Protocol
    from rgbde.track.stream import replay

    out = tmp_path / "res"
    assert main(["evaluate", "--data", str(seq_path), "--trackers", "icp,cascade+icp", "--fps", "30,15",
                 "--out", str(out), "--json", "--threads", "1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["failures"]) == {"icp", "cascade+icp"}
    assert set(summary["failures"]["cascade+icp"]) == {"30", "15"}
    assert summary["failures"]["cascade+icp"]["30"] <= 12
    assert summary["per_frame_errors"]["cascade+icp"]["slow"]["trans_err_mm"] < 5.0
    assert json.loads((out / "results.json").read_text())["failures"] == summary["failures"]
    for name in ("failures.png", "error_vs_speed.png", "fast_overlay.mp4"):
        assert (out / name).stat().st_size > 500, name
    poses = tmp_path / "p.npy"
    assert main(["track", "--data", str(seq_path), "--tracker", "frame+icp", "--out", str(poses), "--threads",
                 "1"]) == 0
    assert np.load(poses).shape == (13, 4, 4)
    with load_sequence(seq_path) as seq:  # the streaming path gives the offline poses
        never = Protocol(name="none", max_translation_m=np.inf, max_rotation_deg=np.inf)
        offline = track_sequence(tracker_factory("frame+icp", threads=1)(seq), seq, protocol=never).T_est
        streamed = replay(tracker_factory("frame+icp", threads=1)(seq), seq).poses
    np.testing.assert_allclose(np.asarray(streamed), offline, atol=1e-9)
    np.testing.assert_allclose(np.load(poses), offline, atol=1e-9)
