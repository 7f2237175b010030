"""Two writers on one output: the second stops at once with a clear error (exit 2), the first one's result stays.

The first writer is a child process; the second runs in this process, which has rgbde imported already, so it
reaches the lock while the first is still writing.
"""

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rgbde.cli.main import main


def start(argv, err_path: Path) -> subprocess.Popen:
    with open(err_path, "w") as err:
        return subprocess.Popen([sys.executable, "-m", "rgbde.cli.main", *argv], stdout=subprocess.DEVNULL,
                                stderr=err)


def wait_for(path: Path, proc: subprocess.Popen, err_path: Path, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, f"the first writer ended first:\n{err_path.read_text()[-2000:]}"
        assert time.monotonic() < deadline, f"{path.name} never appeared"
        time.sleep(0.02)


def second_writer_refused(capsys, argv, first_pid: int, name: str) -> None:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert name in err and f"process {first_pid} is writing it" in err, err


def test_a_second_simulation_on_the_same_out_stops_and_the_first_result_is_intact(tmp_path, tmp_path_factory,
                                                                                     capsys):
    from rgbde.io import load_sequence

    out = tmp_path / "s.h5"
    err_path = tmp_path_factory.mktemp("stderr") / "first.err"
    first = start(["simulate", "sequence", "--seconds", "0.5", "--seed", "1", "--rgb-scale", "0.25",
                   "--no-progress", "--out", str(out)], err_path)
    try:
        wait_for(tmp_path / ".s.h5.lock", first, err_path)
        second_writer_refused(capsys, ["simulate", "sequence", "--seconds", "0.1", "--seed", "2", "--rgb-scale",
                                       "0.25", "--no-progress", "--overwrite", "--out", str(out)], first.pid, "s.h5")
        assert first.wait(timeout=300) == 0, err_path.read_text()[-2000:]
    finally:
        if first.poll() is None:
            first.kill()
    with load_sequence(out) as seq:  # the first writer's sequence, whole
        assert seq.meta["config"]["seed"] == 1 and seq.num_frames == 16
        seq.validate(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


def test_a_second_training_on_the_same_run_folder_stops_and_the_first_run_is_whole(tmp_path, tmp_path_factory,
                                                                                    capsys):
    from test_learn_train import SIZE, synthetic_dataset

    from rgbde.learn.weights import load_weights

    data = synthetic_dataset(tmp_path_factory.mktemp("data"), n=32)
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps({"base": "cpu", "input_size": SIZE, "epochs": 2, "batch_size": 8,
                                  "lr_step_epochs": 1, "threads": 1, "normalisation_samples": 16,
                                  "num_workers": 0}))
    run = tmp_path / "run"
    argv = ["train", "event", "--config", str(config), "--data", str(data), "--out", str(run), "--no-progress"]
    err_path = tmp_path_factory.mktemp("stderr") / "first.err"
    first = start(argv, err_path)
    try:
        wait_for(tmp_path / ".run.lock", first, err_path)
        second_writer_refused(capsys, argv, first.pid, "run")
        second_writer_refused(capsys, [*argv, "--overwrite"], first.pid, "run")
        assert first.wait(timeout=300) == 0, err_path.read_text()[-2000:]
    finally:
        if first.poll() is None:
            first.kill()
    rows = (run / "log.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 2  # header and both epochs of the first run
    _, meta = load_weights(run / "best.safetensors")
    assert meta["kind"] == "event" and meta["input_size"] == SIZE
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "tiny.json"]
    assert not [p.name for p in run.iterdir() if ".tmp-" in p.name]


@pytest.mark.parametrize("first_kind", ["file", "folder"])
def test_the_lock_is_exclusive_between_plans(tmp_path, first_kind):
    """The policy itself: a plan holding an output makes another plan on it fail, and frees it when done."""
    from rgbde.io.outputs import OutputBusy, OutputPlan

    out = tmp_path / "x"
    with OutputPlan() as a:
        if first_kind == "file":
            a.file(out).write_text("first")
        else:
            a.in_place(out)
        b = OutputPlan()
        with pytest.raises(OutputBusy, match="is writing it"):
            b.file(out)
        b.__exit__(None, None, None)
    with OutputPlan(overwrite=True) as c:
        c.file(out).write_text("done")
    assert out.read_text() == "done" and sorted(p.name for p in tmp_path.iterdir()) == ["x"]
