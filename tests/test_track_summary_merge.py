"""``rgbde evaluate --merge``: the summaries of evaluations run apart merge into the summary of one run over all."""

import json

import numpy as np
import pytest

from rgbde.cli.main import main
from rgbde.io import load_sequence
from rgbde.synth.sequence import SequenceConfig, simulate_sequence
from rgbde.track.evaluate import evaluate_sequences, summarise
from rgbde.track.summary_merge import merge_summaries

from oracles import StillTracker


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    d = tmp_path_factory.mktemp("merge")
    return [simulate_sequence(d / f"s{seed}.h5", SequenceConfig(seconds=0.4, seed=seed, motion="fast", rgb_scale=0.5),
                              progress=False) for seed in (3, 4)]


class LaggingTracker(StillTracker):
    """Keeps the pose of the frame before, so its errors and failures depend on the motion (not a constant)."""

    def __init__(self, seq):
        super().__init__()
        self.truth, self.i = seq.T_rgb_obj, 0

    def before_step(self, i):
        self.i = i

    def step(self, observation):
        self.T_rgb_obj = np.asarray(self.truth[max(self.i - 1, 0)])
        return self.T_rgb_obj


@pytest.fixture(scope="module")
def summaries(paths):
    """(one run's summary over both sequences, [each sequence's own summary])."""
    factories = {"still": lambda seq: StillTracker(), "lag": LaggingTracker}
    seqs = [load_sequence(p) for p in paths]
    try:
        whole = summarise(evaluate_sequences({p.stem: s for p, s in zip(paths, seqs)}, factories, (30, 15),
                                             progress=False))
        parts = [summarise(evaluate_sequences({p.stem: s}, factories, (30, 15), progress=False))
                 for p, s in zip(paths, seqs)]
    finally:
        for s in seqs:
            s.close()
    return whole, parts


def test_merged_summaries_equal_one_run_over_all_sequences(summaries):
    whole, parts = summaries
    merged = merge_summaries(parts, ["a", "b"])
    assert merged["sequences"] == whole["sequences"] == ["s3", "s4"]
    assert merged["frames"] == whole["frames"] and merged["failures"] == whole["failures"]
    assert merged["per_sequence"] == whole["per_sequence"]
    assert any(parts[0]["failures"]["still"][f] != parts[1]["failures"]["still"][f] or
               parts[0]["mean_rot_err_deg"]["lag"][f] != parts[1]["mean_rot_err_deg"]["lag"][f] for f in ("30", "15"))
    for key in ("mean_trans_err_mm", "mean_rot_err_deg"):
        for t in whole[key]:
            for f, v in whole[key][t].items():
                assert merged[key][t][f] == pytest.approx(v, rel=1e-12), (key, t, f)
    for t, speeds in whole["per_frame_errors"].items():
        for speed, row in speeds.items():
            got = merged["per_frame_errors"][t][speed]
            assert got["frames"] == row["frames"]
            for k in ("trans_err_mm", "rot_err_deg"):
                assert (got[k] is None and row[k] is None) or got[k] == pytest.approx(row[k], rel=1e-12)
    f30 = whole["frames"]["30"]
    assert merged["failures_per_1000"]["still"]["30"] == pytest.approx(1000 * whole["failures"]["still"]["30"] / f30)


def test_the_cli_merges_files_and_refuses_bad_ones(paths, summaries, tmp_path, capsys):
    whole, parts = summaries
    files = []
    for k, part in enumerate(parts):
        files.append(tmp_path / f"part{k}.json")
        files[-1].write_text(json.dumps(part))
    out = tmp_path / "merged"
    assert main(["evaluate", "--merge", *map(str, files), "--json", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["failures"] == whole["failures"]
    assert json.loads((out / "results.json").read_text())["failures"] == whole["failures"]
    assert (out / "failures.png").stat().st_size > 0
    assert main(["evaluate", "--merge", *map(str, files)]) == 0
    assert "failures per 1000 frames" in capsys.readouterr().out

    bad = tmp_path / "bad.json"
    other = tmp_path / "other.json"
    other.write_text(json.dumps(dict(parts[1], failures={"still": parts[1]["failures"]["still"]})))
    cases = [
        ([str(files[0]), str(files[0])], "also in"),  # a sequence twice
        ([str(files[0]), str(other)], "trackers"),  # another tracker set
        ([str(bad)], "not valid JSON"),
        ([str(files[0]), "--data", str(paths[0])], "without --data"),
    ]
    bad.write_text("{")
    for argv, words in cases:
        assert main(["evaluate", "--merge", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and len(err.splitlines()) == 1, err
    for broken in ({"sequences": "s3", "frames": {}, "failures": {}, "per_sequence": {}},
                   dict(parts[0], failures={"still": {"30": -1, "15": 0}}),
                   dict(parts[0], per_frame_errors={"still": {"slow": {"frames": "many"}}}),
                   [1, 2]):
        bad.write_text(json.dumps(broken))
        assert main(["evaluate", "--merge", str(bad)]) == 2
        err = capsys.readouterr().err.strip()
        assert "bad.json" in err and len(err.splitlines()) == 1, err
    assert main(["evaluate", "--trackers", "icp"]) == 2
    assert "--data" in capsys.readouterr().err
