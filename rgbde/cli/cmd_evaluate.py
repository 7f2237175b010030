"""``rgbde evaluate`` and ``rgbde track``: the paper's protocol on sequences."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from rgbde.cli import arg_types
from rgbde.cli.tracker_options import tracker_from_args as _factory
from rgbde.errors import InputError
from rgbde.geometry.conventions import mm_from_m


def _trackers(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated tracker names, got {text!r}")
    return names


def register(sub) -> None:
    from rgbde.track.factory import TRACKERS
    from rgbde.track.protocol import PROTOCOLS

    p = sub.add_parser(
        "evaluate",
        help="failure table (paper Table 1), errors vs speed, overlay videos",
        description="Run trackers over sequences with the paper's protocol: a failure is a translation "
        "error > 3 cm or a rotation error > 20 deg, then a reset to ground truth; frame rates by "
        "down-sampling; events over the 33 ms before each frame (--protocol continuous: every event since "
        "the previous frame).",
    )
    # extend: `--data a.h5 b.h5` and `--data a.h5 --data b.h5` both evaluate both (a plain nargs="+" keeps the last).
    p.add_argument("--data", type=Path, nargs="+", action="extend",
                   help="sequences (.h5 or paper-layout folders); repeat or list several")
    p.add_argument("--merge", type=Path, nargs="+", action="extend", metavar="SUMMARY.json",
                   help="instead of --data: merge the JSON summaries of evaluations run apart (`--json` output or "
                        "OUT/results.json; e.g. one process per sequence) into the summary of them all")
    p.add_argument("--trackers", type=_trackers, default=["frame", "cascade", "icp"],
                   help="comma-separated: " + ", ".join(TRACKERS))
    p.add_argument("--fps", type=arg_types.positive_int_list, default=[30, 15, 10],
                   help="frame rates, comma-separated (default 30,15,10)")
    p.add_argument("--protocol", choices=PROTOCOLS, default="paper",
                   help="paper (default); released: the authors' script (0.3 m, reset after 7 failures); "
                        "continuous: the paper's thresholds with every event since the previous frame, "
                        "stepped through in 33 ms pieces")
    p.add_argument("--out", type=arg_types.output_folder, default=None,
                   help="folder for results.json, plots and videos")
    _weights_args(p)
    p.add_argument("--no-video", action="store_true", help="skip the overlay videos")
    arg_types.add_overwrite(p, "the files in OUT")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run_evaluate)

    q = sub.add_parser("track", help="track the object through one sequence",
                       description="Track the object through a sequence from its first ground-truth pose "
                       "(no resets) and save the poses T_rgb_obj as (N, 4, 4) .npy; with --live, from live "
                       "sources (--kinect, --events) as they arrive.")
    q.add_argument("--data", type=Path,
                   help="sequence (.h5 or paper-layout folder), or a recording folder (replayed as --live "
                        "--kinect REC/)")
    q.add_argument("--tracker", default=None,
                   help=", ".join(TRACKERS) + " (default: cascade-dual+icp; cascade-live with --live or --realtime)")
    q.add_argument("--out", type=arg_types.output_file, required=True, help="output .npy of poses")
    q.add_argument("--video", type=arg_types.mp4_file, default=None, help="also write an overlay MP4")
    arg_types.add_overwrite(q, "OUT and the video")
    q.add_argument("--realtime", action="store_true",
                   help="replay the sequence at its recorded rate through the streaming tracker (event packets "
                        "and frames as they arrive); report dropped frames, latency percentiles and peak memory")
    q.add_argument("--speed", type=arg_types.positive_float, default=1.0,
                   help="replay speed factor for --realtime, and of a file source with --live (default 1)")
    q.add_argument("--protocol", choices=["paper", "continuous"], default=None,
                   help="which events each frame is tracked with: paper (the default offline), the 33 ms before "
                        "it; continuous (the default with --live), every event since the previous tracked frame "
                        "(33 ms pieces)")
    q.add_argument("--json", action="store_true", help="print the summary as JSON")
    _weights_args(q)
    from rgbde.cli.cmd_track import add_live_args

    add_live_args(q)
    q.set_defaults(func=run_track)


def _weights_args(p) -> None:
    from rgbde.track.backends import BACKENDS, DEFAULT_BACKEND

    p.add_argument("--object", default=None, metavar="REF",
                   help="the tracked object: an embedded name or a folder with an object.json (`rgbde object "
                        "init`); default: the duck. The weights must have been trained for it")
    p.add_argument("--event-weights", type=Path, default=None, help="event net .safetensors (default: shipped)")
    p.add_argument("--frame-weights", type=Path, default=None, help="RGB-D net .safetensors (default: shipped)")
    p.add_argument("--backend", choices=BACKENDS, default=DEFAULT_BACKEND,
                   help=f"how the networks run: onnx (ONNX Runtime, the fast path) or torch (eager, the "
                        f"reference); default {DEFAULT_BACKEND}")
    p.add_argument("--threads", type=arg_types.count, default=None,
                   help="intra-op threads per network (default: RGBDE_THREADS, else OMP_NUM_THREADS, "
                        "else min(2, cores))")


def _open(path: Path, args):
    """The sequence at ``path``, refused if it was simulated with another object than ``--object``."""
    from rgbde.assets import load_object
    from rgbde.assets.object_model import check_recorded_object
    from rgbde.io import load_sequence

    seq = load_sequence(path)
    try:
        if seq.T_rgb_obj is None:
            raise InputError(path, "has no ground-truth poses; evaluate and track need them (to score, and to "
                                   "start the tracker)")
        check_recorded_object(seq.meta, load_object(args.object), path)
    except Exception:
        seq.close()
        raise
    return seq


def _inputs(args) -> dict:
    """The files and folders a tracking command reads (rgbde/io/outputs.py: no output may be one of them)."""
    return {"--data": args.data, "--event-weights": args.event_weights, "--frame-weights": args.frame_weights,
            "--object": args.object}


def run_evaluate(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan
    from rgbde.track.evaluate import evaluate_sequences, failure_table, summarise
    from rgbde.track.protocol import Protocol

    if args.merge is not None:
        return _run_merge(args)
    if args.data is None:
        raise InputError("--data", "is needed (sequences to evaluate), or --merge with evaluation summaries")
    sequences = {}
    with OutputPlan(inputs=_inputs(args), overwrite=args.overwrite) as plan:
        paths = {}
        if args.out is not None:
            names = [] if args.no_video else [_name(p) for p in args.data]
            paths = {key: plan.file(path, "--out") for key, path in output_paths(args.out, names).items()}
        factories = {t: _factory(t, args) for t in args.trackers}
        try:
            for path in args.data:
                sequences[_name(path)] = _open(path, args)
            results = evaluate_sequences(sequences, factories, args.fps, protocol=Protocol.named(args.protocol))
            summary = summarise(results)
            summary["protocol"] = args.protocol
            summary["backend"] = args.backend
            if args.out is not None:
                _write_outputs(paths, summary, results, sequences, object_ref=args.object)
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


def _run_merge(args: argparse.Namespace) -> int:
    """``rgbde evaluate --merge``: one summary (and results.json, failures.png with --out) of several."""
    from rgbde.io.json_object import load_json_object
    from rgbde.io.outputs import OutputPlan
    from rgbde.track.evaluate import failure_table
    from rgbde.track.summary_merge import merge_summaries
    from rgbde.viz.plots import failures_plot

    if args.data is not None:
        raise InputError("--merge", "merges finished evaluations; give it without --data")
    summary = merge_summaries([load_json_object(p) for p in args.merge], [str(p) for p in args.merge])
    with OutputPlan(inputs={"--merge": args.merge}, overwrite=args.overwrite) as plan:
        if args.out is not None:
            paths = output_paths(args.out)
            results = plan.file(paths["results"], "--out")
            figure = plan.file(paths["failures"], "--out")
            results.write_text(json.dumps(summary, indent=2) + "\n")
            failures_plot(summary, figure)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        fps = list(summary["frames"])
        print(failure_table(summary))
        print("\nfailures per 1000 frames: " + "; ".join(
            f"{t} " + " / ".join(f"{v:.0f}" if v is not None else "-" for v in row.values())
            for t, row in summary["failures_per_1000"].items()) + f" (at {' / '.join(fps)} fps)")
        if args.out is not None:
            print(f"\nwrote {args.out}/results.json, failures.png")
    return 0


def _name(path: Path) -> str:
    return path.stem if path.suffix else path.name


def output_paths(out: Path, video_names=()) -> dict:
    """The files evaluation writes into ``out``: results.json, the two plots, an overlay video per name."""
    paths = {"results": out / "results.json", "failures": out / "failures.png",
             "error_vs_speed": out / "error_vs_speed.png"}
    paths.update({("video", name): out / f"{name}_overlay.mp4" for name in video_names})
    return paths


def _write_outputs(paths: dict, summary: dict, results, sequences: dict, *, object_ref: str | None = None) -> None:
    """Write the files of ``output_paths`` (there: their temporaries); the videos of the names it has."""
    from rgbde.assets import load_object
    from rgbde.viz.plots import error_vs_speed_plot, failures_plot

    paths["results"].write_text(json.dumps(summary, indent=2) + "\n")
    failures_plot(summary, paths["failures"])
    error_vs_speed_plot(results, paths["error_vs_speed"])
    videos = [r for r in results if ("video", r.name) in paths]
    if videos:
        from rgbde.viz.video import overlay_video

        mesh = load_object(object_ref).mesh
        for r in videos:
            fps = max(r.runs[next(iter(r.runs))])
            overlay_video(sequences[r.name], {t: r.runs[t][fps] for t in r.runs}, paths["video", r.name], mesh=mesh)


def run_track(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan

    from rgbde.live.record import is_recording

    if args.data is not None and is_recording(args.data):  # a folder `rgbde record` wrote: replayed live
        args.live, args.kinect, args.data = True, str(args.data), None
    args.protocol = args.protocol or ("continuous" if args.live else "paper")
    # The best tracker for the job: cascade-dual+icp offline (docs/tracking.md); within a frame's budget, cascade-live.
    args.tracker = args.tracker or ("cascade-live" if args.live or args.realtime else "cascade-dual+icp")
    if args.live:
        from rgbde.cli.cmd_track import run_live

        return run_live(args)
    if args.data is None:
        raise InputError("--data", "is needed (a sequence), or --live with --kinect and --events")

    with OutputPlan(inputs=_inputs(args), overwrite=args.overwrite) as plan:
        out = plan.file(args.out, "--out")
        video = None if args.video is None else plan.file(args.video, "--video")
        with _open(args.data, args) as seq:
            tracker = _factory(args.tracker, args)(seq)
            if args.realtime:
                if video is not None:
                    raise InputError("--video", "is not drawn with --realtime")
                summary = _track_realtime(args, seq, tracker, out)
            else:
                summary = _track(args, seq, tracker, out, video)
    if args.json:
        print(json.dumps(summary, indent=2))
    elif args.realtime:
        print(f"wrote {args.out}: replayed {summary['frames']} frames at {args.speed:g}x "
              f"({summary['source_fps']:.1f} fps): tracked {summary['tracked']}, dropped {summary['dropped']}; "
              f"latency p50 {summary['latency_p50_ms']:.1f} ms, p90 {summary['latency_p90_ms']:.1f} ms, "
              f"p99 {summary['latency_p99_ms']:.1f} ms; peak RSS {summary['peak_rss_mb']:.0f} MiB")
    else:
        print(f"wrote {args.out}: {summary['poses']} poses; mean error {summary['mean_trans_err_mm']:.1f} mm, "
              f"{summary['mean_rot_err_deg']:.1f} deg; median {summary['median_step_ms']:.1f} ms per frame "
              f"({args.tracker}, {args.backend})")
        if args.video is not None:
            print(f"wrote {args.video}")
    return 0


def _track(args, seq, tracker, out: Path, video: Path | None) -> dict:
    """Track ``seq`` without resets; poses to ``out``, the overlay to ``video``; returns the summary."""
    from rgbde.track.evaluate import track_sequence
    from rgbde.track.protocol import Protocol

    # No resets: thresholds that never trigger.
    never = Protocol(name="none", max_translation_m=np.inf, max_rotation_deg=np.inf,
                     event_window=Protocol.named(args.protocol).event_window)
    run = track_sequence(tracker, seq, protocol=never)
    with open(out, "wb") as f:
        np.save(f, run.T_est)
    if video is not None:
        from rgbde.assets import load_object
        from rgbde.viz.video import overlay_video

        overlay_video(seq, {args.tracker: run}, video, mesh=load_object(args.object).mesh)
    te_mm, step_ms = mm_from_m(run.trans_err_m[1:].mean()), float(np.median(run.step_ms[1:]))
    return {"poses": len(run.T_est), "mean_trans_err_mm": float(te_mm),
            "mean_rot_err_deg": float(run.rot_err_deg[1:].mean()), "median_step_ms": float(step_ms),
            "tracker": args.tracker, "backend": args.backend, "protocol": args.protocol}


def _track_realtime(args, seq, tracker, out: Path) -> dict:
    """Replay ``seq`` at its recorded rate through the streaming tracker; poses to ``out``; returns the summary."""
    from rgbde.geometry import rotation_error_deg, translation_error_m
    from rgbde.track.evaluate import source_fps
    from rgbde.track.stream import replay

    report = replay(tracker, seq, realtime=True, speed=args.speed, continuous=args.protocol == "continuous")
    # Poses of every frame: a dropped frame keeps the last pose produced before it.
    poses = np.zeros((seq.num_frames, 4, 4))
    last = 0
    for k in range(seq.num_frames):
        while last + 1 < len(report.frame_index) and report.frame_index[last + 1] <= k:
            last += 1
        poses[k] = report.poses[last]
    with open(out, "wb") as f:
        np.save(f, poses)
    summary = report.summary()
    summary.update({"tracker": args.tracker, "backend": args.backend, "speed": args.speed,
                    "source_fps": source_fps(seq), "protocol": args.protocol})
    if seq.T_rgb_obj is not None:
        gt = seq.T_rgb_obj[report.frame_index]
        summary["mean_trans_err_mm"] = float(mm_from_m(np.mean([translation_error_m(a, b)
                                                              for a, b in zip(report.poses, gt)])))
        summary["mean_rot_err_deg"] = float(np.mean([rotation_error_deg(a, b) for a, b in zip(report.poses, gt)]))
    return summary
