"""``rgbde demo``: the main job end to end, offline, on a CPU, in a few minutes.

Renders the embedded default object, simulates short fast-motion RGB-D-E
sequences (the paper's hand-held motion with bursts up to ~1 m/s), tracks the
object in them with the RGB-D tracker (frame), the RGB-D-E cascade and ICP
using the shipped weights, and prints the paper's failure table at 30, 15 and
10 fps, with plots and an overlay video.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rgbde.cli import arg_types


def register(sub) -> None:
    p = sub.add_parser("demo", help="simulate fast-motion sequences, track them (frame, cascade, icp), "
                                    "print the failure table, write plots and a video",
                       description="Render the default object, simulate fast-motion RGB-D-E sequences with "
                       "ground truth, run the frame, cascade and icp trackers with the shipped weights, and "
                       "write the failure table, plots and an overlay video into OUT.")
    p.add_argument("--out", type=arg_types.output_folder, default=Path("demo_out"), help="output folder")
    p.add_argument("--sequences", type=arg_types.count, default=2, help="number of simulated sequences")
    p.add_argument("--seconds", type=arg_types.positive_float, default=4.0, help="duration of each sequence [s]")
    p.add_argument("--seed", type=arg_types.seed, default=1, help="seed of the first sequence (the others follow)")
    p.add_argument("--trackers", default="frame,cascade,icp", help="comma-separated trackers")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The demo owns OUT: every run replaces the files it wrote there before (and reuses its sequences)."""
    from rgbde.cli import cmd_render
    from rgbde.cli.cmd_evaluate import _write_outputs, output_paths
    from rgbde.io import load_sequence
    from rgbde.io.outputs import OutputPlan
    from rgbde.learn.weights import shipped_path
    from rgbde.synth.sequence import SequenceConfig, simulate_sequence
    from rgbde.track.evaluate import evaluate_sequences, failure_table, summarise
    from rgbde.track.factory import tracker_factory
    from rgbde.viz.panel import frame_panel

    out = Path(args.out)
    paths = [out / f"paper_motion_seed{args.seed + k}.h5" for k in range(args.sequences)]
    first = paths[0].stem
    with OutputPlan(overwrite=True) as plan:
        plan.in_place(out, "--out")  # one demo at a time per folder
        files = {key: plan.file(path, "--out") for key, path in output_paths(out, [first]).items()}
        panel = plan.file(out / "panel.png", "--out")
        print("1/4 rendering the default object")
        # Through the real parser, so the render takes every option's default (a new option cannot be missed).
        from rgbde.cli.main import build_parser

        cmd_render.run(build_parser().parse_args(["render", "--out", str(out / "render.png"), "--overwrite"]))

        print(f"2/4 simulating {args.sequences} sequence(s) of {args.seconds:g} s with the paper's fast hand-held "
              f"motion")
        for k, path in enumerate(paths):
            cfg = SequenceConfig(seconds=args.seconds, seed=args.seed + k, motion="paper", rgb_scale=0.5,
                                 exposure_s=0.008, kinect_depth=True)
            if not path.exists():  # a re-run reuses what it made
                simulate_sequence(path, cfg)

        trackers = [t.strip() for t in args.trackers.split(",") if t.strip()]
        have_weights = shipped_path("event").exists() and shipped_path("frame").exists()
        if not have_weights:
            print("   (no shipped weights in rgbde/weights/: running icp only)")
            trackers = [t for t in trackers if t == "icp"] or ["icp"]
        print(f"3/4 tracking with {', '.join(trackers)} at 30, 15 and 10 fps (paper protocol)")
        sequences = {p.stem: load_sequence(p) for p in paths}
        try:
            results = evaluate_sequences(sequences, {t: tracker_factory(t) for t in trackers}, (30, 15, 10))
            summary = summarise(results)
            summary["protocol"] = "paper"
            print("4/4 writing results, plots and the overlay video")
            # The first sequence's video (at 30 fps): one video, not one per sequence.
            _write_outputs(files, summary, results, sequences)
            seq = sequences[first]
            frame_panel(seq, seq.num_frames // 2, panel)
        finally:
            for s in sequences.values():
                s.close()
    print()
    print(failure_table(summary))
    print(f"\nwrote into {out}/: render.png, panel.png, results.json, failures.png, error_vs_speed.png, "
          f"{first}_overlay.mp4, and the sequences (*.h5)")
    return 0
