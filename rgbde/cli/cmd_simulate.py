"""``rgbde simulate``: rendered sequences with events and ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from rgbde.cli import arg_types
from rgbde.cli.realism_args import add_realism_arguments, realism_from_args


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
        add_realism_arguments(q)
        arg_types.add_overwrite(q, "OUT")
        q.add_argument("--no-progress", action="store_true", help="no progress bar (batch jobs, logs)")
        q.add_argument("--out", type=Path, required=True,
                       help="output: a .h5 file (our layout) or a folder (the paper's layout)")
        q.set_defaults(func=run)

    q = kinds.add_parser("calibration", help="a calibration recording with known truth: a board blinking on a "
                                             "screen or moved by hand, events (aedat4), frames, both IMUs",
                         description="A board shown to the RGB-D-E rig at known poses: events.aedat4 (events, APS "
                                     "frames, DAVIS IMU), kinect.mkv (colour frames, Kinect IMU), rgb/ ir/ aps/ "
                                     "images per view and truth.json (docs/calibration.md).")
    q.add_argument("--pattern", choices=["blinking", "moving"], default="blinking", help="default blinking")
    q.add_argument("--views", type=arg_types.count, default=20, help="board poses (default 20)")
    q.add_argument("--seed", type=arg_types.seed, default=0, help="random seed")
    q.add_argument("--target", default="chessboard", metavar="{chessboard,circles,acircles}",
                   help="what the board shows: a chessboard (default), a symmetric or an asymmetric circle grid")
    q.add_argument("--board", default=None, metavar="COLSxROWS",
                   help="chessboard inner corners, circle grids: circles per row x rows (default 6x4; acircles 4x7)")
    q.add_argument("--square", type=arg_types.positive_float, default=0.03,
                   help="square size, circle grids: centre spacing [m] (default 0.03)")
    q.add_argument("--imu-seconds", type=arg_types.nonnegative_float, default=60.0,
                   help="the rig waved by hand after the views, for the IMU sync [s] (default 60)")
    q.add_argument("--offset-us", type=int, default=1_234_567,
                   help="DAVIS clock - Kinect device clock at Kinect time 0 [us]")
    q.add_argument("--drift-ppm", type=float, default=40.0, help="DAVIS clock drift against the Kinect's [ppm]")
    q.add_argument("--rgb-scale", type=arg_types.positive_float, default=0.5,
                   help="scale of the 1280x720 colour camera (default 0.5)")
    q.add_argument("--no-noise", action="store_true", help="leave out the DAVIS white noise")
    arg_types.add_overwrite(q, "OUT")
    q.add_argument("--out", type=Path, required=True, help="output folder")
    q.set_defaults(func=run_calibration)


def run_calibration(args: argparse.Namespace) -> int:
    from rgbde.calib.targets import parse_board
    from rgbde.errors import InputError
    from rgbde.io.outputs import OutputPlan
    from rgbde.synth.calibration_recording import CalibrationRecordingConfig, simulate_calibration

    default = "4x7" if args.target == "acircles" else "6x4"
    board = parse_board(args.board or default, args.square, kind=args.target)
    if not hasattr(board, "cols"):
        raise InputError("--board", "simulate calibration draws chessboards (COLSxROWS inner corners) and circle grids")
    config = CalibrationRecordingConfig(pattern=args.pattern, target=args.target, views=args.views, seed=args.seed, cols=board.cols,
                                        rows=board.rows, square_m=board.square_m, imu_seconds=args.imu_seconds,
                                        offset_us=args.offset_us, drift_ppm=args.drift_ppm, rgb_scale=args.rgb_scale,
                                        noise=not args.no_noise)
    with OutputPlan(inputs={}, overwrite=args.overwrite) as plan:
        simulate_calibration(plan.folder(Path(args.out)), config)
    print(f"wrote {args.out}")
    return 0


def run(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan, check_fits
    from rgbde.synth.sequence import SequenceConfig, simulate_sequence
    from rgbde.synth.trajectory import load_trajectory

    config = SequenceConfig(
        seconds=args.seconds, seed=args.seed, fps=args.fps, motion=args.motion, max_speed_m_s=args.max_speed,
        max_angular_speed_deg_s=args.max_angular_speed, contrast_threshold=args.contrast,
        noise=not args.no_noise, rgb_scale=args.rgb_scale, exposure_s=args.exposure,
        kinect_depth=not args.ideal_depth, depth_calibrated=not args.uncalibrated_depth,
        background_sway_px_s=args.background_sway, realism=realism_from_args(args),
    )
    out = Path(args.out)
    h5 = out.suffix.lower() in (".h5", ".hdf5")
    check_fits(out, **sequence_size_estimate(config, in_memory_frames=not h5), flag="--seconds",
               what=f"a {config.seconds:g} s sequence at {config.fps:g} fps")
    inputs = {"--trajectory": None if args.trajectory == "random" else args.trajectory, "--object": args.object}
    with OutputPlan(inputs=inputs, overwrite=args.overwrite) as plan:
        tmp = plan.file(out) if h5 else plan.folder(out)
        trajectory = None if args.trajectory == "random" else load_trajectory(args.trajectory)
        if h5:
            simulate_sequence(tmp, config, trajectory=trajectory, overwrite=True, progress=not args.no_progress,
                              object_ref=args.object)
        else:
            _simulate_paper_layout(tmp, config, trajectory, progress=not args.no_progress, object_ref=args.object)
    print(f"wrote {out}")
    return 0


def sequence_size_estimate(config, *, in_memory_frames: bool) -> dict:
    """Lower bounds of what simulating ``config`` takes: ``{"disk_bytes", "memory_bytes"}``.

    Disk: the frames (RGB, float32 depth, APS) at a twentieth of their raw size
    (rendered frames compress about threefold; the bound only refuses the
    impossible). Memory: the per-frame times and poses, and every frame when the
    paper's layout is written (it holds them all).
    """
    from rgbde.rig import default_event_camera, default_rgb_camera

    rgb, ev = default_rgb_camera().scaled(config.rgb_scale), default_event_camera()
    frames = int(config.seconds * config.fps) + 1
    raw = rgb.width * rgb.height * (3 + 4) + ev.width * ev.height
    return {"disk_bytes": frames * raw // 20,
            "memory_bytes": frames * (8 + 8 + 128) + (frames * raw if in_memory_frames else 0)}


def _simulate_paper_layout(out: Path, config, trajectory, *, progress: bool = True,
                           object_ref: str | None = None) -> Path:
    """Simulate into a temporary .h5 beside OUT, then write the paper's folder layout into OUT."""
    import os

    from rgbde.io import load_sequence, save_sequence
    from rgbde.synth.sequence import simulate_sequence

    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}.h5")
    try:
        simulate_sequence(tmp, config, trajectory=trajectory, overwrite=True, progress=progress,
                          object_ref=object_ref)
        with load_sequence(tmp) as seq:
            save_sequence(seq, out, layout="paper", overwrite=True)
    finally:
        tmp.unlink(missing_ok=True)
    return out
