"""The evaluation protocol on synthetic pose arrays with known failure counts."""

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.geometry import apply_delta, make_pose
from rgbde.track.protocol import Protocol, event_windows, kept_frames, run_protocol


def gt_poses(n):
    return np.stack([make_pose(np.eye(3), [0.01 * i, 0, 0.6]) for i in range(n)])


class DriftingTracker:
    """Adds a fixed error to the previous estimate at every step: the error grows until a reset."""

    def __init__(self, T_gt, drift_m):
        self.T_gt, self.drift = T_gt, drift_m

    def reset(self, T):
        self.offset = 0.0

    def step(self, k, i, prev):
        # The estimate is the truth plus an offset that grows each frame since the last reset.
        self.offset += self.drift
        return apply_delta(self.T_gt[i], np.array([self.offset, 0, 0]), np.zeros(3))


def test_paper_protocol_counts_failures_and_resets():
    T = gt_poses(31)
    tr = DriftingTracker(T, 0.011)  # 11, 22, 33 mm: fails every 3rd step
    run = run_protocol(tr.step, tr.reset, T, kept_frames(31, 30, 30))
    assert run.failures == 10
    np.testing.assert_array_equal(np.flatnonzero(run.failed), np.arange(3, 31, 3))
    np.testing.assert_array_equal(run.failed, run.reset)


def test_released_protocol_resets_after_seven_consecutive_failures():
    T = gt_poses(31)
    tr = DriftingTracker(T, 0.05)  # fails every step under 3 cm; released threshold 0.3 m
    run = run_protocol(tr.step, tr.reset, T, kept_frames(31, 30, 30), protocol=Protocol.named("released"))
    # errors 5, 10, ..., 30 cm: 0.30 is not > 0.3; 35 cm on step 7 fails, ... reset after 7 consecutive.
    assert run.failed[:7].sum() == 0
    assert run.failed[7:14].all() and run.reset[13] and not run.reset[7:13].any()


def test_downsampling_keeps_every_kth_frame_and_rejects_odd_rates():
    np.testing.assert_array_equal(kept_frames(10, 30, 15), [0, 2, 4, 6, 8])
    np.testing.assert_array_equal(kept_frames(10, 30, 10), [0, 3, 6, 9])
    with pytest.raises(InputError, match="whole frames"):
        kept_frames(10, 30, 20)


def test_fewer_frames_fewer_failures_per_drift_rate():
    T = gt_poses(61)
    counts = {}
    for fps in (30, 15, 10):
        tr = DriftingTracker(T, 0.011)
        counts[fps] = run_protocol(tr.step, tr.reset, T, kept_frames(61, 30, fps)).failures
    assert counts == {30: 20, 15: 10, 10: 6}


def test_event_windows_pair_with_frames():
    t = np.arange(10) * 33_333 + 500_000  # a sequence whose first frame is at 0.5 s
    kept = kept_frames(10, 30, 15)
    w = event_windows(t, kept)
    np.testing.assert_array_equal(w[:, 1], t[kept])
    np.testing.assert_array_equal(w[:, 1] - w[:, 0], 33_333)  # always 33 ms, whatever the rate
    w2 = event_windows(t, kept, Protocol.named("released"))
    np.testing.assert_array_equal(w2[:-1, 1], t[kept][1:])
    assert w2[0, 0] == t[0]
    w3 = event_windows(t, kept, Protocol.named("continuous"))  # every event since the previous kept frame
    np.testing.assert_array_equal(w3[:, 1], t[kept])
    np.testing.assert_array_equal(w3[1:, 0], t[kept][:-1])
    assert w3[0, 1] - w3[0, 0] == 33_333
    with pytest.raises(InputError, match="continuous"):
        Protocol.named("fast")
    with pytest.raises(InputError, match="unknown event window"):
        event_windows(t, kept, Protocol(event_window="after"))


def test_reset_every_frame_measures_single_step_errors():
    T = gt_poses(11)
    tr = DriftingTracker(T, 0.011)
    run = run_protocol(tr.step, tr.reset, T, kept_frames(11, 30, 30), reset_every_frame=True)
    np.testing.assert_allclose(run.trans_err_m[1:], 0.011)
    assert run.failures == 0
