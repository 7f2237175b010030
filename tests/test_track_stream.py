"""Fast path vs reference path, streaming replay vs offline tracking, the event buffer."""

import json

import numpy as np
import pytest

from rgbde.cli.main import main
from rgbde.errors import InputError
from rgbde.events import make_events
from rgbde.geometry import rotation_error_deg
from rgbde.io import load_sequence
from rgbde.learn.weights import shipped_path
from rgbde.synth.sequence import SequenceConfig, simulate_sequence
from rgbde.track.backends import load_net
from rgbde.track.evaluate import track_sequence
from rgbde.track.factory import tracker_factory
from rgbde.track.protocol import Protocol
from rgbde.track.stream import EventBuffer, StreamingTracker, replay

NEVER_RESET = Protocol(name="none", max_translation_m=np.inf, max_rotation_deg=np.inf)


@pytest.fixture(scope="module")
def seq_path(tmp_path_factory):
    cfg = SequenceConfig(seconds=0.3, seed=5, motion="fast", rgb_scale=0.5, kinect_depth=True)
    return simulate_sequence(tmp_path_factory.mktemp("stream") / "fast.h5", cfg, progress=False)


# ------------------------------------------------------------------ backends


@pytest.mark.parametrize("kind", ["event", "frame"])
def test_onnx_runtime_matches_eager_pytorch(kind):
    ref, meta = load_net(shipped_path(kind), kind, backend="torch", threads=1)
    fast, _ = load_net(shipped_path(kind), kind, backend="onnx", threads=1)
    rng = np.random.default_rng(1)
    size = meta["input_size"]
    for _ in range(3):
        xs = [rng.normal(size=(1, 9 if k == "spikes" else 4, size, size)).astype(np.float32) * 2
              for k in meta["input_keys"]]
        y_ref, y_fast = ref(*xs), fast(*xs)
        assert y_ref.shape == (6,) and np.all(np.abs(y_ref) <= 1.0)
        np.testing.assert_allclose(y_fast, y_ref, atol=1e-4)


def test_unknown_backend_is_refused():
    with pytest.raises(InputError, match="backend"):
        load_net(shipped_path("event"), "event", backend="tensorrt")
    with pytest.raises(InputError, match="backend"):
        tracker_factory("cascade", backend="nope")


def test_fast_path_tracks_like_the_reference_path(seq_path):
    """Reset to the truth before every frame: per-frame poses of both paths agree to 1 mm / 0.01 deg.

    The RGB-D step's input is a step function of the pose it starts from
    (among other things the depth crop samples nearest pixels and the inputs
    are float16), so the event step's float-rounding difference (~0.003 deg)
    moves it by a sample on the odd frame: measured with the round-21 weights,
    0.10 deg on one of 9 frames, 0.02 deg or less on the rest (median 0.002;
    the frame tracker alone agrees to 0.003 deg). Hence a tight median and a
    looser maximum.
    """
    with load_sequence(seq_path) as seq:
        runs = {b: track_sequence(tracker_factory("cascade", backend=b, threads=1)(seq), seq,
                                  reset_every_frame=True) for b in ("torch", "onnx")}
    a, b = runs["torch"].T_est, runs["onnx"].T_est
    assert np.max(np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)) < 1e-3
    rot = np.array([rotation_error_deg(x, y) for x, y in zip(a, b)])
    assert np.median(rot) < 0.01 and rot.max() < 0.3
    assert runs["torch"].failures == runs["onnx"].failures


# ------------------------------------------------------------------ streaming


def test_event_buffer_windows_and_order():
    buf = EventBuffer(horizon_us=100)
    t = np.arange(0, 300, 3)
    ev = make_events(t % 7, t % 5, t, np.where(t % 2 == 0, 1, -1))
    for lo in range(0, 300, 30):
        buf.push(ev[(ev["t"] >= lo) & (ev["t"] < lo + 30)])
    got = buf.window(200, 260)
    np.testing.assert_array_equal(got, ev[(ev["t"] >= 200) & (ev["t"] < 260)])
    assert buf.window(0, 50).size == 0  # let go: older than the horizon
    assert len(buf) < len(ev)
    with pytest.raises(InputError, match="time order"):
        buf.push(ev[:5])
    with pytest.raises(InputError, match="dtype"):
        buf.push(np.zeros(3))


def test_streaming_replay_equals_offline_tracking(seq_path):
    with load_sequence(seq_path) as seq:
        offline = track_sequence(tracker_factory("cascade", threads=1)(seq), seq, protocol=NEVER_RESET)
        report = replay(tracker_factory("cascade", threads=1)(seq), seq, realtime=False, packet_us=700)
    np.testing.assert_array_equal(report.frame_index, np.arange(len(offline.T_est)))
    np.testing.assert_array_equal(report.poses, offline.T_est)
    assert report.dropped == []


