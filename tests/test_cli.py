"""The ``rgbde`` command line, run in-process as a user would call it."""

import json

import cv2
import numpy as np
import pytest

from rgbde.cli.main import COMMANDS, build_parser, main


def test_every_command_has_help(capsys):
    for name in list(COMMANDS) + ["track", "precise-bn", "test-time"]:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        assert "usage: rgbde " + name in capsys.readouterr().out


def test_render_writes_non_blank_object_image(tmp_path, capsys):
    out = tmp_path / "x.png"
    assert main(["render", "--out", str(out), "--background", "none"]) == 0
    rgb = cv2.imread(str(out))
    depth = cv2.imread(str(tmp_path / "x_depth.png"))
    assert rgb.shape == (720, 1280, 3) and depth.shape == (720, 1280, 3)
    # The duck (yellow) covers a plausible part of the image at 0.6 m: ~0.18 m wide = ~180 px.
    object_px = (rgb.sum(axis=2) > 0).sum()
    assert 5_000 < object_px < 60_000
    assert "object pixels" in capsys.readouterr().out


def test_simulate_then_inspect_json(tmp_path, capsys):
    seq = tmp_path / "s.h5"
    assert main(["simulate", "sequence", "--seconds", "0.1", "--rgb-scale", "0.25", "--out", str(seq)]) == 0
    capsys.readouterr()
    assert main(["inspect", str(seq), "--json", "--png", str(tmp_path / "panel.png")]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["num_frames"] == 4
    assert stats["duration_s"] == pytest.approx(0.1, abs=1e-6)
    assert stats["num_events"] > 0
    assert (tmp_path / "panel.png").stat().st_size > 10_000


def test_simulate_depth_flags_reach_the_sequence(tmp_path, capsys):
    from rgbde.io import load_sequence

    found = {}
    for flag in ("", "--uncalibrated-depth", "--ideal-depth"):
        seq = tmp_path / f"s{flag}.h5"
        args = ["simulate", "sequence", "--seconds", "0.05", "--rgb-scale", "0.25", "--no-noise", "--out", str(seq)]
        assert main(args + ([flag] if flag else [])) == 0
        with load_sequence(seq) as s:
            found[flag] = (s.meta["config"]["kinect_depth"], s.meta["depth_correction"] is not None)
    assert found == {"": (True, True), "--uncalibrated-depth": (True, False), "--ideal-depth": (False, False)}


def test_errors_are_reported_not_raised(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "nope.h5")]) == 2
    err = capsys.readouterr().err
    assert "nope.h5" in err and "error" in err


def test_parser_lists_only_implemented_commands():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    # `evaluate`'s module also adds `track`, `train`'s adds `precise-bn` and `test-time`.
    assert set(sub.choices) == set(COMMANDS) | {"track", "precise-bn", "test-time"}


def test_paper_scale_script_is_valid_bash():
    import subprocess
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "train_paper_scale.sh"
    assert subprocess.run(["bash", "-n", str(script)], capture_output=True).returncode == 0
    assert "usage" in subprocess.run(["bash", str(script)], capture_output=True, text=True).stderr


def test_evaluate_takes_every_sequence_given():
    from pathlib import Path

    parser = build_parser()
    listed = parser.parse_args(["evaluate", "--data", "a.h5", "b.h5", "--out", "r"])
    repeated = parser.parse_args(["evaluate", "--data", "a.h5", "--data", "b.h5", "--data", "c", "--out", "r"])
    assert listed.data == [Path("a.h5"), Path("b.h5")]
    assert repeated.data == [Path("a.h5"), Path("b.h5"), Path("c")]


def test_simulate_no_progress_silences_the_bar_not_the_data(tmp_path, capsys):
    from rgbde.io import load_sequence

    args = ["simulate", "sequence", "--seconds", "0.05", "--rgb-scale", "0.25", "--seed", "3"]
    assert main(args + ["--out", str(tmp_path / "bar.h5")]) == 0
    assert "simulating" in capsys.readouterr().err
    assert main(args + ["--no-progress", "--out", str(tmp_path / "quiet.h5")]) == 0
    assert "simulating" not in capsys.readouterr().err
    with load_sequence(tmp_path / "bar.h5") as a, load_sequence(tmp_path / "quiet.h5") as b:
        assert len(a.event_array()) > 0
        np.testing.assert_array_equal(a.event_array(), b.event_array())
        np.testing.assert_array_equal(np.asarray(a.depth), np.asarray(b.depth))
        np.testing.assert_array_equal(a.T_rgb_obj, b.T_rgb_obj)


def test_bench_text_output_spreads_table_rows_over_lines(capsys):
    from rgbde.cli.cmd_bench import _print_flat

    _print_flat({"rows": [{"case": "event frame", "median_ms": 1.25}, {"case": "crop", "median_ms": 2.5}],
                 "peers": {"pyrender": {"available": False}}, "tags": ["a", "b"]})
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["rows[0].case", "rows[0].median_ms", "rows[1].case",
                                                  "rows[1].median_ms", "peers.pyrender.available", "tags"]
    assert lines[1].split()[1] == "1.250" and lines[2].split(None, 1)[1] == "crop"


def test_demo_runs_end_to_end_on_a_short_sequence_twice(tmp_path, capsys):
    """``rgbde demo`` (what ``make demo`` runs), shortened: every step, every output file, then once more."""
    from rgbde.cli.main import main

    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--sequences", "1", "--seconds", "0.3", "--trackers", "icp"]) == 0
    printed = capsys.readouterr().out
    assert "| icp |" in printed
    for name in ("render.png", "render_depth.png", "panel.png", "results.json", "failures.png",
                 "error_vs_speed.png", "paper_motion_seed1_overlay.mp4"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    results = json.loads((out / "results.json").read_text())
    assert results["frames"]["30"] == 9 and "icp" in results["failures"]
    # A second run (`make demo` twice) replaces its own files and reuses its sequence; nothing hidden is left.
    sequence = (out / "paper_motion_seed1.h5").read_bytes()
    assert main(["demo", "--out", str(out), "--sequences", "1", "--seconds", "0.3", "--trackers", "icp"]) == 0
    again = json.loads((out / "results.json").read_text())
    assert (again["frames"], again["failures"]) == (results["frames"], results["failures"])
    assert (out / "paper_motion_seed1.h5").read_bytes() == sequence
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]
