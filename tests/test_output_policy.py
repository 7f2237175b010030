"""One output policy for every command (rgbde/io/outputs.py): no output destroys an input, an existing output needs
--overwrite, all outputs are checked before work and committed together, OS errors are one line with exit 2.

Every refusal checks the exit code 2, a one-line message naming the file or flag, and that every input (and any
earlier output) is byte-identical afterwards.
"""

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rgbde.cli.main import main

SONY = Path(__file__).parent / "data" / "calib" / "boofcv_sony_hx5v_chess"
TINY = ["--seconds", "0.05", "--rgb-scale", "0.25", "--no-progress"]


def digest(*paths) -> dict:
    """SHA-256 of every file under ``paths`` (a file or a folder), by path."""
    out = {}
    for path in paths:
        path = Path(path)
        for f in sorted([path] if path.is_file() else (p for p in path.rglob("*") if p.is_file())):
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def refused(capsys, argv, *names) -> str:
    """Run ``rgbde argv``; it must exit 2 with one line naming each of ``names``; returns that line."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for name in names:
        assert str(name) in err, (name, err)
    return err


def leftovers(folder) -> list[str]:
    """Hidden files (temporaries, locks) the commands may have left in ``folder``."""
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith("."))


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("seq") / "v.h5"
    assert main(["simulate", "sequence", *TINY, "--out", str(path)]) == 0
    return path


@pytest.fixture
def work(seq, tmp_path) -> Path:
    """A copy of the sequence in a fresh folder."""
    shutil.copy(seq, tmp_path / "v.h5")
    return tmp_path / "v.h5"


# ------------------------------------------------------------------ outputs that are inputs


def test_track_out_naming_its_own_sequence_is_refused(work, capsys):
    before = digest(work)
    refused(capsys, ["track", "--data", str(work), "--tracker", "icp", "--out", str(work)], "--out", work.name,
            "is also an input (--data)")
    assert digest(work) == before


def test_inspect_png_naming_the_sequence_is_refused(work, capsys):
    before = digest(work)
    refused(capsys, ["inspect", str(work), "--png", str(work)], "--png", work.name, "is also an input")
    assert digest(work) == before


@pytest.mark.parametrize("link", ["symlink", "hardlink"])
def test_an_output_linked_to_an_input_is_refused(work, capsys, link):
    alias = work.with_name("alias.npy")
    (os.symlink if link == "symlink" else os.link)(work, alias)
    before = digest(work)
    refused(capsys, ["track", "--data", str(work), "--tracker", "icp", "--out", str(alias), "--overwrite"],
            "--out", "alias.npy", "is also an input")
    assert digest(work) == before


def test_an_output_inside_an_input_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "paper_seq"
    assert main(["simulate", "sequence", *TINY, "--out", str(folder)]) == 0
    before = digest(folder)
    refused(capsys, ["track", "--data", str(folder), "--tracker", "icp", "--out", str(folder / "poses.npy")],
            "--out", "lies inside the input", "--data")
    assert digest(folder) == before


def test_calibration_output_over_one_of_its_photos_is_refused(tmp_path, capsys):
    for p in sorted(SONY.glob("*.jpg"))[:3]:
        shutil.copy(p, tmp_path / p.name)
    photo = sorted(tmp_path.glob("*.jpg"))[0]
    before = digest(tmp_path)
    refused(capsys, ["calibrate", "intrinsics", "--images", str(tmp_path / "*.jpg"), "--board", "6x4", "--square",
                     "0.03", "--out", str(photo)], "--out", photo.name, "is also an input (--images)")
    assert digest(tmp_path) == before and leftovers(tmp_path) == []


@pytest.mark.parametrize("flags, named", [
    (["--out", "c.json", "--report", "c.json"], "--report"),
    (["--out", "c.json", "--yaml", "c.json"], "--yaml"),
    (["--out", "c.json", "--report", "r.yaml", "--yaml", "r.yaml"], "--yaml"),
])
def test_two_outputs_of_one_calibration_naming_one_file_are_refused(tmp_path, capsys, flags, named):
    shutil.copy(sorted(SONY.glob("*.jpg"))[0], tmp_path / "a.jpg")
    flags = [f if f.startswith("--") else str(tmp_path / f) for f in flags]
    refused(capsys, ["calibrate", "intrinsics", "--images", str(tmp_path / "a.jpg"), "--board", "6x4", "--square",
                     "0.03", *flags], named, "is also the output of")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.jpg"]


def test_a_replaced_output_folder_holding_an_input_is_refused(tmp_path, capsys):
    folder = tmp_path / "out"
    folder.mkdir()
    np.savez(folder / "traj.npz", t_us=np.arange(0, 200_001, 10_000), T_rgb_obj=np.tile(np.eye(4), (21, 1, 1)))
    before = digest(folder)
    refused(capsys, ["simulate", "sequence", *TINY, "--trajectory", str(folder / "traj.npz"), "--out", str(folder),
                     "--overwrite"], "--out", "would replace the folder holding the input", "traj.npz")
    assert digest(folder) == before


def test_test_time_may_edit_its_weights_in_place_only_with_overwrite(tmp_path, capsys):
    from rgbde.learn.weights import read_metadata, shipped_path

    weights = tmp_path / "w.safetensors"
    shutil.copy(shipped_path("event"), weights)
    before = digest(weights)
    argv = ["test-time", "event", "--weights", str(weights), "--mode", "mirror", "--out", str(weights)]
    refused(capsys, argv, "w.safetensors", "already exists; pass --overwrite")
    assert digest(weights) == before
    assert main([*argv, "--overwrite"]) == 0
    assert read_metadata(weights)["test_time"] == "mirror" and leftovers(tmp_path) == []


# ------------------------------------------------------------------ existing outputs need --overwrite


def _existing_output_cases(work: Path):
    folder = work.parent
    imgs = folder / "imgs"
    imgs.mkdir()
    shutil.copy(sorted(SONY.glob("*.jpg"))[0], imgs / "a.jpg")
    return {
        "render": (["render", "--out", str(folder / "r.png")], folder / "r.png"),
        "track": (["track", "--data", str(work), "--tracker", "icp", "--out", str(folder / "p.npy")],
                  folder / "p.npy"),
        "export": (["export", "event", "--out", str(folder / "e.onnx")], folder / "e.onnx"),
        "calibrate": (["calibrate", "intrinsics", "--images", str(imgs / "*.jpg"), "--board", "6x4", "--square",
                       "0.03", "--out", str(folder / "c.json")], folder / "c.json"),
        "inspect": (["inspect", str(work), "--png", str(folder / "panel.png")], folder / "panel.png"),
        "simulate": (["simulate", "sequence", *TINY, "--out", str(folder / "s.h5")], folder / "s.h5"),
    }


@pytest.mark.parametrize("command", ["render", "track", "export", "calibrate", "inspect", "simulate"])
def test_an_existing_output_needs_overwrite(work, capsys, command):
    argv, out = _existing_output_cases(work)[command]
    out.write_bytes(b"the user's earlier result")
    before = digest(work, out)
    refused(capsys, argv, out.name, "already exists; pass --overwrite")
    assert digest(work, out) == before and leftovers(work.parent) == []


def test_render_overwrites_with_overwrite_and_then_both_images_are_new(tmp_path, capsys):
    out = tmp_path / "r.png"
    for p in (out, tmp_path / "r_depth.png"):
        p.write_bytes(b"old")
    assert main(["render", "--camera", "davis", "--out", str(out), "--overwrite"]) == 0
    import cv2

    assert cv2.imread(str(out)).shape == (260, 346, 3)
    assert cv2.imread(str(tmp_path / "r_depth.png")).shape == (260, 346, 3)
    assert leftovers(tmp_path) == []


def test_dataset_passes_overwrite_to_the_library(tmp_path, monkeypatch):
    from rgbde.learn import shards

    seen = {}
    monkeypatch.setattr(shards, "write_dataset", lambda *a, **kw: seen.update(kw) or [])
    assert main(["dataset", "event", "--n", "4", "--config", "cpu", "--out", str(tmp_path / "d"), "--overwrite"]) == 0
    assert seen["overwrite"] is True
    assert main(["dataset", "event", "--n", "4", "--config", "cpu", "--out", str(tmp_path / "d")]) == 0
    assert seen["overwrite"] is False


# ------------------------------------------------------------------ all outputs checked first, committed together


def test_render_leaves_no_colour_image_when_its_depth_image_cannot_be_written(tmp_path, capsys):
    (tmp_path / "r_depth.png").mkdir()  # a folder where the depth image must go
    refused(capsys, ["render", "--out", str(tmp_path / "r.png")], "r_depth.png", "is a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r_depth.png"]


def test_render_puts_both_earlier_images_back_when_the_second_move_fails(tmp_path, capsys, monkeypatch):
    out, depth = tmp_path / "r.png", tmp_path / "r_depth.png"
    out.write_bytes(b"old colour")
    depth.write_bytes(b"old depth")
    real_replace = os.replace

    def failing_replace(src, dst):
        if Path(dst).name == "r_depth.png":
            raise OSError(28, "No space left on device", str(src))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing_replace)
    refused(capsys, ["render", "--camera", "davis", "--out", str(out), "--overwrite"], "r_depth.png",
            "no space left")
    assert out.read_bytes() == b"old colour" and depth.read_bytes() == b"old depth"
    assert leftovers(tmp_path) == []


def test_track_leaves_no_poses_when_the_video_cannot_be_written(work, capsys, monkeypatch):
    import rgbde.viz.video

    def no_permission(seq, runs, path, **kw):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(rgbde.viz.video, "overlay_video", no_permission)
    before = digest(work)
    err = refused(capsys, ["track", "--data", str(work), "--tracker", "icp", "--out", str(work.parent / "p.npy"),
                           "--video", str(work.parent / "p.mp4")], "p.mp4", "Permission denied")
    assert ".tmp-" not in err  # the message names the output, not its temporary
    assert digest(work) == before
    assert sorted(p.name for p in work.parent.iterdir()) == ["v.h5"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_track_into_a_read_only_folder_is_refused_before_tracking(work, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        refused(capsys, ["track", "--data", str(work), "--tracker", "icp", "--out", str(tmp_path / "p.npy"),
                         "--video", str(ro / "p.mp4")], "p.mp4", "Permission denied")
        assert not (tmp_path / "p.npy").exists() and list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_export_keeps_the_earlier_onnx_file_when_its_check_fails(tmp_path, capsys):
    out = tmp_path / "e.onnx"
    out.write_bytes(b"an earlier, good ONNX file")
    err = refused(capsys, ["export", "event", "--out", str(out), "--overwrite", "--atol", "0"], "e.onnx",
                  "differs from PyTorch")
    assert ".tmp-" not in err
    assert out.read_bytes() == b"an earlier, good ONNX file" and leftovers(tmp_path) == []


# ------------------------------------------------------------------ OS errors and sizes


def test_an_output_whose_parent_is_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "f").write_text("a file")
    refused(capsys, ["simulate", "sequence", *TINY, "--out", str(tmp_path / "f" / "s.h5")], "s.h5",
            "is not a folder")


def _unwritable(folder: str) -> bool:
    try:
        os.close(os.open(os.path.join(folder, ".rgbde_probe"), os.O_WRONLY | os.O_CREAT | os.O_EXCL))
    except OSError:
        return os.path.isdir(folder)
    os.unlink(os.path.join(folder, ".rgbde_probe"))
    return False


@pytest.mark.skipif(not _unwritable("/sys"), reason="needs a folder nobody may write (Linux /sys)")
def test_an_output_in_a_folder_without_write_permission_is_one_line(capsys):
    refused(capsys, ["render", "--out", "/sys/rgbde_render.png"], "/sys/rgbde_render.png", "cannot write in /sys")


def test_an_os_error_while_writing_is_one_line_naming_the_file(work, capsys, monkeypatch):
    import rgbde.io.outputs

    def full(path):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(rgbde.io.outputs, "fsync_tree", full)
    refused(capsys, ["track", "--data", str(work), "--tracker", "icp", "--out", str(work.parent / "p.npy")],
            "p.npy", "no space left on the device")
    assert sorted(p.name for p in work.parent.iterdir()) == ["v.h5"]


@pytest.mark.parametrize("kind", ["sequence", "events"])
def test_a_simulation_that_cannot_fit_is_refused_before_allocating(tmp_path, capsys, kind):
    refused(capsys, ["simulate", kind, "--seconds", "1e12", "--out", str(tmp_path / "s.h5")], "--seconds",
            "needs at least")
    assert list(tmp_path.iterdir()) == []


def test_the_size_estimate_is_a_lower_bound_of_a_real_sequence(seq):
    from rgbde.cli.cmd_simulate import sequence_size_estimate
    from rgbde.synth.sequence import SequenceConfig

    est = sequence_size_estimate(SequenceConfig(seconds=0.05, rgb_scale=0.25), in_memory_frames=False)
    assert 0 < est["disk_bytes"] < seq.stat().st_size
    assert est["memory_bytes"] == 2 * (8 + 8 + 128)


# ------------------------------------------------------------------ locks and stale temporaries


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_lock_and_temporaries_of_a_killed_run_are_taken_over_and_removed(tmp_path, capsys):
    import socket

    out = tmp_path / "s.h5"
    pid = _dead_pid()
    (tmp_path / ".s.h5.lock").write_text(f"{pid} {socket.gethostname()}\n")
    for name in (f".s.h5.tmp-{pid}", f"..s.h5.tmp-{pid}.h5.tmp-{pid}", f".s.tmp-{pid}.h5"):
        (tmp_path / name).write_bytes(b"half a sequence")
    (tmp_path / ".other.h5.tmp-1").write_bytes(b"not ours")  # another output's: left alone
    assert main(["simulate", "sequence", *TINY, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"taking over the lock {tmp_path / '.s.h5.lock'} of process {pid}" in err
    assert err.count("a temporary left by a killed run") == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.h5.tmp-1", "s.h5"]


def test_a_live_writers_lock_stops_a_second_writer_and_its_output_stays(tmp_path, capsys):
    import socket

    out = tmp_path / "r.png"
    out.write_bytes(b"the first writer's result")
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (tmp_path / ".r.png.lock").write_text(f"{sleeper.pid} {socket.gethostname()}\n")
        refused(capsys, ["render", "--out", str(out), "--overwrite"], "r.png", f"process {sleeper.pid} is writing it")
    finally:
        sleeper.kill()
        sleeper.wait()
    assert out.read_bytes() == b"the first writer's result"
    assert leftovers(tmp_path) == [".r.png.lock"]  # the other writer's lock is not ours to remove


def test_a_lock_of_another_host_is_never_taken_over(tmp_path, capsys):
    (tmp_path / ".r.png.lock").write_text("1 some-other-host\n")
    refused(capsys, ["render", "--out", str(tmp_path / "r.png")], "r.png", "process 1 on some-other-host")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".r.png.lock"]


def test_a_kept_aside_earlier_output_is_restored_when_a_commit_was_killed(tmp_path, capsys):
    from rgbde.io.atomic import remove_stale_temporaries

    out = tmp_path / "run"
    pid = _dead_pid()
    (tmp_path / f".run.old-{pid}").mkdir()
    (tmp_path / f".run.old-{pid}" / "last.pt").write_bytes(b"the earlier run")
    remove_stale_temporaries(out)
    assert (out / "last.pt").read_bytes() == b"the earlier run"
    assert "restored" in capsys.readouterr().err