class _SlowRecordingTracker:
    """Takes ``seconds`` per step and records the event windows it was given."""

    name = "slow"
    lost = False

    def __init__(self, seconds):
        self.seconds, self.T, self.seen = seconds, np.eye(4), []

    def reset(self, T):
        self.T = np.array(T)

    def step(self, obs):
        import time

        self.seen.append((obs.index, obs.t0_us, obs.t1_us, obs.events.copy()))
        time.sleep(self.seconds)
        return self.T.copy()


def test_realtime_replay_drops_overtaken_frames_and_delivers_whole_windows(seq_path):
    with load_sequence(seq_path) as seq:
        tracker = _SlowRecordingTracker(seconds=0.1)  # 3 frame periods per step at 30 fps
        report = replay(tracker, seq, realtime=True)
        assert len(report.dropped) >= 1
        tracked = list(report.frame_index[1:])
        assert sorted(set(tracked) | set(report.dropped)) == list(range(1, seq.num_frames))
        assert not set(tracked) & set(report.dropped)
        assert np.all(np.diff(report.frame_index) > 0)
        for index, t0, t1, events in tracker.seen:
            np.testing.assert_array_equal(events, seq.events_between(t0, t1))
            assert t1 == int(seq.frame_t_us[index]) and t1 - t0 == 33_333
    assert report.summary()["latency_p50_ms"] >= 100.0  # a pose can come no sooner than its step


def test_streaming_tracker_on_a_frame_without_events():
    class Echo:
        name, lost = "echo", False

        def reset(self, T):
            self.T = T

        def step(self, obs):
            assert obs.events.size == 0 and obs.t1_us - obs.t0_us == 33_333
            return self.T

    s = StreamingTracker(Echo())
    s.reset(np.eye(4))
    assert np.array_equal(s.push_frame(None, None, 50_000), np.eye(4))


def test_track_realtime_cli(seq_path, tmp_path, capsys):
    out = tmp_path / "poses.npy"
    assert main(["track", "--data", str(seq_path), "--tracker", "icp", "--realtime", "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 10 and summary["tracked"] + summary["dropped"] == 10
    assert summary["peak_rss_mb"] > 0 and summary["latency_p50_ms"] > 0
    assert np.load(out).shape == (10, 4, 4)


def test_track_defaults_to_the_best_tracker_for_the_job(seq_path, tmp_path, capsys):
    """Offline ``rgbde track`` runs cascade-dual+icp; at the recorded rate (``--realtime``), cascade-live."""
    assert main(["track", "--data", str(seq_path), "--out", str(tmp_path / "a.npy"), "--json", "--threads", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["tracker"] == "cascade-dual+icp"
    assert main(["track", "--data", str(seq_path), "--realtime", "--out", str(tmp_path / "b.npy"), "--json",
                 "--threads", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["tracker"] == "cascade-live"


def test_thread_count_follows_the_environment(monkeypatch):
    from rgbde.track.backends import default_threads

    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.delenv("RGBDE_THREADS", raising=False)
    assert default_threads() == 1
    monkeypatch.setenv("RGBDE_THREADS", "3")
    assert default_threads() == 3  # ours first
    monkeypatch.delenv("RGBDE_THREADS")
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert 1 <= default_threads() <= 2


def test_continuous_stream_steps_on_every_event_since_the_last_tracked_frame(seq_path):
    """Frames dropped while the tracker is busy leave no gap: each step gets the events since the last one."""
    with load_sequence(seq_path) as seq:
        tracker = _SlowRecordingTracker(seconds=0.1)
        report = replay(tracker, seq, realtime=True, continuous=True)
        assert len(report.dropped) >= 1
        t_frames = np.asarray(seq.frame_t_us, dtype=np.int64)
        previous = int(t_frames[0])
        for index, t0, t1, events in tracker.seen:
            assert t0 == previous and t1 == int(t_frames[index])  # contiguous windows, whatever was dropped
            np.testing.assert_array_equal(events, seq.events_between(t0, t1))
            previous = t1
        assert any(t1 - t0 > 40_000 for _, t0, t1, _ in tracker.seen)  # a window spanning a dropped frame


def test_continuous_streaming_replay_equals_offline_continuous_tracking(seq_path):
    """Offline replay in continuous mode gives the poses of ``track_sequence`` with the continuous pairing,
    here at 10 fps (every third frame), where the event net steps three times per frame."""
    continuous = Protocol(name="none", max_translation_m=np.inf, max_rotation_deg=np.inf,
                          event_window="since_previous")
    with load_sequence(seq_path) as seq:
        offline = track_sequence(tracker_factory("event", threads=1)(seq), seq, fps=10, protocol=continuous)
        paper = track_sequence(tracker_factory("event", threads=1)(seq), seq, fps=10, protocol=NEVER_RESET)
        report = replay(tracker_factory("event", threads=1)(seq), seq, realtime=False, packet_us=700,
                        frames=offline.kept, continuous=True)
    np.testing.assert_array_equal(report.frame_index, offline.kept)
    np.testing.assert_array_equal(report.poses, offline.T_est)
    assert not np.allclose(paper.T_est[1:], offline.T_est[1:])  # the pairing really differs
