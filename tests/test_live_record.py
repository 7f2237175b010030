"""rgbde record on playback sources (a Kinect MKV at its rate, events over DV's TCP protocol on localhost):
the recording reads back, converts, and stays readable when a source stops mid-run or on Ctrl-C."""

import json
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rgbde.cli.main import main
from rgbde.events import make_events
from rgbde.io import load_sequence
from rgbde.recordings.aedat4 import Aedat4Events
from rgbde.recordings.event_files import write_events
from rgbde.recordings.mkv import KinectRecording
from rgbde.recordings.mkv_write import FRAME_PERIOD_NS, K4aMkvWriter, k4a_blocks, k4a_layout_of
from test_kinect_sdk import sdk_view

DATA = Path(__file__).parent / "data" / "kinect" / "pyk4a_recording.mkv"
PERIOD_US = 33_333


def repeated_mkv(dst: Path, n: int) -> Path:
    """pyk4a's one-capture recording, colour and depth, repeated ``n`` times at 30 fps (frame k at +k * 33 333 us),
    written as libk4arecord lays out a 30 fps recording (``rgbde.recordings.mkv_write``)."""
    rec = KinectRecording(DATA)
    tracks, tags, attachments = k4a_layout_of(rec, ("COLOR", "DEPTH"))
    tracks = [replace(t, frame_period_ns=FRAME_PERIOD_NS[30]) for t in tracks]
    blocks = list(k4a_blocks(rec, ("COLOR", "DEPTH")))
    with K4aMkvWriter(dst, tracks, tags=tags, attachments=attachments) as out:
        for k in range(n):
            for name, t_us, data, _ in blocks:
                out.write(name, t_us + k * PERIOD_US, data)  # the Kinect's time base is 1 us
    return dst


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(events: Path, port: int, *extra) -> subprocess.Popen:
    """``python -m rgbde.live.serve`` on ``port``, once it listens."""
    proc = subprocess.Popen([sys.executable, "-m", "rgbde.live.serve", str(events), "--port", str(port), *extra],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().startswith("serving")
    return proc


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("record")
    rng = np.random.default_rng(0)
    n = 60_000  # 2 s of events, 30 per ms, from the DAVIS epoch-like clock
    t = np.sort(rng.integers(1_700_000_000_000_000, 1_700_000_002_000_000, n))
    ev = make_events(rng.integers(0, 346, n), rng.integers(0, 260, n), t, rng.integers(0, 2, n))
    write_events(ev, root / "events.h5", sensor_size=(346, 260))
    rig = {"reference": "rgb", "cameras": {"event": {
        "camera": {"width": 346, "height": 260, "fx": 260.0, "fy": 260.0, "cx": 172.5, "cy": 129.5,
                   "distortion": "none", "coeffs": []},
        "T_cam_ref": [[1, 0, 0, -0.06], [0, 1, 0, 0.04], [0, 0, 1, 0], [0, 0, 0, 1]]}},
        "serials": {"kinect": "001514394512"}}
    (root / "rig.json").write_text(json.dumps(rig))
    return {"root": root, "events": ev, "events_file": root / "events.h5", "rig": root / "rig.json",
            "mkv6": repeated_mkv(root / "six.mkv", 6), "mkv60": repeated_mkv(root / "sixty.mkv", 60)}


def test_repeated_mkv_reads_back_exactly(inputs):
    rec = KinectRecording(inputs["mkv6"])
    t = [c.t_us for c in rec.captures(("color", "depth"), decode=False)]
    assert t == [800_222 + k * PERIOD_US for k in range(6)]
    assert rec.tracks["depth"].pix_fmt == "gray16be" and rec.has_calibration


def test_record_then_convert_round_trip(inputs, tmp_path, capsys):
    port = free_port()
    server = serve(inputs["events_file"], port, "--speed", "0.5")  # 4 s of events: the 2 s MKV ends first
    out = tmp_path / "REC"
    rc = main(["record", "--rig", str(inputs["rig"]), "--out", str(out), "--kinect", str(inputs["mkv60"]),
               "--events", f"tcp://127.0.0.1:{port}", "--json"])
    server.wait(timeout=30)
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["num_frames"] == 60 and summary["stopped"] == "kinect: ended"
    clock = json.loads((out / "clock.json").read_text())
    assert clock["frame_device_t_us"] == [800_222 + k * PERIOD_US for k in range(60)]
    assert clock["kinect"]["num_samples"] == 60 and clock["events"]["num_samples"] > 0
    # The MKV holds the captures, bit for bit, laid out as the SDK's playback needs; the AEDAT 4 file the events
    # that arrived, in order.
    codecs, first_tags = sdk_view(out / "kinect.mkv")
    assert codecs == {"COLOR": "V_MS/VFW/FOURCC", "DEPTH": "V_MS/VFW/FOURCC"}
    assert {"K4A_COLOR_MODE", "K4A_DEPTH_MODE", "K4A_START_OFFSET_NS", "K4A_CALIBRATION_FILE"} <= set(first_tags)
    rec = KinectRecording(out / "kinect.mkv")
    assert [c.t_us for c in rec.captures(("color", "depth"), decode=False)] == clock["frame_device_t_us"]
    src = KinectRecording(inputs["mkv6"]).captures(("color", "depth"))
    for a, b in zip(src, rec.captures(("color", "depth"))):
        assert np.array_equal(a.color.image, b.color.image) and np.array_equal(a.depth.image, b.depth.image)
    recorded = Aedat4Events(out / "events.aedat4").window(0, 2**62)
    assert len(recorded) == summary["num_events"] == clock["num_events"] > 0
    np.testing.assert_array_equal(recorded, inputs["events"][:len(recorded)])
    # The offset the clocks gave is in the recording's rig file, and convert reads the folder.
    rig = json.loads((out / "rig.json").read_text())
    assert rig["sync"] == {"offset_us": clock["frame_to_event_offset_us"]}
    seq_path = tmp_path / "seq.h5"
    assert main(["convert", "--kinect", str(out), "--max-frames", "4", "--out", str(seq_path), "--json"]) == 0
    with load_sequence(seq_path) as seq:
        assert seq.num_frames == 4
        np.testing.assert_array_equal(seq.frame_t_us,
                                      np.array(clock["frame_device_t_us"][:4]) + rig["sync"]["offset_us"])
        assert seq.num_events == len(recorded)


def test_event_source_that_disappears_leaves_a_readable_recording(inputs, tmp_path, capsys):
    port = free_port()
    server = serve(inputs["events_file"], port, "--stop-after-us", "100000")
    out = tmp_path / "REC"
    rc = main(["record", "--rig", str(inputs["rig"]), "--out", str(out), "--kinect", str(inputs["mkv60"]),
               "--speed", "0.25", "--events", f"tcp://127.0.0.1:{port}", "--json"])
    server.wait(timeout=30)
    captured = capsys.readouterr()
    assert rc == 0 and "stopped sending" in captured.err
    clock = json.loads((out / "clock.json").read_text())
    assert clock["stopped_on_error"] and clock["stopped"].startswith("events:")
    n = clock["num_frames"]
    assert 0 < n < 60  # the 8 s playback was cut where the events stopped
    caps = list(KinectRecording(out / "kinect.mkv").captures(("color", "depth"), decode=False))
    assert [c.t_us for c in caps] == clock["frame_device_t_us"]
    recorded = Aedat4Events(out / "events.aedat4").window(0, 2**62)
    t_end = inputs["events"]["t"][0] + 100_000
    np.testing.assert_array_equal(recorded, inputs["events"][inputs["events"]["t"] <= t_end])


def test_ctrl_c_keeps_the_recording(inputs, tmp_path):
    port = free_port()
    server = serve(inputs["events_file"], port)
    out = tmp_path / "REC"
    proc = subprocess.Popen([sys.executable, "-m", "rgbde.cli.main", "record", "--rig", str(inputs["rig"]),
                             "--out", str(out), "--kinect", str(inputs["mkv60"]), "--speed", "0.25", "--events",
                             f"tcp://127.0.0.1:{port}", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert "Ctrl-C stops" in proc.stderr.readline()
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    stdout, _ = proc.communicate(timeout=60)
    server.wait(timeout=30)
    assert proc.returncode == 0
    summary = json.loads(stdout)
    assert summary["stopped"] == "interrupted (Ctrl-C)" and 0 < summary["num_frames"] < 60
    caps = list(KinectRecording(out / "kinect.mkv").captures(("color", "depth"), decode=False))
    assert len(caps) == summary["num_frames"]
    assert len(Aedat4Events(out / "events.aedat4").window(0, 2**62)) == summary["num_events"]


@pytest.mark.parametrize("flag, value, message", [
    ("--events", "tcp://127.0.0.1:{port}", "is unreachable"),
    ("--events", "udp://x", "unknown event source"),
    ("--events", "usb", "usb: no iniVation camera is attached"),
    ("--kinect", "device", "--kinect device: "),
    ("--kinect", "missing.mkv", "no such file"),
    ("--rig", "missing_rig.json", "--rig: missing_rig.json: no such file"),
])
def test_bad_sources_are_one_line_and_exit_2(inputs, tmp_path, capsys, flag, value, message):
    args = {"--rig": str(inputs["rig"]), "--kinect": str(inputs["mkv6"]), "--events": "tcp://127.0.0.1:1"}
    args[flag] = value.format(port=free_port())
    argv = ["record", "--out", str(tmp_path / "REC")] + [x for kv in args.items() for x in kv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "REC").exists()


def test_rig_serial_that_does_not_match_is_refused(inputs, tmp_path, capsys):
    rig = json.loads(inputs["rig"].read_text())
    rig["serials"] = {"kinect": "000000000001"}
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    port = free_port()
    server = serve(inputs["events_file"], port)
    try:
        assert main(["record", "--rig", str(tmp_path / "rig.json"), "--out", str(tmp_path / "REC"), "--kinect",
                     str(inputs["mkv6"]), "--events", f"tcp://127.0.0.1:{port}"]) == 2
    finally:
        server.kill()
        server.wait()
    err = capsys.readouterr().err
    assert "calibrated for kinect camera 000000000001" in err and "001514394512" in err


def test_track_live_replays_a_recording_and_records_it_again(inputs, tmp_path, capsys):
    """``rgbde track --data REC/`` (= ``--live --kinect REC/``): the recording's MKV, rig and events replayed
    live; ``--record``
    writes what the run took, and it reads back."""
    port = free_port()
    server = serve(inputs["events_file"], port, "--speed", "0.5")
    rec = tmp_path / "REC"
    assert main(["record", "--rig", str(inputs["rig"]), "--out", str(rec), "--kinect", str(inputs["mkv60"]),
                 "--events", f"tcp://127.0.0.1:{port}", "--json"]) == 0
    server.wait(timeout=30)
    capsys.readouterr()
    T_init = np.eye(4)
    T_init[:3, 3] = (0.0, 0.0, 0.8)
    np.save(tmp_path / "init.npy", T_init)
    again = tmp_path / "REC2"
    rc = main(["track", "--data", str(rec), "--init-pose", str(tmp_path / "init.npy"), "--threads", "1",
               "--out", str(tmp_path / "poses.npy"), "--record", str(again), "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    summary = json.loads(captured.out)
    poses = np.load(tmp_path / "poses.npy")
    assert len(poses) == summary["tracked"] >= 1 and np.array_equal(poses[0], T_init)
    assert summary["clock_rule"] == "rig sync.offset_us"  # the offset record measured, from REC/rig.json
    clock = json.loads((again / "clock.json").read_text())
    assert clock["num_frames"] == summary["frames"] > 0
    caps = list(KinectRecording(again / "kinect.mkv").captures(("color", "depth"), decode=False))
    assert [c.t_us for c in caps] == clock["frame_device_t_us"]
    original = Aedat4Events(rec / "events.aedat4").window(0, 2**62)
    replayed = Aedat4Events(again / "events.aedat4").window(0, 2**62)
    assert 0 < len(replayed) == clock["num_events"] <= len(original)
    np.testing.assert_array_equal(replayed, original[:len(replayed)])


def test_event_file_playback_delivers_the_file_in_packets(inputs):
    import threading

    from rgbde.live.sources import EventFilePlayback

    p = EventFilePlayback(inputs["events_file"], speed=50.0, packet_us=2000)
    p.t_align_us = int(inputs["events"]["t"][0]) + 1_500_000  # the first 1.5 s at once, the rest at 50x
    packets = [x.events for x in p.packets(threading.Event())]
    np.testing.assert_array_equal(np.concatenate(packets), inputs["events"])
    assert all(np.ptp(e["t"]) < 2000 for e in packets) and p.sensor_size == (346, 260)
