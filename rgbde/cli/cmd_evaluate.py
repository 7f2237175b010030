"""``rgbde evaluate`` and ``rgbde track``: the paper's protocol on sequences."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _trackers(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="failure table (paper Table 1), errors vs speed, overlay videos",
        description="Run trackers over sequences with the paper's protocol: a failure is a translation "
        "error > 3 cm or a rotation error > 20 deg, then a reset to ground truth; frame rates by "
        "down-sampling; events always over the 33 ms before each frame.",
    )
    p.add_argument("--data", type=Path, nargs="+", required=True, help="sequences (.h5 or paper-layout folders)")
    p.add_argument("--trackers", type=_trackers, default=["frame", "cascade", "icp"],
                   help="comma-separated: frame, event, cascade, icp")
    p.add_argument("--fps", type=lambda s: [int(x) for x in s.split(",")], default=[30, 15, 10],
                   help="frame rates, comma-separated (default 30,15,10)")
    p.add_argument("--protocol", choices=["paper", "released"], default="paper",
                   help="paper (default) or the authors' released script (0.3 m, reset after 7 failures)")
    p.add_argument("--out", type=Path, default=None, help="folder for results.json, plots and videos")
    _weights_args(p)
    p.add_argument("--no-video", action="store_true", help="skip the overlay videos")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run_evaluate)

    q = sub.add_parser("track", help="track the object through one sequence",
                       description="Track the object through a sequence from its first ground-truth pose "
                       "(no resets) and save the poses T_rgb_obj as (N, 4, 4) .npy.")
    q.add_argument("--data", type=Path, required=True, help="sequence (.h5 or paper-layout folder)")
    q.add_argument("--tracker", default="cascade", help="frame, event, cascade or icp")
    q.add_argument("--out", type=Path, required=True, help="output .npy of poses")
    q.add_argument("--video", type=Path, default=None, help="also write an overlay MP4")
    _weights_args(q)
    q.set_defaults(func=run_track)


def _weights_args(p) -> None:
    p.add_argument("--event-weights", type=Path, default=None, help="event net .safetensors (default: shipped)")
    p.add_argument("--frame-weights", type=Path, default=None, help="RGB-D net .safetensors (default: shipped)")


def _weights(args) -> dict:
    return {k: v for k, v in (("event", args.event_weights), ("frame", args.frame_weights)) if v is not None}


def run_evaluate(args: argparse.Namespace) -> int:
    from rgbde.io import load_sequence
    from rgbde.track.evaluate import evaluate_sequences, failure_table, summarise
    from rgbde.track.factory import tracker_factory
    from rgbde.track.protocol import Protocol

    factories = {t: tracker_factory(t, weights=_weights(args)) for t in args.trackers}
    sequences = {}
    try:
        for path in args.data:
            sequences[_name(path)] = load_sequence(path)
        results = evaluate_sequences(sequences, factories, args.fps, protocol=Protocol.named(args.protocol))
        summary = summarise(results)
        summary["protocol"] = args.protocol
        if args.out is not None:
            _write_outputs(args.out, summary, results, sequences, skip_video=args.no_video)
    finally:
        for seq in sequences.values():
            seq.close()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(failure_table(summary))
        if args.out is not None:
            print(f"\nwrote {args.out}/results.json, failures.png, error_vs_speed.png"
                  + ("" if args.no_video else " and overlay videos"))
    return 0


def _name(path: Path) -> str:
    return path.stem if path.suffix else path.name


def _write_outputs(out: Path, summary: dict, results, sequences: dict, *, skip_video: bool) -> None:
    from rgbde.assets import default_object
    from rgbde.io.atomic import atomic_write_path
    from rgbde.viz.plots import error_vs_speed_plot, failures_plot

    out.mkdir(parents=True, exist_ok=True)
    with atomic_write_path(out / "results.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
    failures_plot(summary, out / "failures.png")
    error_vs_speed_plot(results, out / "error_vs_speed.png")
    if not skip_video:
        from rgbde.viz.video import overlay_video

        mesh = default_object().mesh
        for r in results:
            fps = max(r.runs[next(iter(r.runs))])
            overlay_video(sequences[r.name], {t: r.runs[t][fps] for t in r.runs}, out / f"{r.name}_overlay.mp4",
                          mesh=mesh)


def run_track(args: argparse.Namespace) -> int:
    from rgbde.io import load_sequence
    from rgbde.io.atomic import atomic_write_path
    from rgbde.track.evaluate import track_sequence
    from rgbde.track.factory import tracker_factory
    from rgbde.track.protocol import Protocol

    with load_sequence(args.data) as seq:
        tracker = tracker_factory(args.tracker, weights=_weights(args))(seq)
        # No resets: thresholds that never trigger.
        never = Protocol(name="none", max_translation_m=np.inf, max_rotation_deg=np.inf)
        run = track_sequence(tracker, seq, protocol=never)
        with atomic_write_path(args.out) as tmp:
            with open(tmp, "wb") as f:
                np.save(f, run.T_est)
        print(f"wrote {args.out}: {len(run.T_est)} poses; mean error {run.trans_err_m[1:].mean() * 1e3:.1f} mm, "
              f"{run.rot_err_deg[1:].mean():.1f} deg; median {np.median(run.step_ms[1:]):.1f} ms per frame")
        if args.video is not None:
            from rgbde.assets import default_object
            from rgbde.viz.video import overlay_video

            overlay_video(seq, {args.tracker: run}, args.video, mesh=default_object().mesh)
            print(f"wrote {args.video}")
    return 0
