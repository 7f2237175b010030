"""``rgbde inspect``: what a sequence holds (frames, duration, events, object speed)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rgbde.cli import arg_types


def register(sub) -> None:
    p = sub.add_parser(
        "inspect",
        help="summarise a sequence: frames, duration, event rate, object speed",
        description="Summarise a sequence (our .h5 layout or a folder in the paper's layout): "
        "frame count and rate, duration, image sizes, event count and rate, and object speed "
        "statistics from the ground-truth poses.",
    )
    p.add_argument("path", type=Path,
                   help="a sequence (.h5 or paper-layout folder) or a recording: Azure Kinect .mkv, "
                        "DAVIS .aedat4, DSEC-style events .h5, RPG events .txt")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--png", type=arg_types.output_file, default=None,
                   help="also draw a panel (events, last timestamps, RGB, depth) of --frame to this PNG")
    arg_types.add_overwrite(p, "the --png file")
    p.add_argument("--frame", type=int, default=-1, help="frame index for --png (default: the last)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.errors import InputError
    from rgbde.io.outputs import OutputPlan
    from rgbde.recordings import inspect_recording

    with OutputPlan(inputs={"path": args.path}, overwrite=args.overwrite) as plan:
        png = None if args.png is None else plan.file(args.png, "--png")
        info = inspect_recording(args.path)
        if info is not None:  # a raw recording, not a sequence
            if png is not None:
                raise InputError("--png", f"draws a sequence's frame; {args.path} is a recording (convert it first)")
            _emit(args.path, info, as_json=args.json)
            return 0
        stats = _sequence_summary(args.path, png, args.frame)
    _emit(args.path, stats, as_json=args.json)
    return 0


def _sequence_summary(path, png, frame: int) -> dict:
    """The sequence's statistics (and its object); with ``png``, the panel of ``frame`` drawn there."""
    from rgbde.io import load_sequence
    from rgbde.io.stats import sequence_stats

    with load_sequence(path) as seq:
        stats = sequence_stats(seq)
        if "object" in seq.meta:  # simulated: which object (the trackers' --object must match it)
            stats["object"] = {"name": seq.meta["object"], "diameter_m": seq.meta.get("object_diameter_m"),
                               "mesh_sha256": seq.meta.get("object_sha256")}
        if png is not None:
            from rgbde.viz.panel import frame_panel

            frame_panel(seq, frame, png)
    return stats


def _emit(path, summary: dict, *, as_json: bool) -> None:
    """Print a summary as one JSON object or as an indented table."""
    if as_json:
        print(json.dumps(summary, indent=2, default=_jsonable))
    else:
        print(f"{path}")
        _print_table(summary)


def _jsonable(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _print_table(stats: dict, indent: str = "  ") -> None:
    for key, value in stats.items():
        if isinstance(value, dict):
            print(f"{indent}{key}:")
            _print_table(value, indent + "  ")
        elif isinstance(value, float):
            print(f"{indent}{key:<28} {value:.4g}")
        else:
            print(f"{indent}{key:<28} {value}")
