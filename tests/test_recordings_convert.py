"""``rgbde convert``: the rig file, clock pairing, MKV + events -> sequence, and bad input."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.events import make_events
from rgbde.geometry import CameraModel, compose, invert, make_pose, matrix_from_rotvec
from rgbde.io import load_sequence
from rgbde.io.paper_layout import poses_to_paper
from rgbde.recordings import (
    DepthRegistration,
    KinectRecording,
    SyncSpec,
    convert_recording,
    inspect_recording,
    load_rig_file,
    pair_clocks,
    registration_for,
    save_rig_file,
    write_events,
)
from rgbde.recordings.rig_file import parse_rig
from rgbde.rig import default_event_camera, default_T_event_rgb

pytest.importorskip("av")

MKV = Path(__file__).parent / "data" / "kinect" / "pyk4a_recording.mkv"
DVS = default_event_camera()
T0 = 1_600_000_000_000_000  # DV writes Unix-epoch microseconds
PULSES = T0 + 200_000 * np.arange(8)  # the Kinect's sync pulses at 5 fps, as the DAVIS saw them


def some_events(n=3_000, seed=0):
    rng = np.random.default_rng(seed)
    return make_events(rng.integers(0, DVS.width, n), rng.integers(0, DVS.height, n),
                       np.sort(rng.integers(T0, T0 + 1_600_000, n)), rng.choice([-1, 1], n))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("convert")
    events = some_events()
    aedat = None
    try:
        import dv_processing as dv

        cfg = dv.io.MonoCameraWriter.EventOnlyConfig("DAVIS346", DVS.size)
        cfg.addTriggerStream()
        cfg.addFrameStream(DVS.size)
        w = dv.io.MonoCameraWriter(str(d / "ev.aedat4"), cfg)
        store = dv.EventStore()
        for x, y, t, p in events.tolist():
            store.push_back(int(t), int(x), int(y), bool(p > 0))
        w.writeEvents(store)
        for t in PULSES:
            w.writeTrigger(dv.Trigger(int(t), dv.TriggerType.EXTERNAL_SIGNAL_RISING_EDGE))
        for k in range(3):
            w.writeFrame(dv.Frame(int(T0 + k * 500_000), np.full((DVS.height, DVS.width), 40 * k, np.uint8)))
        del w
        aedat = d / "ev.aedat4"
    except ImportError:
        pass
    h5 = write_events(events, d / "ev.h5", sensor_size=DVS.size)
    rig = save_rig_file(d / "rig.json", event_camera=DVS, T_event_rgb=default_T_event_rgb())
    return {"dir": d, "events": events, "aedat4": aedat, "h5": h5, "rig": rig}


@pytest.fixture(scope="module")
def frame():
    rec = KinectRecording(MKV)
    cap = next(rec.captures(("color", "depth")))
    return cap.color.image, registration_for(rec.depth_camera, rec.rgb_camera, rec.T_rgb_depth)(cap.depth.image)


# --------------------------------------------------------------------------- the rig file


def test_rig_from_the_calibration_layout():
    """The rig JSON of ``rgbde calibrate`` (reference depth, T_cam_ref per camera) reads as is."""
    rgb = CameraModel(1280, 720, 610.0, 610.0, 639.5, 359.5)
    depth = CameraModel(640, 576, 505.0, 505.0, 320.0, 330.0)
    T_rgb_depth = make_pose(matrix_from_rotvec(np.array([0.08, 0.0, 0.0])), np.array([-0.032, -0.002, 0.004]))
    T_event_depth = make_pose(matrix_from_rotvec(np.array([0.0, -0.03, 0.0])), np.array([0.03, -0.04, 0.0]))
    data = {"reference": "depth",
            "cameras": {"depth": {"camera": depth.to_dict(), "T_cam_ref": np.eye(4).tolist()},
                        "rgb": {"model": "none", "width": 1280, "height": 720, "fx": 610.0, "fy": 610.0,
                                "cx": 639.5, "cy": 359.5, "dist": [], "T_cam_ref": T_rgb_depth.tolist()},
                        "event": {"camera": DVS.to_dict(), "T_cam_ref": T_event_depth.tolist()}},
            "T_event_rgb": compose(T_event_depth, invert(T_rgb_depth)).tolist(),
            "sync": {"fps": 30, "delta_frames": 7}}
    resolved = parse_rig(data).resolve()
    assert resolved.rgb_camera == rgb and resolved.depth_camera == depth and resolved.event_camera == DVS
    np.testing.assert_allclose(resolved.T_rgb_depth, T_rgb_depth, atol=1e-12)
    np.testing.assert_allclose(resolved.T_event_rgb, compose(T_event_depth, invert(T_rgb_depth)), atol=1e-12)
    assert resolved.sync == SyncSpec(fps=30.0, delta_frames=7)
    data["T_event_rgb"] = np.eye(4).tolist()
    with pytest.raises(InputError, match="T_event_rgb disagrees"):
        parse_rig(data)


def test_smallest_rig_takes_the_rest_from_the_factory_calibration(files):
    rig = load_rig_file(files["rig"])
    rec = KinectRecording(MKV)
    resolved = rig.resolve(rec)
    assert resolved.rgb_camera == rec.rgb_camera and resolved.depth_camera == rec.depth_camera
    np.testing.assert_array_equal(resolved.T_rgb_depth, rec.T_rgb_depth)
    np.testing.assert_allclose(resolved.T_event_rgb, default_T_event_rgb(), atol=1e-15)


@pytest.mark.parametrize("change,problem", [
    (lambda d: d.pop("cameras"), "needs cameras.event"),
    (lambda d: d.update(reference="event"), "reference must be 'rgb' or 'depth'"),
    (lambda d: d["cameras"]["event"].pop("T_cam_ref"), "lacks T_cam_ref"),
    (lambda d: d["cameras"]["event"].update(T_cam_ref=[[1, 0, 0], [0, 1, 0]]), "must be 4 x 4"),
    (lambda d: d.update(sync={"offset_us": 5, "fps": 30}), "offset_us alone"),
    (lambda d: d.update(sync={"fsp": 30}), "unknown keys"),
    (lambda d: d.update(sync={"fps": -1}), "positive number"),
    (lambda d: d.update(depth_correction={"degree": 2}), "not a depth correction"),
])
def test_bad_rig_files_are_named(tmp_path, files, change, problem):
    data = json.loads(Path(files["rig"]).read_text())
    change(data)
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=problem) as exc:
        load_rig_file(path)
    assert str(path) in str(exc.value)


# --------------------------------------------------------------------------- clocks


def test_pair_clocks_rules():
    # the paper: delta = floor(0.800222 s * 5 fps) = 4; frame 0 at pulse 4
    s = pair_clocks(800_222, SyncSpec(), recording_fps=5.0, events_t0_us=T0 + 17, pulses_us=PULSES)
    assert s["delta_frames"] == 4 and s["anchor_us"] == PULSES[4] and s["offset_us"] == PULSES[4] - 800_222
    # without recorded pulses: pulse 0 at the first event, then 1 / fps apart
    s = pair_clocks(800_222, SyncSpec(), recording_fps=5.0, events_t0_us=T0 + 17)
    assert s["anchor_us"] == T0 + 17 + 4 * 200_000 and s["pulse_source"] == "first event"
    s = pair_clocks(800_222, SyncSpec(fps=30, delta_frames=2, event_t0_us=100), recording_fps=5.0, events_t0_us=0)
    assert s["anchor_us"] == 100 + 66_667
    assert pair_clocks(5, SyncSpec(offset_us=-3), recording_fps=None, events_t0_us=None)["offset_us"] == -3
    with pytest.raises(InputError, match="only 3 sync pulses"):
        pair_clocks(800_222, SyncSpec(), recording_fps=5.0, events_t0_us=T0, pulses_us=PULSES[:3])
    with pytest.raises(InputError, match="no frame rate"):
        pair_clocks(800_222, SyncSpec(), recording_fps=None, events_t0_us=T0)


# --------------------------------------------------------------------------- conversion


def test_convert_aedat4_to_h5_sequence(files, frame):
    if files["aedat4"] is None:
        pytest.skip("dv-processing (the AEDAT 4 writer) is not installed")
    pytest.importorskip("aedat")
    out = files["dir"] / "seq.h5"
    summary = convert_recording(MKV, files["aedat4"], files["rig"], out)
    assert summary["num_frames"] == 1 and summary["num_events"] == len(files["events"])
    rgb, depth = frame
    with load_sequence(out) as seq:
        np.testing.assert_array_equal(seq.frame_t_us, [PULSES[4]])  # frame 0 pairs with pulse delta = 4
        got_rgb, got_depth = seq.frame(0)
        np.testing.assert_array_equal(got_rgb, rgb)
        np.testing.assert_array_equal(got_depth, depth)
        np.testing.assert_array_equal(seq.event_array(), files["events"])
        assert seq.rgb_camera == KinectRecording(MKV).rgb_camera and seq.event_camera == DVS
        np.testing.assert_allclose(seq.T_event_rgb, default_T_event_rgb(), atol=1e-15)
        np.testing.assert_array_equal(seq.aps_t_us, T0 + 500_000 * np.arange(3))
        assert seq.aps[2].max() == 80
        assert seq.meta["sync"]["pulse_source"] == "event-file triggers"
        assert seq.meta["kinect_device_t_us"] == [800_222]
    assert inspect_recording(out) is None  # a sequence file: rgbde inspect reads it as a sequence


def test_convert_h5_events_to_paper_folder_with_poses(files, frame, tmp_path):
    T = make_pose(matrix_from_rotvec(np.array([[0.1, 0.2, 0.3]])), np.array([[0.01, -0.02, 0.5]]))
    np.save(tmp_path / "poses.npy", poses_to_paper(T))  # the paper's (N, 6), OpenGL axes, degrees
    rig = save_rig_file(tmp_path / "rig.json", event_camera=DVS, T_event_rgb=default_T_event_rgb(),
                        sync={"fps": 5, "event_t0_us": T0})
    out = tmp_path / "seq"
    convert_recording(MKV, files["h5"], rig, out, poses=tmp_path / "poses.npy")
    assert (out / "frames.npz").is_file() and (out / "fevents.npz").is_file()
    seq = load_sequence(out)
    np.testing.assert_array_equal(seq.frame_t_us, [T0 + 4 * 200_000])
    np.testing.assert_array_equal(seq.rgb[0], frame[0])
    np.testing.assert_allclose(seq.depth[0], frame[1], atol=0.0005 + 1e-6)  # the paper stores whole mm
    np.testing.assert_allclose(seq.T_rgb_obj, T, atol=1e-9)
    np.testing.assert_array_equal(seq.event_array(), files["events"])


def test_cli_convert_and_event_conversion(files, tmp_path, capsys):
    from rgbde.cli import cmd_convert

    parser = argparse.ArgumentParser(prog="rgbde")
    cmd_convert.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["convert", "--kinect", str(MKV), "--events", str(files["h5"]), "--rig",
                              str(files["rig"]), "--out", str(tmp_path / "s.h5"), "--json"])
    assert args.func(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["num_frames"] == 1 and summary["sync"]["delta_frames"] == 4
    args = parser.parse_args(["convert", "--events", str(files["h5"]), "--out", str(tmp_path / "e.txt")])
    assert args.func(args) == 0
    assert "3000 events" in capsys.readouterr().out
    assert (tmp_path / "e.txt").read_text().splitlines()[0] == "346 260"


# --------------------------------------------------------------------------- bad input, nothing written


def patched_copy(tmp_path: Path, name: str, *replacements) -> Path:
    data = MKV.read_bytes()
    for old, new in replacements:
        assert len(old) == len(new) and data.count(old) >= 1
        data = data.replace(old, new)
    path = tmp_path / name
    path.write_bytes(data)
    return path


def assert_nothing_written(folder: Path, keep: set):
    assert {p.name for p in folder.iterdir()} == keep


def test_missing_depth_track(files, tmp_path):
    mkv = patched_copy(tmp_path, "no_depth.mkv", (b"\x53\x6e\x85DEPTH", b"\x53\x6e\x85DEPTX"))  # track name
    with pytest.raises(InputError, match="no DEPTH track") as exc:
        convert_recording(mkv, files["h5"], files["rig"], tmp_path / "out.h5")
    assert exc.value.where == str(mkv)
    assert_nothing_written(tmp_path, {"no_depth.mkv"})


def test_missing_calibration_attachment(files, tmp_path, frame):
    mkv = patched_copy(tmp_path, "no_cal.mkv", (b"calibration.json", b"calibration.jsox"),
                       (b"K4A_CALIBRATION_FILE", b"K4A_CALIBRATION_FILX"))
    with pytest.raises(InputError, match="no calibration.json attachment") as exc:
        convert_recording(mkv, files["h5"], files["rig"], tmp_path / "out.h5")
    assert exc.value.where == str(mkv)
    assert_nothing_written(tmp_path, {"no_cal.mkv"})
    # a rig file with all the cameras needs no factory calibration
    rec = KinectRecording(MKV)
    rig = save_rig_file(tmp_path / "full_rig.json", event_camera=DVS, T_event_rgb=default_T_event_rgb(),
                        rgb_camera=rec.rgb_camera, depth_camera=rec.depth_camera, T_rgb_depth=rec.T_rgb_depth)
    convert_recording(mkv, files["h5"], rig, tmp_path / "out.h5")
    with load_sequence(tmp_path / "out.h5") as seq:
        np.testing.assert_allclose(seq.frame(0)[1], frame[1], atol=1e-6)


def test_truncated_mkv(files, tmp_path):
    mkv = tmp_path / "cut.mkv"
    mkv.write_bytes(MKV.read_bytes()[:900_000])
    with pytest.raises(InputError, match="truncated") as exc:
        convert_recording(mkv, files["h5"], files["rig"], tmp_path / "seq")
    assert exc.value.where == str(mkv)
    assert_nothing_written(tmp_path, {"cut.mkv"})


def test_events_outside_the_event_sensor(files, tmp_path):
    small = CameraModel(200, 200, 200.0, 200.0, 99.5, 99.5)
    rig = save_rig_file(tmp_path / "rig.json", event_camera=small, T_event_rgb=np.eye(4))
    with pytest.raises(InputError, match="outside the sensor") as exc:
        convert_recording(MKV, files["h5"], rig, tmp_path / "out.h5")
    assert exc.value.where == str(files["h5"])
    assert_nothing_written(tmp_path, {"rig.json"})


def test_unsorted_events(files, tmp_path):
    ev = files["events"].copy()
    ev["t"][1234], ev["t"][1235] = ev["t"][1235] + 1, ev["t"][1234]
    bad = tmp_path / "bad.txt"
    from rgbde.recordings.rpg_text import format_seconds

    bad.write_text("".join(f"{t} {x} {y} {int(p > 0)}\n" for t, x, y, p in
                           zip(format_seconds(ev["t"]), ev["x"].tolist(), ev["y"].tolist(), ev["p"].tolist())))
    with pytest.raises(InputError, match="not sorted: line 1236") as exc:
        convert_recording(MKV, bad, files["rig"], tmp_path / "out.h5")
    assert exc.value.where == str(bad)
    assert_nothing_written(tmp_path, {"bad.txt"})


def test_poses_of_the_wrong_length_and_existing_output(files, tmp_path):
    np.save(tmp_path / "poses.npy", np.tile(np.eye(4), (3, 1, 1)))
    with pytest.raises(InputError, match="holds 3 poses, but the recording has 1") as exc:
        convert_recording(MKV, files["h5"], files["rig"], tmp_path / "out.h5", poses=tmp_path / "poses.npy")
    assert exc.value.where == str(tmp_path / "poses.npy")
    (tmp_path / "out.h5").write_bytes(b"keep me")
    with pytest.raises(InputError, match="already exists"):
        convert_recording(MKV, files["h5"], files["rig"], tmp_path / "out.h5")
    assert (tmp_path / "out.h5").read_bytes() == b"keep me"


@pytest.mark.parametrize("out_name", ["out.h5", "out_folder"])
def test_a_failure_while_writing_leaves_nothing(files, tmp_path, monkeypatch, out_name):
    def broken(self, depth):
        raise RuntimeError("simulated crash while registering")

    monkeypatch.setattr(DepthRegistration, "__call__", broken)
    with pytest.raises(RuntimeError, match="simulated crash"):
        convert_recording(MKV, files["h5"], files["rig"], tmp_path / out_name)
    assert_nothing_written(tmp_path, set())  # no output, no temporary sibling
