"""End-to-end smoke run: simulate a short sequence, evaluate icp and an oracle cascade, write outputs."""

import json

import numpy as np
import pytest

from rgbde.cli.main import main
from rgbde.io import load_sequence
from rgbde.synth.sequence import SequenceConfig, simulate_sequence
from rgbde.track.evaluate import evaluate_sequences, failure_table, summarise
from rgbde.track.learned import CascadeTracker

from oracles import OracleEventPredictor, OracleFramePredictor, StillTracker


@pytest.fixture(scope="module")
def seq_path(tmp_path_factory):
    cfg = SequenceConfig(seconds=0.4, seed=3, motion="fast", rgb_scale=0.5, kinect_depth=True)
    return simulate_sequence(tmp_path_factory.mktemp("ev") / "fast.h5", cfg, progress=False)


def oracle_cascade(seq):
    frame = OracleFramePredictor(lambda i: seq.T_rgb_obj[i], max_m=0.02, max_rad=np.deg2rad(20))
    t_us = np.asarray(seq.frame_t_us)

    def pose_at(t):  # truth at any frame time
        return seq.T_rgb_obj[int(np.searchsorted(t_us, t))]

    tracker = CascadeTracker(OracleEventPredictor(pose_at, seq.T_event_rgb), frame, seq.rgb_camera, seq.T_event_rgb)
    tracker.before_step = frame.set_frame
    return tracker


def test_evaluate_icp_and_oracle_cascade(seq_path):
    from rgbde.track.factory import tracker_factory

    with load_sequence(seq_path) as seq:
        results = evaluate_sequences({"fast": seq}, {"icp": tracker_factory("icp"), "oracle": oracle_cascade,
                                                     "still": lambda seq: StillTracker()}, (30, 15), progress=False)
    s = summarise(results)
    assert s["frames"] == {"30": 12, "15": 6}
    assert s["failures"]["oracle"] == {"30": 0, "15": 0}
    assert s["mean_trans_err_mm"]["oracle"]["30"] < 1e-6
    # The motion is fast enough that keeping the last pose fails (5 of 12 frames at 30 fps, 4 of 6 at 15);
    # ICP on the simulated Kinect depth follows it (0 failures, about 0.2 mm / 0.4 deg).
    assert s["failures"]["still"]["30"] >= 4 and s["failures"]["still"]["15"] >= 3
    assert s["failures"]["icp"]["30"] <= 1 and s["failures"]["icp"]["15"] <= 1
    for fps in ("30", "15"):
        assert s["mean_trans_err_mm"]["icp"][fps] < 1.0 < s["mean_trans_err_mm"]["still"][fps]
        assert s["mean_rot_err_deg"]["icp"][fps] < 1.0 < s["mean_rot_err_deg"]["still"][fps]
    assert "| oracle | 0 | 0 |" in failure_table(s)
    pf = s["per_frame_errors"]["oracle"]
    assert pf["slow"]["frames"] + pf["fast"]["frames"] == 12
    assert all(g["trans_err_mm"] < 1e-6 for g in pf.values() if g["frames"])


def test_evaluate_cli_writes_results_plots_and_video(seq_path, tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["evaluate", "--data", str(seq_path), "--trackers", "icp", "--fps", "30,15", "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["failures"]["icp"]) == {"30", "15"}
    for name in ("results.json", "failures.png", "error_vs_speed.png", "fast_overlay.mp4"):
        assert (out / name).stat().st_size > 500, name
    assert main(["track", "--data", str(seq_path), "--tracker", "icp", "--out", str(tmp_path / "p.npy")]) == 0
    assert np.load(tmp_path / "p.npy").shape == (13, 4, 4)


def test_evaluate_cli_continuous_protocol_is_the_library_protocol(seq_path, capsys):
    """``--protocol continuous`` reaches the evaluation: the CLI's errors are the library's with that
    protocol, and differ from the paper pairing's at 10 fps (three event steps per frame instead of one)."""
    from rgbde.track.factory import tracker_factory
    from rgbde.track.protocol import Protocol

    assert main(["evaluate", "--data", str(seq_path), "--trackers", "event", "--fps", "10", "--protocol",
                 "continuous", "--no-video", "--threads", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["protocol"] == "continuous"
    with load_sequence(seq_path) as seq:
        lib = {name: summarise(evaluate_sequences({"fast": seq}, {"event": tracker_factory("event", threads=1)},
                                                  (10,), protocol=Protocol.named(name), per_frame=False,
                                                  progress=False))
               for name in ("continuous", "paper")}
    got = summary["mean_trans_err_mm"]["event"]["10"]
    assert got == pytest.approx(lib["continuous"]["mean_trans_err_mm"]["event"]["10"], abs=1e-9)
    assert got != pytest.approx(lib["paper"]["mean_trans_err_mm"]["event"]["10"], abs=1e-3)
