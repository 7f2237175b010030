"""The IMU sync's offset and drift applied: the rig file's sync section, ``rgbde convert`` and the live clock.

Known truth: IMU streams simulated with a chosen offset and drift between the
Kinect device clock and the DAVIS clock (``rgbde.synth.calibration_recording``'s
clock model); ``synchronise_imus`` calibrates them; the calibrated sync, through a
rig file, must put frames on the event clock where the truth puts them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rgbde.calib.imu_sync import ImuSamples, synchronise_imus
from rgbde.errors import InputError
from rgbde.geometry import matrix_from_rotvec
from rgbde.geometry.conventions import ratio_from_ppm
from rgbde.live.clock import OnlineClockFit, RigClock
from rgbde.recordings import SyncSpec, load_rig_file, pair_clocks, save_rig_file, write_events
from rgbde.recordings.convert import frame_event_times
from rgbde.recordings.rig_file import parse_sync
from rgbde.rig import default_event_camera, default_T_event_rgb
from rgbde.synth.calibration_recording import ImuTruth, davis_time_us, imu_samples, kinect_time_us

OFFSET_US, DRIFT_PPM = 1_234_567, 40.0
SECONDS = 60.0
#: Event-clock error allowed for a frame anywhere in the 60 s [us]. The sync targets (0.2 ms, 5 ppm) would
#: allow 0.2 ms + 5 ppm * 60 s = 0.5 ms; this recording's calibration (13 us offset error, 0.04 ppm) gives at
#: most 13 us, and we hold 0.1 ms: ignoring the drift misses by 2.4 ms.
TOLERANCE_US = 100.0
MKV = Path(__file__).parent / "data" / "kinect" / "pyk4a_recording.mkv"


@pytest.fixture(scope="module")
def calibrated():
    """(truth clock, the rig sync ``synchronise_imus`` calibrates from 60 s of both IMUs)."""
    rng = np.random.default_rng(11)
    truth = ImuTruth(0, 1_000_000, int(SECONDS * 1e6), 11, matrix_from_rotvec(np.array([0.05, -1.57, 0.03])))
    ident = (lambda x: np.asarray(x, float), lambda x: np.asarray(x, float))
    clock = (lambda t: kinect_time_us(t, OFFSET_US, DRIFT_PPM), lambda t: davis_time_us(t, OFFSET_US, DRIFT_PPM))
    k = imu_samples(truth, 1600.0, ident, rng, gyro_noise=0.004, acc_noise=0.02, R_sensor_kinect=np.eye(3))
    d = imu_samples(truth, 1000.0, clock, rng, gyro_noise=0.004, acc_noise=0.02, R_sensor_kinect=truth.R_davis_kinect)
    res = synchronise_imus(ImuSamples(k[0], k[1], k[2], source="kinect"), ImuSamples(d[0], d[1], d[2], source="davis"))
    return res.rig_sync()


def test_calibrated_sync_puts_frames_on_the_event_clock(calibrated):
    spec = parse_sync(calibrated, "rig")
    assert spec.drift_ppm is not None and spec.ref_device_us == 0
    device_t = np.arange(0, int(SECONDS * 1e6), 33_333, dtype=np.int64)  # 30 fps frames over the 60 s
    truth = davis_time_us(device_t, OFFSET_US, DRIFT_PPM)
    err = spec.event_time_us(device_t) - truth
    assert np.abs(err).max() < TOLERANCE_US, np.abs(err).max()
    # the same through convert's pairing, and the test can fail: the offset alone misses by 40 ppm * 60 s
    sync = pair_clocks(int(device_t[0]), spec, recording_fps=30.0, events_t0_us=None)
    assert sync["rule"] == "offset and drift"
    np.testing.assert_array_equal(frame_event_times(device_t, sync), spec.event_time_us(device_t))
    offset_only = frame_event_times(device_t, {"offset_us": sync["offset_us"]})
    assert np.abs(offset_only - truth).max() > 2000.0


def test_live_clock_takes_the_drift(calibrated):
    spec = parse_sync(calibrated, "rig")
    clock = RigClock(OnlineClockFit("kinect"), OnlineClockFit("events"), sync=spec)
    assert clock.ready() and clock.rule == "rig sync.offset_us and sync.drift_ppm"
    t = 50_000_000
    assert abs(clock.event_us(t) - float(davis_time_us(t, OFFSET_US, DRIFT_PPM))) < TOLERANCE_US
    assert clock.event_us(t) == int(spec.event_time_us(t))
    # an offset alone (older rig files) maps as before
    old = RigClock(OnlineClockFit("kinect"), OnlineClockFit("events"), sync=SyncSpec(offset_us=7))
    assert old.event_us(t) == t + 7 and old.rule == "rig sync.offset_us"


def test_rig_file_stores_the_drift_and_old_files_keep_loading(calibrated, tmp_path):
    path = save_rig_file(tmp_path / "rig.json", event_camera=default_event_camera(), T_event_rgb=default_T_event_rgb(),
                         sync=calibrated)
    rig = load_rig_file(path)
    assert rig.sync.offset_us == calibrated["offset_us"] and rig.sync.drift_ppm == calibrated["drift_ppm"]
    assert json.loads(path.read_text())["sync"] == calibrated
    old = tmp_path / "old.json"
    data = json.loads(path.read_text())
    data["sync"] = {"offset_us": 5}
    old.write_text(json.dumps(data))
    spec = load_rig_file(old).sync
    assert spec.drift_ppm is None and spec.to_dict() == {"offset_us": 5}
    assert spec.event_time_us(1_000_000) == 1_000_005


@pytest.mark.parametrize("sync, problem", [
    ({"offset_us": 0, "drift_ppm": "40"}, "drift_ppm must be a number"),
    ({"offset_us": 0, "drift_ppm": 1e6}, "drift_ppm must be a number"),
    ({"offset_us": 0, "drift_ppm": 4.0, "ref_device_us": 0.5}, "ref_device_us must be a whole number"),
    ({"drift_ppm": 4.0}, "need sync.offset_us"),
    ({"offset_us": 0, "fps": 30}, "give either offset_us"),
])
def test_bad_drift_in_a_rig_file_is_named(tmp_path, sync, problem):
    path = save_rig_file(tmp_path / "rig.json", event_camera=default_event_camera(), T_event_rgb=default_T_event_rgb())
    data = json.loads(path.read_text())
    data["sync"] = sync
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=problem) as e:
        load_rig_file(path)
    assert str(path) in str(e.value)


def test_convert_applies_the_calibrated_drift(calibrated, tmp_path):
    pytest.importorskip("av")
    from rgbde.io import load_sequence
    from rgbde.recordings import convert_recording

    dvs = default_event_camera()
    rng = np.random.default_rng(0)
    n = 2000
    t = np.sort(rng.integers(2_000_000, 2_100_000, n))
    events = np.zeros(n, dtype=[("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")])
    events["x"], events["y"], events["t"] = rng.integers(0, dvs.width, n), rng.integers(0, dvs.height, n), t
    events["p"] = rng.choice([-1, 1], n)
    ev = write_events(events, tmp_path / "ev.h5", sensor_size=dvs.size)
    # the drift is referred to a device time 60 s before this recording's frame, so it weighs 2.4 ms here
    sync = dict(calibrated, ref_device_us=calibrated["ref_device_us"] - 60_000_000)
    sync["offset_us"] = int(round(calibrated["offset_us"] - float(ratio_from_ppm(calibrated["drift_ppm"])) * 60_000_000))
    rig = save_rig_file(tmp_path / "rig.json", event_camera=dvs, T_event_rgb=default_T_event_rgb(), sync=sync)
    summary = convert_recording(MKV, ev, rig, tmp_path / "seq.h5")
    with load_sequence(tmp_path / "seq.h5") as seq:
        device_t = seq.meta["kinect_device_t_us"]
        assert abs(float(seq.frame_t_us[0]) - float(davis_time_us(device_t[0], OFFSET_US, DRIFT_PPM))) < TOLERANCE_US
        np.testing.assert_array_equal(seq.event_array(), events)  # the events keep their own clock
        assert seq.meta["sync"]["rule"] == "offset and drift"
    assert summary["sync"]["drift_ppm"] == calibrated["drift_ppm"]


def test_cli_convert_takes_the_sync_of_calibrate_sync_imu(calibrated, tmp_path, capsys):
    """``rgbde convert --sync sync.json``: the IMU sync's output replaces the rig file's sync (here: none)."""
    import argparse

    pytest.importorskip("av")
    from rgbde.cli import cmd_convert
    from rgbde.io import load_sequence

    dvs = default_event_camera()
    events = np.zeros(10, dtype=[("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")])
    events["t"] = np.arange(10) * 1000 + 2_000_000
    events["p"] = 1
    ev = write_events(events, tmp_path / "ev.h5", sensor_size=dvs.size)
    rig = save_rig_file(tmp_path / "rig.json", event_camera=dvs, T_event_rgb=default_T_event_rgb())
    sync_json = tmp_path / "sync.json"
    sync_json.write_text(json.dumps({"method": "imu", "offset_us": 1.0, "rig_sync": calibrated}))
    parser = argparse.ArgumentParser(prog="rgbde")
    cmd_convert.register(parser.add_subparsers(dest="command"))
    base = ["convert", "--kinect", str(MKV), "--events", str(ev), "--rig", str(rig)]
    args = parser.parse_args(base + ["--sync", str(sync_json), "--out", str(tmp_path / "s.h5"), "--json"])
    assert args.func(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["sync"]["rule"] == "offset and drift" and summary["sync"]["drift_ppm"] == calibrated["drift_ppm"]
    with load_sequence(tmp_path / "s.h5") as seq:
        want = davis_time_us(seq.meta["kinect_device_t_us"][0], OFFSET_US, DRIFT_PPM)
        assert abs(float(seq.frame_t_us[0]) - float(want)) < TOLERANCE_US
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"rig_sync": {"offset_us": 1, "drift_ppm": "fast"}}))
    args = parser.parse_args(base + ["--sync", str(bad), "--out", str(tmp_path / "t.h5")])
    with pytest.raises(InputError, match="drift_ppm") as e:
        args.func(args)
    assert str(bad) in str(e.value) and not (tmp_path / "t.h5").exists()
