"""IMU clock sync (rgbde.calib.imu_sync) and the two IMU readers, on streams with a known offset and drift."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from rgbde.calib.imu_sync import ImuSamples, synchronise_imus
from rgbde.errors import InputError
from rgbde.geometry import matrix_from_rotvec
from rgbde.recordings.imu_aedat4 import read_aedat4_imu
from rgbde.recordings.imu_kinect import read_kinect_imu, write_kinect_mkv
from rgbde.synth.calibration_recording import (ImuTruth, davis_time_us, imu_samples, kinect_time_us,
                                               write_davis_aedat4)

OFFSET_US, DRIFT_PPM = 2_345_678, -35.0


def _streams(seconds=60.0, seed=3, offset_us=OFFSET_US, drift_ppm=DRIFT_PPM, motion_seed=None):
    rng = np.random.default_rng(seed)
    R = matrix_from_rotvec(np.array([0.1, -1.5, 0.2]))
    truth = ImuTruth(0, 1_000_000, int(seconds * 1e6), seed if motion_seed is None else motion_seed, R)
    ident = (lambda x: np.asarray(x, float), lambda x: np.asarray(x, float))
    k = imu_samples(truth, 1600.0, ident, rng, gyro_noise=0.004, acc_noise=0.02, R_sensor_kinect=np.eye(3))
    clock = (lambda t: kinect_time_us(t, offset_us, drift_ppm), lambda t: davis_time_us(t, offset_us, drift_ppm))
    d = imu_samples(truth, 1000.0, clock, rng, gyro_noise=0.004, acc_noise=0.02, R_sensor_kinect=R)
    return ImuSamples(k[0], k[1], k[2], source="kinect"), ImuSamples(d[0], d[1], d[2], source="davis")


def test_offset_and_drift_recovered_on_60_s():
    kinect, davis = _streams()
    res = synchronise_imus(kinect, davis)
    assert abs(res.offset_us - OFFSET_US) < 200.0  # the target: 0.2 ms
    assert abs(res.drift_ppm - DRIFT_PPM) < 5.0  # and 5 ppm
    # the reported uncertainties are honest: the truth lies within 4 sigma
    assert abs(res.offset_us - OFFSET_US) < 4 * res.offset_std_us + 5.0
    assert abs(res.drift_ppm - DRIFT_PPM) < 4 * res.drift_std_ppm + 0.2
    assert sum(w["used"] for w in res.windows) >= 4
    assert res.rig_sync() == {"offset_us": round(res.offset_us), "drift_ppm": res.drift_ppm, "ref_device_us": 0}


def test_streams_without_common_motion_are_refused():
    kinect, _ = _streams(seconds=30.0, motion_seed=1)
    _, davis = _streams(seconds=30.0, motion_seed=2)  # another motion: as if the streams did not overlap in time
    with pytest.raises(InputError, match="shares no motion"):
        synchronise_imus(kinect, davis)


def test_readers_round_trip_through_mkv_and_aedat4(tmp_path):
    kinect, davis = _streams(seconds=3.0)
    mkv = write_kinect_mkv(tmp_path / "k.mkv", frames=[(100_000, np.zeros((48, 64, 3), np.uint8))],
                           imu_t_us=kinect.t_us, gyro_rad_s=kinect.gyro_rad_s, acc_m_s2=kinect.acc_m_s2)
    k = read_kinect_imu(mkv)
    np.testing.assert_array_equal(k.t_us, kinect.t_us)
    np.testing.assert_allclose(k.gyro_rad_s, kinect.gyro_rad_s, atol=1e-6)
    from rgbde.events import EVENT_DTYPE

    ev = np.zeros(3, EVENT_DTYPE)
    ev["t"] = davis.t_us[:3]
    ev["p"] = 1
    path = tmp_path / "d.aedat4"  # written by dv-processing's DAVIS writer: g and deg/s
    write_davis_aedat4(path, ev, (32, 24), [], davis.t_us, davis.gyro_rad_s, davis.acc_m_s2)
    d = read_aedat4_imu(path)
    np.testing.assert_array_equal(d.t_us, davis.t_us)
    np.testing.assert_allclose(d.gyro_rad_s, davis.gyro_rad_s, atol=1e-5)
    np.testing.assert_allclose(d.acc_m_s2, davis.acc_m_s2, atol=1e-4)


def test_shipped_kinect_recording_imu_track():
    imu = read_kinect_imu("tests/data/kinect/pyk4a_recording.mkv")
    assert imu.t_us.tolist() == [336277]  # pyk4a's recording holds one IMU sample, at device time 336 277 us
    np.testing.assert_allclose(imu.gyro_rad_s[0], [-0.0010146, -0.00194777, 0.00602348], atol=1e-7)
    np.testing.assert_allclose(imu.acc_m_s2[0], [-2.8881931, -0.19380511, -9.437137], atol=1e-6)


def test_recording_without_imu_names_the_file(tmp_path):
    import dv_processing as dv

    path = tmp_path / "events_only.aedat4"
    w = dv.io.MonoCameraWriter(str(path), dv.io.MonoCameraWriter.EventOnlyConfig("x", (32, 24)))
    store = dv.EventStore()
    store.push_back(10, 1, 1, True)
    w.writeEvents(store)
    del w
    with pytest.raises(InputError, match="has no IMU stream") as e:
        read_aedat4_imu(path)
    assert str(path) in str(e.value)


def test_cli_sync_imu_on_a_simulated_recording(tmp_path):
    from rgbde.synth.calibration_recording import CalibrationRecordingConfig, simulate_calibration

    rec = tmp_path / "rec"
    truth = simulate_calibration(rec, CalibrationRecordingConfig(views=1, blinks=1, imu_seconds=25.0, supersample=1,
                                                                 rgb_scale=0.25, offset_us=987_654, drift_ppm=60.0),
                                 say=lambda *_: None)
    out = tmp_path / "sync.json"
    cmd = [sys.executable, "-m", "rgbde.cli.main", "calibrate", "sync", "--imu", "--kinect", str(rec / "kinect.mkv"),
           "--events", str(rec / "events.aedat4"), "--window-s", "5", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert abs(d["offset_us"] - truth["clock"]["offset_us"]) < 200.0
    assert abs(d["drift_ppm"] - truth["clock"]["drift_ppm"]) < 10.0  # 25 s: twice the 60 s target
    # a Kinect file given as the DAVIS one: one line, exit 2, the file named
    r = subprocess.run(cmd[:-6] + ["--events", str(rec / "kinect.mkv"), "--out", str(tmp_path / "x.json")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "kinect.mkv" in r.stderr and len(r.stderr.strip().splitlines()) == 1
