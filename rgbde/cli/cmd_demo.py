"""``rgbde demo``: what exists so far, end to end, offline, on a CPU, in about a minute."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("demo", help="render the default object, simulate a short sequence and inspect it",
                       description="Render the embedded default object over a background photo, simulate a "
                       "short RGB-D-E sequence with ground truth, and summarise it. Writes into OUT.")
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    p.add_argument("--seconds", type=float, default=1.0, help="sequence duration [s]")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.cli import cmd_render
    from rgbde.io import load_sequence
    from rgbde.io.stats import sequence_stats
    from rgbde.synth.sequence import SequenceConfig, simulate_sequence
    from rgbde.viz.panel import frame_panel

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("1/3 rendering the default object")
    render_args = argparse.Namespace(translation=[0.0, 0.0, 0.6], rotvec_deg=[165.0, 45.0, 0.0], camera="kinect",
                                     background="coffee", background_distance=1.2, ambient=0.4,
                                     out=out / "render.png")
    cmd_render.run(render_args)

    print(f"2/3 simulating a {args.seconds:g} s sequence (RGB-D 30 fps, events, APS, ground truth)")
    seq_path = simulate_sequence(out / "sequence.h5", SequenceConfig(seconds=args.seconds, seed=args.seed,
                                                                     rgb_scale=0.5), overwrite=True)

    print("3/3 inspecting it")
    with load_sequence(seq_path) as seq:
        stats = sequence_stats(seq)
        frame_panel(seq, seq.num_frames - 1, out / "panel.png")
    (out / "sequence_stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    from rgbde.cli.cmd_inspect import _print_table

    print(str(seq_path))
    _print_table(stats)
    print(f"\nwrote {out}/render.png, render_depth.png, sequence.h5, panel.png, sequence_stats.json")
    return 0

