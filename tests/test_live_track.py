"""rgbde track --live on localhost: a sequence's events over DV's TCP protocol, its frames from a playback
source; the poses equal offline tracking of the same frames and events."""

import json
import socket
import subprocess
import sys

import numpy as np
import pytest

from rgbde.cli.main import main
from rgbde.io import load_sequence
from rgbde.synth.sequence import SequenceConfig, simulate_sequence
from rgbde.track.factory import tracker_factory
from rgbde.track.stream import replay


@pytest.fixture(scope="module")
def seq_path(tmp_path_factory):
    cfg = SequenceConfig(seconds=0.5, seed=5, motion="fast", rgb_scale=0.5, kinect_depth=True)
    return simulate_sequence(tmp_path_factory.mktemp("live") / "fast.h5", cfg, progress=False)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(events, port: int, *extra) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "rgbde.live.serve", str(events), "--port", str(port), *extra],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().startswith("serving")
    return proc


def test_live_poses_equal_offline_tracking(seq_path, tmp_path, capsys):
    port = free_port()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(5.0)
    server = serve(seq_path, port, "--speed", "0.1")  # 5 s: the tracker keeps up with several frames
    out = tmp_path / "poses.npy"
    rc = main(["track", "--live", "--kinect", str(seq_path), "--speed", "0.1", "--events", f"tcp://127.0.0.1:{port}",
               "--threads", "1", "--out", str(out), "--json", "--max-event-wait-ms", "5000",
               "--poses-to", f"udp://127.0.0.1:{listener.getsockname()[1]}"])
    server.wait(timeout=30)
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    summary = json.loads(captured.out)
    assert summary["protocol"] == "continuous" and summary["tracker"] == "cascade-live"  # the live defaults
    idx = np.array(summary["frame_index"])
    poses = np.load(out)
    with load_sequence(seq_path) as seq:
        n = seq.num_frames
        assert len(idx) == len(poses) >= 3 and np.all(np.diff(idx) > 0)
        # every frame that arrived was tracked or counted as dropped (the last may be cut by the stream's end)
        assert summary["frames"] - summary["tracked"] - summary["dropped"] in (0, 1)
        assert summary["frames"] >= n - 1
        np.testing.assert_array_equal(summary["t_us"], np.asarray(seq.frame_t_us)[idx])
        # offline: the same frames and events, through the same streaming tracker
        tracker = tracker_factory("cascade-live", threads=1)(seq)
        ref = replay(tracker, seq, realtime=False, frames=idx, continuous=True)
    np.testing.assert_array_equal(ref.frame_index, idx)
    np.testing.assert_allclose(poses, ref.poses, atol=1e-9)
    # one JSON line per pose on the socket
    lines = [json.loads(listener.recv(65536)) for _ in range(len(idx))]
    assert [m["frame"] for m in lines] == idx.tolist()
    np.testing.assert_allclose(np.array([m["T_rgb_obj"] for m in lines]), poses, atol=1e-8)
    listener.close()


def test_live_bad_input_is_one_line(seq_path, tmp_path, capsys):
    base = ["track", "--live", "--out", str(tmp_path / "p.npy")]
    cases = [
        (["--kinect", str(seq_path), "--events", f"tcp://127.0.0.1:{free_port()}"], "is unreachable"),
        (["--kinect", str(seq_path)], "--events: is needed with --live"),
        (["--kinect", "device", "--events", "usb", "--rig", str(tmp_path / "none.json")], "--rig: "),
        (["--kinect", str(seq_path), "--events", "usb"], "no iniVation camera is attached"),
        (["--kinect", str(seq_path), "--events", "tcp://127.0.0.1:1", "--poses-to", "http://x"], "--poses-to"),
    ]
    for extra, message in cases:
        assert main(base + extra) == 2, extra
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, (extra, err)
    assert not (tmp_path / "p.npy").exists()
