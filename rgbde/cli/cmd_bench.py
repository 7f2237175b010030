"""``rgbde bench``: timings (medians after warm-up) of rgbde's stages."""

from __future__ import annotations

import argparse
import json
import platform

from rgbde.cli import arg_types


def register(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="benchmark stages (render, events, nets, train, track, all); medians after warm-up",
        description="Time rgbde's stages on this machine: medians over repeated runs after a warm-up, "
        "with peers timed in the same run where they are installed.",
    )
    p.add_argument("stage", nargs="?", default="all", choices=list(_STAGES) + ["all"], help="what to time")
    p.add_argument("--repeats", type=arg_types.count, default=None, help="timed repetitions (default: per stage)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _bench_render(repeats):
    from rgbde.bench.render import bench_render

    return bench_render(**({} if repeats is None else {"repeats": repeats}))


def _bench_events(repeats):
    from rgbde.bench.events import bench_events

    return bench_events(**({} if repeats is None else {"repeats": repeats}))


def _bench_nets(repeats):
    from rgbde.bench.nets import bench_nets

    return bench_nets(**({} if repeats is None else {"repeats": repeats}))


def _bench_train(repeats):
    from rgbde.bench.training import bench_training

    return bench_training(**({} if repeats is None else {"repeats": repeats}))


def _bench_track(repeats):
    from rgbde.bench.track import bench_track

    return bench_track(**({} if repeats is None else {"repeats": repeats}))


_STAGES = {"render": _bench_render, "events": _bench_events, "nets": _bench_nets, "train": _bench_train,
           "track": _bench_track}


def machine() -> dict:
    import os

    import numpy as np

    info = {
        "python": platform.python_version(),
        "processor": _cpu_name() or platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
        "numpy": np.__version__,
    }
    for mod in ("torch", "onnxruntime", "moderngl"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # not installed or no version: leave it out
            pass
    return info


def _cpu_name() -> str | None:
    """The CPU model from /proc/cpuinfo (Linux), else None."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def run(args: argparse.Namespace) -> int:
    stages = list(_STAGES) if args.stage == "all" else [args.stage]
    results = {"machine": machine()}
    for stage in stages:
        results[stage] = _STAGES[stage](args.repeats)
    if args.json:
        print(json.dumps(results if len(stages) > 1 else {"machine": results["machine"], **results[stages[0]]},
                         indent=2, default=str))
        return 0
    print("machine: " + ", ".join(f"{k} {v}" for k, v in results["machine"].items()))
    for stage in stages:
        print(f"\n[{stage}]")
        _print_flat(results[stage])
    return 0


def _print_flat(d: dict, prefix: str = "") -> None:
    for key, value in d.items():
        if isinstance(value, dict):
            _print_flat(value, prefix + key + ".")
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            # Table rows (render cases, peers): one line per field, not one long repr.
            for i, row in enumerate(value):
                _print_flat(row, f"{prefix}{key}[{i}].")
        elif isinstance(value, float):
            print(f"  {prefix + key:<40} {value:10.3f}")
        else:
            print(f"  {prefix + key:<40} {value}")
