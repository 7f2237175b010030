"""SIGKILL at a random point (no clean-up runs): the next run succeeds, writes the same bytes as an uninterrupted
run, takes over the dead run's lock and removes its temporaries; nothing hidden is left beside the output."""

import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest


def kill_at_random(argv, lock: Path, delay_s: float) -> bool:
    """Start ``rgbde argv``, wait until it holds ``lock``, then SIGKILL it ``delay_s`` later (if still running);
    returns whether it died holding the lock."""
    proc = subprocess.Popen([sys.executable, "-m", "rgbde.cli.main", *argv], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not lock.exists():
            assert proc.poll() is None, "the command ended without taking its lock"
            assert time.monotonic() < deadline, "the command never took its lock"
            time.sleep(0.01)
        time.sleep(delay_s)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        return lock.exists()
    finally:
        if proc.poll() is None:
            proc.kill()


def text_events(path: Path, n: int = 200_000) -> Path:
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.integers(1, 20, n)) / 1e6
    with open(path, "w") as f:
        for ti, x, y, p in zip(t, rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n)):
            f.write(f"{ti:.6f} {x} {y} {p}\n")
    return path


CASES = {
    # name: (argv without --out, output file name, longest useful delay after the lock [s])
    "simulate": (["simulate", "sequence", "--seconds", "0.3", "--seed", "4", "--rgb-scale", "0.25", "--no-progress"],
                 "s.h5", 2.0),
    "export": (["export", "event"], "e.onnx", 4.0),
    "convert": (["convert", "--sensor-size", "346", "260"], "ev.h5", 1.5),
    "calibrate": (["calibrate", "intrinsics", "--images",
                   str(Path(__file__).parent / "data" / "calib" / "boofcv_sony_hx5v_chess" / "*.jpg"),
                   "--board", "6x4", "--square", "0.03"], "cam.json", 3.0),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_killed_run_is_redone_to_the_same_bytes_and_leaves_nothing(case, tmp_path, capsys):
    """The reference and the redo run in this process (rgbde imported once); the killed run is a child."""
    from rgbde.cli.main import main

    argv, name, longest = CASES[case]
    if case == "convert":
        argv = [*argv, "--events", str(text_events(tmp_path / "ev.txt"))]
    ref_dir, dir_ = tmp_path / "ref", tmp_path / "killed"
    ref_dir.mkdir()
    dir_.mkdir()
    assert main([*argv, "--out", str(ref_dir / name)]) == 0
    delay = random.Random(case).uniform(0, longest)
    held = kill_at_random([*argv, "--out", str(dir_ / name)], dir_ / f".{name}.lock", delay)
    capsys.readouterr()
    assert main([*argv, "--out", str(dir_ / name), "--overwrite"]) == 0  # the killed run may have finished
    if held:  # killed while holding its lock: the next run takes it over, saying so
        assert f"taking over the lock {dir_ / f'.{name}.lock'}" in capsys.readouterr().err
    # Every output of the command (calibrate writes a YAML twin and a report beside its JSON), no more.
    made = sorted(p.name for p in ref_dir.iterdir())
    assert name in made
    assert sorted(p.name for p in dir_.iterdir()) == made, f"killed {delay:.2f} s after the lock"
    for out in made:
        assert (dir_ / out).read_bytes() == (ref_dir / out).read_bytes(), f"{out}: killed {delay:.2f} s after the lock"
