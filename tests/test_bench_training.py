"""``rgbde bench train``: runs both nets in both precisions and reports finite throughputs (no timing asserted)."""

import math

from rgbde.bench.training import bench_training
from rgbde.cli.main import main


def test_bench_training_reports_both_precisions_for_both_nets():
    out = bench_training(repeats=1, warmup=0, batch=2, threads=1)
    assert out["batch"] == 2 and out["threads"] == 1
    assert out["event"]["input_size"] == 100 and out["frame"]["input_size"] == 96
    for kind in ("event", "frame"):
        row = out[kind]
        for key in ("fp32_samples_per_s", "bf16_samples_per_s", "bf16_speedup"):
            assert math.isfinite(row[key]) and row[key] > 0
        assert row["bf16_speedup"] == row["bf16_samples_per_s"] / row["fp32_samples_per_s"]


def test_bench_cli_lists_the_train_stage(capsys):
    import pytest

    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    assert "train" in capsys.readouterr().out
