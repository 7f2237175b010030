"""Bad values on the command line and bad input files: exit status 2 and a message naming the argument or file.

Every case here is refused before any work starts (argument checks) or on the
first read of the bad file, so the tests are quick.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rgbde.cli.main import main
from rgbde.errors import InputError


def run_cli(argv, capsys) -> tuple[int, str]:
    """``rgbde argv``: (exit status, stderr)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse refuses by exiting
        rc = exc.code
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("argv, where, words", [
    (["validate", "event", "--seed", "-1"], "--seed", "must be >= 0, got '-1'"),
    (["dataset", "event", "--n", "10", "--seed", "-3", "--out", "d"], "--seed", "must be >= 0"),
    (["simulate", "sequence", "--seconds", "nan", "--out", "s.h5"], "--seconds", "finite number"),
    (["simulate", "sequence", "--seconds", "0", "--out", "s.h5"], "--seconds", "must be > 0"),
    (["simulate", "sequence", "--fps", "0", "--out", "s.h5"], "--fps", "must be > 0"),
    (["simulate", "events", "--exposure", "-1", "--out", "e.h5"], "--exposure", "must be >= 0"),
    (["simulate", "sequence", "--background-sway", "-5", "--out", "s.h5"], "--background-sway", "must be >= 0"),
    (["simulate", "sequence", "--motion", "custom", "--max-speed", "-1", "--out", "s.h5"], "--max-speed", "> 0"),
    (["evaluate", "--data", "s.h5", "--fps", "0"], "--fps", "must be >= 1, got '0'"),
    (["evaluate", "--data", "s.h5", "--fps", "30,x"], "--fps", "whole number"),
    (["evaluate", "--data", "s.h5", "--trackers", ","], "--trackers", "tracker names"),
    (["evaluate", "--data", "s.h5", "--threads", "0"], "--threads", "must be >= 1"),
    (["track", "--data", "s.h5", "--out", "p.npy", "--realtime", "--speed", "0"], "--speed", "must be > 0"),
    (["train", "event", "--on-the-fly", "-5", "--out", "r"], "--on-the-fly", "must be >= 1"),
    (["train", "event", "--on-the-fly", "5", "--workers", "-1", "--out", "r"], "--workers", "must be >= 0"),
    (["train", "event", "--on-the-fly", "5", "--stop-after", "0", "--out", "r"], "--stop-after", "must be >= 1"),
    (["simulate", "sequence", "--fps", "1e9", "--out", "s.h5"], "--fps", "at most 1000 Hz"),
    (["export", "event", "--out", "e.onnx", "--atol", "-1"], "--atol", "must be >= 0"),
    (["convert", "--events", "e.txt", "--sensor-size", "-5", "0", "--out", "c.h5"], "--sensor-size", ">= 1"),
    (["calibrate", "depth", "--ir", "a", "--depth", "b", "--camera", "c", "--heldout-every", "-1"], "--heldout-every",
     ">= 0"),
    (["precise-bn", "event", "--weights", "w", "--data", "d", "--samples", "0", "--out", "o"], "--samples", ">= 1"),
    (["validate", "frame", "--samples", "0"], "--samples", "must be >= 1, got '0'"),
    (["dataset", "frame", "--n", "-4", "--out", "d"], "--n", "must be >= 1"),
    (["demo", "--sequences", "0"], "--sequences", "must be >= 1"),
    (["calibrate", "intrinsics", "--images", "*.png", "--board", "6x4", "--square", "-0.03"], "--square", "> 0"),
    (["calibrate", "intrinsics", "--images", "*.png", "--board", "6x4", "--square", "0.03", "--folds", "1"],
     "--folds", "must be >= 2"),
    (["calibrate", "sync", "--timestamps", "t.npy", "--max-offset", "-2"], "--max-offset", "must be >= 0"),
    (["object", "init", "m.obj", "--diameter", "0"], "--diameter", "must be > 0"),
    (["render", "--ambient", "1.5", "--out", "r.png"], "--ambient", "must be in [0, 1]"),
])
def test_bad_numbers_are_refused_by_name_before_any_work(argv, where, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, err = run_cli(argv, capsys)
    assert rc == 2
    if where is not None:
        assert f"argument {where}: {words}" in err or (f"argument {where}:" in err and words in err), err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing was made


def test_output_paths_of_the_wrong_kind_are_refused_up_front(tmp_path, capsys, monkeypatch):
    """A folder where a file goes, a file where a folder goes, a file in the way of a parent, a video's suffix."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_folder").mkdir()
    (tmp_path / "a_file.txt").write_text("mine")
    cases = [
        (["render", "--out", "a_folder"], "--out", "a_folder is a folder; expected a file path"),
        (["track", "--data", "s.h5", "--out", "a_folder"], "--out", "is a folder"),
        (["track", "--data", "s.h5", "--out", "p.npy", "--video", "clip"], "--video", "must end in .mp4"),
        (["track", "--data", "s.h5", "--out", "p.npy", "--video", "a_folder"], "--video", "is a folder"),
        (["export", "event", "--out", "a_folder"], "--out", "is a folder"),
        (["inspect", "s.h5", "--png", "a_folder"], "--png", "is a folder"),
        (["validate", "event", "--plot", "a_file.txt/p.png"], "--plot", "a_file.txt exists and is not a folder"),
        (["dataset", "event", "--n", "4", "--out", "a_file.txt"], "--out", "a_file.txt exists and is not a folder"),
        (["evaluate", "--data", "s.h5", "--out", "a_file.txt"], "--out", "exists and is not a folder"),
        (["train", "event", "--on-the-fly", "4", "--out", "a_file.txt"], "--out", "exists and is not a folder"),
        (["calibrate", "sync", "--timestamps", "t.npy", "--out", "a_folder"], "--out", "is a folder"),
    ]
    for argv, where, words in cases:
        rc, err = run_cli(argv, capsys)
        assert rc == 2, argv
        assert f"argument {where}:" in err and words in err, (argv, err)
    assert (tmp_path / "a_file.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file.txt", "a_folder"]
    assert list((tmp_path / "a_folder").iterdir()) == []


def test_bad_training_configs_name_the_file_and_key(tmp_path, capsys):
    cases = {
        "text.json": (json.dumps({"epochs": "x"}), "epochs: must be int, got 'x'"),
        "null.json": (json.dumps({"batch_size": None}), "batch_size: must be int, got None"),
        "one.json": (json.dumps({"batch_size": 1}), "batch_size: must be >= 2 (batch norm)"),
        "neg.json": (json.dumps({"epochs": -3}), "epochs: must be >= 1"),
        "flag.json": (json.dumps({"dihedral": "yes"}), "dihedral: must be bool"),
        "number.json": (json.dumps({"lr": True}), "lr: must be float, got True"),
    }
    for name, (text, words) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        rc, err = run_cli(["train", "event", "--config", path, "--on-the-fly", "4", "--out", tmp_path / "run"],
                          capsys)
        assert rc == 2 and f"{path}: {words}" in err, err
    binary = tmp_path / "binary.json"
    binary.write_bytes(bytes(range(128, 256)))
    rc, err = run_cli(["train", "event", "--config", binary, "--on-the-fly", "4", "--out", tmp_path / "run"], capsys)
    assert rc == 2 and f"{binary}: is not a text file" in err
    assert not (tmp_path / "run").exists()


def test_a_valid_config_still_loads_with_json_numbers():
    """Whole numbers where floats go (JSON writes 1e-3 and 1 alike) and numpy numbers are fine."""
    from rgbde.learn.train import train_config

    cfg = train_config("cpu", lr=1, lr_gamma=np.float32(0.5), epochs=np.int64(3))
    assert (cfg.lr, cfg.epochs) == (1, 3)


def _weights_with_metadata(tmp_path, name, doc_text):
    from safetensors import safe_open
    from safetensors.numpy import save_file

    from rgbde.learn.weights import shipped_path

    with safe_open(str(shipped_path("frame")), framework="np") as f:
        tensors = {k: f.get_tensor(k) for k in list(f.keys())[:2]}
    path = tmp_path / name
    save_file(tensors, str(path), metadata={"rgbde": doc_text})
    return path


def test_damaged_weights_metadata_names_the_file(tmp_path):
    from rgbde.learn.weights import read_metadata, shipped_path

    good = read_metadata(shipped_path("event"))
    cases = {
        "not_json.safetensors": ("{not json", "not valid JSON"),
        "list.safetensors": ("[1, 2]", "is a JSON list, expected an object"),
        "no_kind.safetensors": (json.dumps({k: v for k, v in good.items() if k != "kind"}), "lacks ['kind']"),
        "bad_size.safetensors": (json.dumps({**good, "input_size": "100"}), "input_size must be a whole number"),
        "bad_kind.safetensors": (json.dumps({**good, "kind": "sonar"}), "unknown kind 'sonar'"),
    }
    for name, (text, words) in cases.items():
        path = _weights_with_metadata(tmp_path, name, text)
        with pytest.raises(InputError) as info:
            read_metadata(path)
        assert info.value.where == str(path) and words in str(info.value), str(info.value)


def test_camera_fields_that_are_not_numbers_name_the_file_and_field():
    from rgbde.geometry import CameraModel

    d = CameraModel(346, 260, 250.0, 250.0, 172.5, 129.5).to_dict()
    for key, value in (("fx", "x"), ("width", None), ("cy", [1, 2]), ("height", True)):
        with pytest.raises(InputError) as info:
            CameraModel.from_dict({**d, key: value}, where="rig.json (cameras.event)")
        assert str(info.value).startswith(f"rig.json (cameras.event): {key}: must be a number"), str(info.value)


def test_empty_and_binary_input_files_name_the_file(tmp_path):
    from rgbde.calib.io import load_timestamps_us
    from rgbde.calib.rig_config import load_rig_config
    from rgbde.synth.trajectory import load_trajectory

    empty_npy, empty_npz = tmp_path / "t.npy", tmp_path / "traj.npz"
    empty_npy.write_bytes(b"")
    empty_npz.write_bytes(b"")
    with pytest.raises(InputError, match="t.npy: cannot read timestamps"):
        load_timestamps_us(empty_npy)
    with pytest.raises(InputError, match="traj.npz: not a readable .npz file"):
        load_trajectory(empty_npz)
    for name, values, words in (("unsorted.npy", [0, 33_333, 20_000], "must increase; entry 2 (20000) follows 33333"),
                                ("table.npy", np.zeros((3, 3)), "one column of timestamps, got an array of shape (3, 3)"),
                                ("nan.npy", [0.0, np.nan], "finite numbers")):
        np.save(tmp_path / name, np.asarray(values))
        with pytest.raises(InputError) as info:
            load_timestamps_us(tmp_path / name)
        assert str(info.value).startswith(str(tmp_path / name)) and words in str(info.value), str(info.value)
    np.save(tmp_path / "column.npy", np.array([[0], [33_333]]))
    assert load_timestamps_us(tmp_path / "column.npy").tolist() == [0, 33_333]
    rig = tmp_path / "rig.yaml"
    rig.write_bytes(bytes(range(128, 256)))
    with pytest.raises(InputError, match="rig.yaml: is not a text file"):
        load_rig_config(rig)


def test_choices_are_named_by_their_flag(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, err = run_cli(["dataset", "event", "--n", "4", "--config", "huge", "--out", "d"], capsys)
    from rgbde.learn.registry import DATA_PRESETS

    presets = sorted(DATA_PRESETS["event"])  # the registry's, whatever presets it gains
    assert "cpu" in presets and "paper" in presets
    assert rc == 2 and f"rgbde dataset: error: --config: unknown data scale 'huge'; expected one of {presets}" in err
    rc, err = run_cli(["render", "--background", "no-such-photo", "--out", "r.png"], capsys)
    assert rc == 2 and "rgbde render: error: --background: unknown photo 'no-such-photo'" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []
