"""``rgbde simulate``: rendered sequences with events and ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from rgbde.cli import arg_types


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate sequences (RGB-D frames, events, APS, ground-truth poses)",
                       description="Simulate data with known truth.")
    kinds = p.add_subparsers(dest="kind", metavar="KIND")
    kinds.required = True
    for kind, text in (
        ("sequence", "RGB-D frames at the frame rate, events and APS frames of the object moving "
                     "over a background photo, ground-truth poses; written to our HDF5 layout"),
        ("events", "the same scene, written with events and APS frames in our HDF5 layout "
                   "(RGB-D frames included, at a reduced scale by default)"),
    ):
        q = kinds.add_parser(kind, help=text, description=text)
        q.add_argument("--object", default="default", metavar="REF",
                       help="the object: an embedded name (default: the duck) or a folder with an object.json "
                            "(`rgbde object init MESH --diameter D`)")
        q.add_argument("--motion", default="medium", choices=["slow", "medium", "fast", "paper", "custom"],
                       help="named motion (paper: hand-held with bursts up to ~1 m/s and 360 deg/s); "
                            "custom: smooth, with --max-speed and --max-angular-speed")
        q.add_argument("--trajectory", default="random",
                       help="'random' (the --motion, seeded) or an .npz with t_us (K,) and T_rgb_obj (K, 4, 4)")
        q.add_argument("--seconds", type=arg_types.positive_float, default=1.0, help="duration [s]")
        q.add_argument("--seed", type=arg_types.seed, default=0, help="random seed (same seed, same bytes of data)")
        q.add_argument("--fps", type=arg_types.frame_rate, default=30.0, help="RGB-D and APS frame rate [Hz]")
        q.add_argument("--max-speed", type=arg_types.positive_float, default=0.3,
                       help="peak object speed of a random trajectory [m/s]")
        q.add_argument("--max-angular-speed", type=arg_types.positive_float, default=90.0,
                       help="peak angular speed of a random trajectory [deg/s]")
        q.add_argument("--contrast", type=arg_types.positive_float, default=0.18,
                       help="contrast threshold [log intensity]")
        q.add_argument("--no-noise", action="store_true", help="leave out the DAVIS white noise")
        q.add_argument("--rgb-scale", type=arg_types.positive_float, default=1.0 if kind == "sequence" else 0.25,
                       help="scale of the 1280x720 colour camera (0.5 = 640x360)")
        q.add_argument("--exposure", type=arg_types.nonnegative_float, default=0.008 if kind == "sequence" else 0.0,
                       help="RGB exposure for motion blur [s] (0 = none)")
        q.add_argument("--ideal-depth", action="store_true",
                       help="perfect depth instead of the Kinect-like model (bias, noise, holes, mm steps)")
        q.add_argument("--uncalibrated-depth", action="store_true",
                       help="keep the Kinect-like model's depth bias (by default it is removed by the "
                            "correction a depth calibration of the sensor finds, as for a calibrated rig)")
        q.add_argument("--background-sway", type=arg_types.nonnegative_float, default=0.0, metavar="PX_PER_S",
                       help="sway the background horizontally (sinusoid, 2 s period) with this peak speed in "
                            "event-camera pixels per second: clutter that fires events (default 0: static)")
        q.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
        q.add_argument("--no-progress", action="store_true", help="no progress bar (batch jobs, logs)")
        q.add_argument("--out", type=Path, required=True,
                       help="output: a .h5 file (our layout) or a folder (the paper's layout)")
        q.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.synth.sequence import SequenceConfig, simulate_sequence
    from rgbde.synth.trajectory import load_trajectory

    config = SequenceConfig(
        seconds=args.seconds, seed=args.seed, fps=args.fps, motion=args.motion, max_speed_m_s=args.max_speed,
        max_angular_speed_deg_s=args.max_angular_speed, contrast_threshold=args.contrast,
        noise=not args.no_noise, rgb_scale=args.rgb_scale, exposure_s=args.exposure,
        kinect_depth=not args.ideal_depth, depth_calibrated=not args.uncalibrated_depth,
        background_sway_px_s=args.background_sway,
    )
    trajectory = None if args.trajectory == "random" else load_trajectory(args.trajectory)
    out = Path(args.out)
    if out.suffix.lower() in (".h5", ".hdf5"):
        path = simulate_sequence(out, config, trajectory=trajectory, overwrite=args.overwrite,
                                 progress=not args.no_progress, object_ref=args.object)
    else:
        path = _simulate_paper_layout(out, config, trajectory, args.overwrite, progress=not args.no_progress,
                                      object_ref=args.object)
    print(f"wrote {path}")
    return 0


def _simulate_paper_layout(out: Path, config, trajectory, overwrite: bool, *, progress: bool = True,
                           object_ref: str | None = None) -> Path:
    """Simulate into a temporary .h5 beside OUT, then write the paper's folder layout."""
    import os

    from rgbde.errors import InputError
    from rgbde.io import load_sequence, save_sequence
    from rgbde.synth.sequence import simulate_sequence

    if out.exists() and any(out.iterdir()) and not overwrite:
        raise InputError(out, "exists and is not empty; pass --overwrite to replace it")
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}.h5")
    try:
        simulate_sequence(tmp, config, trajectory=trajectory, overwrite=True, progress=progress,
                          object_ref=object_ref)
        with load_sequence(tmp) as seq:
            save_sequence(seq, out, layout="paper", overwrite=overwrite)
    finally:
        tmp.unlink(missing_ok=True)
    return out
