"""``rgbde calibrate``: intrinsics, stereo, rig, depth correction, sync, factory comparison.

Every sub-command writes a JSON result (SI units), an OpenCV-readable YAML
where there are cameras, and a PNG report beside it. Errors in the input
(unreadable files, a wrong board size, too few usable views) are
``rgbde.errors.InputError`` naming the file or option.
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

import numpy as np

from rgbde.cli import arg_types


def mm_from_m(x):
    """Metres -> millimetres for printing (``rgbde.geometry``, imported when used)."""
    from rgbde.geometry import mm_from_m as convert

    return convert(x)


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate",
        help="calibrate cameras, the RGB-D-E rig, depth, sync; compare with the Kinect factory calibration",
        description="Calibration of the RGB-D-E rig (paper section 3). See docs/calibration.md.",
    )
    cal = p.add_subparsers(dest="calibrate_command", metavar="WHAT")
    cal.required = True

    q = cal.add_parser("intrinsics", help="one camera's intrinsics from board images",
                       description="Detect the board in every image (each image is reported: used, or rejected "
                                   "with the reason), fit the distortion model and report RMS, held-out RMS, "
                                   "per-view RMS and parameter standard deviations.")
    q.add_argument("--images", action="append", metavar="GLOB",
                   help="image files (a quoted glob; may be given several times)")
    q.add_argument("--events", type=Path, default=None, metavar="FILE",
                   help="an event recording instead of images (cameras without frames): with --pattern")
    q.add_argument("--pattern", choices=["blinking", "moving"], default=None,
                   help="with --events: a board blinking on a screen, or a board moved by hand (docs/calibration.md)")
    q.add_argument("--window-ms", type=arg_types.positive_float, default=15.0,
                   help="--pattern moving: the window of events per board image [ms] (default 15)")
    q.add_argument("--save-views", type=Path, default=None, metavar="DIR",
                   help="with --events: write each view's board image to DIR/viewNNN.png (e.g. for calibrate rig)")
    _board_args(q)
    _model_args(q)
    q.add_argument("--folds", type=arg_types.int_at_least(2), default=None,
                   help="cross-validation folds (default: leave-one-out up to 15 views, else 10)")
    _out_args(q, "intrinsics.json")
    q.set_defaults(func=run_intrinsics)

    q = cal.add_parser("stereo", help="two cameras: intrinsics and the second camera relative to the first",
                       description="Both cameras' intrinsics, then R and t (metres) of the second camera "
                                   "relative to the first (p2 = R p1 + t) by PnP and a joint bundle adjustment.")
    q.add_argument("--left", required=True, action="append", metavar="GLOB", help="first camera's images")
    q.add_argument("--right", required=True, action="append", metavar="GLOB", help="second camera's images")
    q.add_argument("--names", nargs=2, default=["left", "right"], metavar=("FIRST", "SECOND"), help="camera names")
    q.add_argument("--pair-by", choices=["number", "index"], default="number",
                   help="match views by the number in the file names (default) or by sorted position")
    q.add_argument("--fix-intrinsics", action="store_true",
                   help="keep each camera's intrinsics in the joint adjustment")
    _board_args(q)
    _model_args(q)
    _out_args(q, "stereo.json")
    q.set_defaults(func=run_stereo)

    q = cal.add_parser("rig", help="all cameras of a rig from a YAML config (see docs/calibration.md)",
                       description="Intrinsics of every camera, extrinsics relative to the reference camera "
                                   "(T_rgb_depth, T_event_depth, T_event_rgb) by PnP and bundle adjustment, "
                                   "residuals per camera, and the Fig. 3 check image when the config has one.")
    q.add_argument("config", type=Path, help="rig config (YAML or JSON)")
    q.add_argument("--out", type=arg_types.output_file, default=Path("rig.json"), help="output JSON (default rig.json)")
    q.add_argument("--report", type=arg_types.output_file, default=None, help="PNG report (default: OUT with .png)")
    q.add_argument("--yaml", type=arg_types.output_file, default=None, help="OpenCV YAML (default: OUT with .yaml)")
    arg_types.add_overwrite(q)
    q.set_defaults(func=run_rig)

    q = cal.add_parser("depth", help="depth correction from IR board views and their depth maps",
                       description="Board pose from each IR image (PnP with the depth camera's intrinsics), "
                                   "depth predicted at the corners vs measured, polynomial fit of the error "
                                   "against distance; mean absolute error before/after on held-out views.")
    q.add_argument("--ir", required=True, action="append", metavar="GLOB", help="IR images (8 or 16 bit)")
    q.add_argument("--depth", required=True, action="append", metavar="GLOB",
                   help="depth maps: 16-bit PNG in mm, or .npy in metres")
    q.add_argument("--camera", required=True, type=Path,
                   help="depth camera intrinsics (our JSON: intrinsics, stereo or rig)")
    q.add_argument("--camera-name", default=None, help="camera name inside a stereo/rig JSON (e.g. depth)")
    q.add_argument("--pair-by", choices=["number", "index"], default="number", help="match IR and depth files")
    q.add_argument("--degree", type=arg_types.int_at_least(0), default=2,
                   help="polynomial degree (default 2, as the paper)")
    q.add_argument("--heldout-every", type=arg_types.int_at_least(0), default=4,
                   help="hold out every N-th view for the test (0: none)")
    q.add_argument("--window", type=arg_types.int_at_least(0), default=0,
                   help="depth sampling: 0 bilinear, k: median of (2k+1)^2 pixels")
    _board_args(q)
    _out_args(q, "depth_correction.json", yaml=False)
    q.set_defaults(func=run_depth)

    q = cal.add_parser("sync", help="RGB-D / event frame offset: the paper's floor(t0 fps) and one from the data",
                       description="delta = floor(t0_rgbd * fps) pairs (RGBD_i, E_{i+delta}); with frames and "
                                   "events, delta is also estimated by correlating the event rate with the "
                                   "RGB-D frame-difference energy, and the agreement reported.")
    q.add_argument("--imu", action="store_true",
                   help="offset and drift of the clocks from the two IMUs: --kinect MKV and --events AEDAT4")
    q.add_argument("--kinect", type=Path, default=None, help="--imu: the Kinect recording (.mkv with its IMU track)")
    q.add_argument("--window-s", type=arg_types.positive_float, default=10.0,
                   help="--imu: window for the local offsets that give the drift [s] (default 10)")
    q.add_argument("--timestamps", type=Path, help="RGB-D frame timestamps [us] (.npy or text)")
    q.add_argument("--fps", type=arg_types.positive_float, default=30.0, help="RGB-D frame rate (default 30)")
    q.add_argument("--frames", default=None, help="RGB-D frames: .npy/.npz (N, H, W[, C]) or a quoted image glob")
    q.add_argument("--events", type=Path, default=None,
                   help="events .npz (x, y, t [us], p) or the paper's N x 4; with --imu the DAVIS .aedat4")
    q.add_argument("--window-starts", type=Path, default=None,
                   help="DAVIS trigger times [us] (.npy); default: k / fps from 0 on the DAVIS clock")
    q.add_argument("--max-offset", type=arg_types.int_at_least(0), default=None, help="largest offset to try (frames)")
    _out_args(q, "sync.json", yaml=False)
    q.set_defaults(func=run_sync)

    q = cal.add_parser("factory", help="the Azure Kinect factory calibration as our cameras; compare with ours",
                       description="Parse calibration.json (or the one attached to a Kinect .mkv) for a colour "
                                   "and depth mode; with --compare and held-out IR/RGB board images, the "
                                   "depth -> RGB reprojection error of factory vs our calibration (Fig. 2a).")
    q.add_argument("--factory", required=True, type=Path, help="calibration.json or a Kinect .mkv")
    q.add_argument("--color-mode", default="720p", help="720p, 1080p, 1440p, 1536p, 2160p, 3072p (default 720p)")
    q.add_argument("--depth-mode", default="nfov_unbinned",
                   help="nfov_unbinned, nfov_2x2binned, wfov_unbinned, wfov_2x2binned, passive_ir")
    q.add_argument("--compare", type=Path, default=None, help="our rig/stereo JSON to compare with")
    q.add_argument("--ir", action="append", metavar="GLOB", default=None, help="held-out IR images")
    q.add_argument("--rgb", action="append", metavar="GLOB", default=None, help="held-out RGB images")
    q.add_argument("--depth-name", default="depth", help="depth camera's name in --compare (default depth)")
    q.add_argument("--rgb-name", default="rgb", help="RGB camera's name in --compare (default rgb)")
    q.add_argument("--pair-by", choices=["number", "index"], default="number")
    _board_args(q, required=False)
    _out_args(q, "factory.json")
    q.set_defaults(func=run_factory)


# ------------------------------------------------------------------ options


def _board_args(q, required: bool = True) -> None:
    q.add_argument("--target", default="chessboard", metavar="{chessboard,circles,acircles}",
                   help="calibration target: chessboard (default; ChArUco with --marker), circles (symmetric "
                        "circle grid) or acircles (OpenCV's asymmetric circle grid); docs/calibration.md")
    q.add_argument("--board", required=required, metavar="COLSxROWS",
                   help="chessboard inner corners (OpenCV patternSize), e.g. 6x4 for 7x5 squares; "
                        "with --marker: ChArUco squares; circle grids: circles per row x rows (patternSize)")
    q.add_argument("--square", required=required, type=arg_types.positive_float, metavar="METRES",
                   help="square size [m], e.g. 0.03; circle grids: the centre spacing (acircles: between rows, "
                        "half the spacing within a row, as OpenCV's squareSize)")
    q.add_argument("--marker", type=arg_types.positive_float, default=None, metavar="METRES",
                   help="ChArUco marker size [m]")
    q.add_argument("--dictionary", default="DICT_4X4_50", help="ChArUco ArUco dictionary (default DICT_4X4_50)")
    q.add_argument("--refine", choices=["saddle", "cornersubpix"], default="saddle",
                   help="corner refinement: saddle-point fit after cornerSubPix (default) or cornerSubPix only")
    q.add_argument("--max-blur-px", type=arg_types.nonnegative_float, default=3.0,
                   help="reject views whose edges are blurred more than this Gaussian sigma [px] (default 3; 0: keep all)")
    q.add_argument("--min-views", type=arg_types.count, default=4, help="fewest usable views per camera (default 4)")


def _model_args(q) -> None:
    q.add_argument("--model", choices=["k1k2", "5", "rational", "auto"], default="auto",
                   help="distortion model; auto picks by held-out error and explains (default auto)")


def _out_args(q, default: str, yaml: bool = True) -> None:
    q.add_argument("--out", type=arg_types.output_file, default=Path(default), help=f"output JSON (default {default})")
    q.add_argument("--report", type=arg_types.output_file, default=None, help="PNG report (default: OUT with .png)")
    if yaml:
        q.add_argument("--yaml", type=arg_types.output_file, default=None, help="OpenCV YAML (default: OUT with .yaml)")
    arg_types.add_overwrite(q)


def _target(args):
    from rgbde.calib.targets import parse_board

    return parse_board(args.board, args.square, marker_m=args.marker, dictionary=args.dictionary, kind=args.target)


def _options(args):
    from rgbde.calib.targets import DetectOptions

    blur = None if not args.max_blur_px or args.max_blur_px <= 0 else args.max_blur_px
    return DetectOptions(refine=args.refine, max_blur_px=blur)


def _paths(args):
    out = Path(args.out)
    report = args.report or out.with_suffix(".png")
    yaml = getattr(args, "yaml", None) or out.with_suffix(".yaml")
    return out, report, yaml


@contextlib.contextmanager
def _outputs(args, inputs: dict, *, report: bool = True, yaml: bool = True, extra=()):
    """Check and lock OUT, its report and YAML (and ``extra`` (flag, path) pairs) before calibrating; yield their
    temporaries ``[out, report or None, yaml or None, *extra]``; commit all together and say so at the end."""
    from rgbde.io.outputs import OutputPlan

    out, report_path, yaml_path = _paths(args)
    finals = [("--out", out), ("--report", report_path if report else None), ("--yaml", yaml_path if yaml else None),
              *extra]
    with OutputPlan(inputs=inputs, overwrite=args.overwrite) as plan:
        yield [None if path is None else plan.file(path, flag) for flag, path in finals]
    print("wrote " + ", ".join(str(path) for _, path in finals if path is not None))


# ------------------------------------------------------------------ commands


def run_intrinsics(args: argparse.Namespace) -> int:
    from rgbde.errors import InputError

    if (args.images is None) == (args.events is None):
        raise InputError("--images/--events", "give board images (--images) or an event recording (--events)")
    if args.events is not None and args.pattern is None:
        raise InputError("--pattern", "--events needs --pattern blinking or --pattern moving")
    if args.events is None:
        with _outputs(args, {"--images": args.images}) as (out, report, yaml):
            return _intrinsics(args, out, report, yaml)
    extra = [("--save-views", args.save_views)] if args.save_views is not None else []
    with _outputs(args, {"--events": args.events}, extra=extra) as (out, report, yaml, *views):
        return _intrinsics_events(args, out, report, yaml, views[0] if views else None)


def _intrinsics_events(args, out: Path, report: Path | None, yaml: Path | None, views_dir: Path | None) -> int:
    from rgbde.calib.event_patterns import calibrate_intrinsics_events
    from rgbde.calib.io import save_json, write_opencv_yaml
    from rgbde.calib.report import intrinsics_report

    target = _target(args)
    if views_dir is not None:
        views_dir.mkdir(parents=True, exist_ok=True)
    kwargs = {"window_ms": args.window_ms} if args.pattern == "moving" else {}
    run, views = calibrate_intrinsics_events(args.events, args.pattern, target, model=args.model, folds=args.folds,
                                             options=_options(args), min_views=args.min_views, save_views=views_dir,
                                             **kwargs)
    print(f"{len(views)} {args.pattern} board views made from the events of {args.events}")
    _print_detections(run.detections, target)
    _print_intrinsics(run.result)
    d = run.to_dict()
    d.update(events=str(args.events), pattern=args.pattern, event_views=[v.to_dict() for v in views])
    save_json(out, d)
    r = run.result
    write_opencv_yaml(yaml, {"camera": r.camera}, prefix_names=False,
                      scalars={"rms_px": r.rms_px, "heldout_rms_px": r.heldout_rms_px})
    intrinsics_report(r, run.observations, report)
    return 0


def _intrinsics(args, out: Path, report: Path | None, yaml: Path | None) -> int:
    from rgbde.calib.io import save_json, write_opencv_yaml
    from rgbde.calib.pipeline import calibrate_intrinsics_files
    from rgbde.calib.report import intrinsics_report

    target = _target(args)
    run = calibrate_intrinsics_files(args.images, target, model=args.model, folds=args.folds,
                                     options=_options(args), min_views=args.min_views)
    _print_detections(run.detections, target)
    _print_intrinsics(run.result)
    save_json(out, run.to_dict())
    r = run.result
    write_opencv_yaml(yaml, {"camera": r.camera}, prefix_names=False,
                      scalars={"rms_px": r.rms_px, "heldout_rms_px": r.heldout_rms_px})
    intrinsics_report(r, run.observations, report)
    return 0


def run_stereo(args: argparse.Namespace) -> int:
    with _outputs(args, {"--left": args.left, "--right": args.right}) as (out, report, yaml):
        return _stereo(args, out, report, yaml)


def _stereo(args, out: Path, report: Path | None, yaml: Path | None) -> int:
    from rgbde.calib.io import save_json, write_opencv_yaml
    from rgbde.calib.pipeline import calibrate_rig_files, stereo_dict
    from rgbde.calib.report import rig_report

    first, second = args.names
    if first == second:
        from rgbde.errors import InputError

        raise InputError("--names", "the two cameras need different names")
    target = _target(args)
    run = calibrate_rig_files({first: args.left, second: args.right}, target, reference=first,
                              models={first: args.model, second: args.model}, pair_by=args.pair_by,
                              refine_intrinsics=not args.fix_intrinsics, options=_options(args),
                              min_views=args.min_views)
    for name in (first, second):
        print(f"--- {name}")
        _print_detections(run.intrinsics[name].detections, target)
        _print_intrinsics(run.intrinsics[name].result)
    d = stereo_dict(run, first, second)
    print(f"--- {second} relative to {first} (bundle adjustment over {len(run.rig.T_ref_board)} views)")
    print(f"t = ({', '.join(f'{mm_from_m(x):.3f}' for x in d['t'])}) mm, baseline {mm_from_m(d['baseline_m']):.3f} mm, "
          f"rotation {d['rotation_deg']:.3f} deg")
    print(f"RMS after adjustment: {first} {d['rms_px'][first]:.4f} px, {second} {d['rms_px'][second]:.4f} px; "
          f"PnP only: baseline {mm_from_m(np.linalg.norm(run.rig.T_cam_ref_pnp[second][:3, 3])):.3f} mm")
    _print_warnings(run.rig.warnings)
    save_json(out, d)
    T = run.rig.T(second, first)
    write_opencv_yaml(yaml, {n: run.rig.cameras[n] for n in (first, second)}, stereo=(T[:3, :3], T[:3, 3]),
                      scalars={"baseline_m": d["baseline_m"]})
    rig_report(run.rig, run.observations, report)
    return 0


def run_rig(args: argparse.Namespace) -> int:
    from rgbde.calib.rig_config import load_rig_config

    cfg = load_rig_config(args.config)
    inputs = {"config": args.config, "images": [c.images for c in cfg.cameras]}
    extra = []
    if cfg.check is not None:
        inputs.update({"check.rgb_image": cfg.check.rgb_image, "check.events": cfg.check.events})
        out = Path(args.out)
        extra = [("--out (its _check.png)", out.with_name(out.stem + "_check.png"))]
    with _outputs(args, inputs, extra=extra) as (out, report, yaml, *check):
        _rig(args, cfg, out, report, yaml, check[0] if check else None, extra[0][1] if extra else None)
    return 0


def _rig(args, cfg, out: Path, report: Path, yaml: Path, check_tmp: Path | None, check_path: Path | None) -> None:
    from rgbde.calib.io import save_json, write_opencv_yaml
    from rgbde.calib.pipeline import calibrate_rig_files
    from rgbde.calib.report import rig_report
    from rgbde.calib.targets import DetectOptions

    run = calibrate_rig_files({c.name: c.images for c in cfg.cameras}, cfg.target, reference=cfg.reference,
                              models={c.name: c.model for c in cfg.cameras}, pair_by=cfg.pair_by,
                              refine_intrinsics=cfg.refine_intrinsics, options=DetectOptions())
    for name, r in run.intrinsics.items():
        print(f"--- {name}")
        _print_detections(r.detections, cfg.target)
        _print_intrinsics(r.result, brief=True)
    print(f"--- extrinsics relative to {cfg.reference} (PnP, then bundle adjustment over {len(run.rig.T_ref_board)} views)")
    for name, s in run.rig.summary().items():
        if name == cfg.reference:
            print(f"{name:>8}: reference, RMS {s['rms_px']:.4f} px over {s['views']} views")
            continue
        t = run.rig.T(name, cfg.reference)[:3, 3]
        print(f"{name:>8}: t = ({', '.join(f'{mm_from_m(x):.2f}' for x in t)}) mm, baseline {mm_from_m(s['baseline_to_reference_m']):.2f} mm, "
              f"rotation {s['rotation_to_reference_deg']:.3f} deg, RMS {s['rms_px']:.4f} px over {s['views']} views "
              f"(PnP only differs by {s['pnp_only_vs_refined_mm']:.2f} mm, {s['pnp_only_vs_refined_deg']:.3f} deg)")
    _print_warnings(run.rig.warnings)
    d = run.to_dict()
    d["config"] = str(cfg.path)
    extr = {f"T_{n}_{cfg.reference}": run.rig.T_cam_ref[n] for n in run.rig.cameras if n != cfg.reference}
    for a, b in (("event", "rgb"),):
        if a in run.rig.cameras and b in run.rig.cameras:
            extr[f"T_{a}_{b}"] = run.rig.T(a, b)
    if cfg.check is not None:
        d["check_image"] = _check_image(cfg, run, check_tmp, check_path)
    save_json(out, d)
    write_opencv_yaml(yaml, dict(run.rig.cameras), extrinsics=extr)
    rig_report(run.rig, run.observations, report)


def _check_image(cfg, run, path: Path, final: Path) -> dict:
    """The Fig. 3 check: events projected onto the RGB frame through the calibration, drawn to ``path`` (the
    temporary of ``final``)."""
    from rgbde.calib.io import load_events_file
    from rgbde.calib.overlay import draw_events, fronto_parallel_plane, plane_from_pose, project_events_on_plane
    from rgbde.calib.pnp import board_pose
    from rgbde.calib.targets import detect, read_image
    from rgbde.errors import InputError
    from rgbde.viz.images import write_png

    ch = cfg.check
    image = read_image(ch.rgb_image)
    cam_rgb, cam_ev = run.rig.cameras[ch.rgb_camera], run.rig.cameras[ch.event_camera]
    det = detect(image, cfg.target, path=ch.rgb_image)
    if det.ok:
        plane = plane_from_pose(board_pose(cam_rgb, det.observation(cfg.target)))
        how = "board plane from the RGB frame"
    elif ch.distance_m is not None:
        plane = fronto_parallel_plane(ch.distance_m)
        how = f"plane at {ch.distance_m} m"
    else:
        raise InputError(ch.rgb_image, f"board not found ({det.reason}) and no check.distance_m given")
    ev = load_events_file(ch.events)
    uv = project_events_on_plane(ev["x"], ev["y"], cam_ev, cam_rgb, run.rig.T(ch.rgb_camera, ch.event_camera), plane)
    rgb = image[..., ::-1] if image.ndim == 3 else image  # file is BGR
    if rgb.dtype != np.uint8:
        from rgbde.calib.targets import to_gray8

        rgb = to_gray8(image)
    write_png(path, draw_events(rgb, uv, ev["p"]))
    print(f"check image: {len(ev)} events projected onto {Path(ch.rgb_image).name} ({how}) -> {final}")
    return {"path": str(final), "events": int(len(ev)), "plane": how}


def run_depth(args: argparse.Namespace) -> int:
    with _outputs(args, {"--ir": args.ir, "--depth": args.depth, "--camera": args.camera}, yaml=False) as (out, report, yaml):
        return _depth(args, out, report, yaml)


def _depth(args, out: Path, report: Path | None, yaml: Path | None) -> int:
    from rgbde.calib.depth_correction import calibrate_depth
    from rgbde.calib.io import load_camera, read_depth_map, save_json
    from rgbde.calib.pipeline import view_key
    from rgbde.calib.report import depth_report
    from rgbde.calib.targets import detect_files, expand_images, usable
    from rgbde.errors import InputError

    target = _target(args)
    camera = load_camera(args.camera, name=args.camera_name)
    ir_paths = expand_images(args.ir)
    depth_paths = expand_images(args.depth)
    depth_by_key = {view_key(p, pair_by=args.pair_by, index=i): p for i, p in enumerate(depth_paths)}
    detections = detect_files(ir_paths, target, options=_options(args))
    for det in detections:
        if det.image_size != camera.size:
            raise InputError(det.path, f"IR image is {det.image_size[0]}x{det.image_size[1]}, the camera in "
                                       f"{args.camera} is {camera.width}x{camera.height}")
    obs, maps = [], []
    good = {o.name: o for o in usable(detections, target, min_views=args.min_views, what="IR images")}
    for i, p in enumerate(ir_paths):
        if p not in good:
            continue
        k = view_key(p, pair_by=args.pair_by, index=i)
        if k not in depth_by_key:
            raise InputError(p, f"no depth map pairs with it (view {k}); depth files: {len(depth_paths)}")
        depth = read_depth_map(depth_by_key[k])
        if depth.shape != (camera.height, camera.width):
            raise InputError(depth_by_key[k], f"depth map is {depth.shape[1]}x{depth.shape[0]}, the camera in "
                                              f"{args.camera} is {camera.width}x{camera.height}")
        obs.append(good[p])
        maps.append(depth)
    _print_detections(detections, target)
    calib = calibrate_depth(maps, camera, obs, degree=args.degree, heldout_every=args.heldout_every, window=args.window)
    tr, te = calib.train_stats, calib.test_stats
    print(f"depth error polynomial (degree {calib.correction.degree}, fitted on {tr['n']} corners, "
          f"{calib.correction.z_range_m[0]:.2f}-{calib.correction.z_range_m[1]:.2f} m): "
          + ", ".join(f"{c:.4g}" for c in calib.correction.coeffs))
    print(f"fit views:      MAE {mm_from_m(tr['mae_before_m']):.2f} mm -> {mm_from_m(tr['mae_after_m']):.2f} mm")
    if te["n"]:
        print(f"held-out views: MAE {mm_from_m(te['mae_before_m']):.2f} mm -> {mm_from_m(te['mae_after_m']):.2f} mm ({te['n']} corners)")
    save_json(out, calib.to_dict())
    depth_report(calib, report)
    return 0


def run_sync(args: argparse.Namespace) -> int:
    from rgbde.errors import InputError

    if args.imu:
        if args.kinect is None or args.events is None:
            raise InputError("--imu", "needs --kinect REC.mkv and --events REC.aedat4 (their IMU streams)")
        with _outputs(args, {"--kinect": args.kinect, "--events": args.events}, yaml=False) as (out, report, _):
            return _sync_imu(args, out, report)
    if args.timestamps is None:
        raise InputError("--timestamps", "required (or --imu with --kinect and --events)")
    with _outputs(args, {"--timestamps": args.timestamps, "--frames": args.frames, "--events": args.events, "--window-starts": args.window_starts}, yaml=False) as (out, report, yaml):
        return _sync(args, out, report, yaml)


def _sync(args, out: Path, report: Path | None, yaml: Path | None) -> int:
    from rgbde.calib.io import load_events_file, load_timestamps_us, save_json
    from rgbde.calib.report import sync_report
    from rgbde.calib.sync import frame_difference_energy, synchronise, window_event_counts

    ts = load_timestamps_us(args.timestamps)
    frames = _load_frames(args.frames) if args.frames else None
    events = load_events_file(args.events) if args.events else None
    starts = None
    if args.window_starts:
        starts = load_timestamps_us(args.window_starts)
    res = synchronise(ts, args.fps, frames=frames, events_t_us=None if events is None else events["t"],
                      window_start_us=starts, max_offset=args.max_offset)
    print(f"paper: delta = floor(t0 * fps) = floor({ts[0]} us * {args.fps:g} fps) = {res.paper_delta}; "
          f"pairs (RGBD_i, E_(i+{res.paper_delta})), {len(res.pairs)} pairs")
    energy = counts = None
    if res.estimate is not None:
        e = res.estimate
        print(f"data: delta = {e.delta} (correlation {e.correlation:.3f} of event rate with frame differences; "
              f"runner-up {e.runner_up} by {e.margin:.3f}) -> {'agrees' if res.agree else 'DISAGREES'} with the paper's")
        energy = frame_difference_energy(frames)
        from rgbde.calib.sync import default_window_starts
        from rgbde.geometry.conventions import US_PER_S

        t_ev = events["t"]
        if starts is None:
            starts = default_window_starts(args.fps, int(int(t_ev.max()) * args.fps // US_PER_S) + 1)
        counts = window_event_counts(t_ev, starts)
    save_json(out, res.to_dict())
    sync_report(res, energy, counts, report)
    return 0


def _sync_imu(args, out: Path, report: Path | None) -> int:
    from rgbde.calib.imu_sync import synchronise_imus
    from rgbde.calib.io import save_json
    from rgbde.recordings.imu_aedat4 import read_aedat4_imu
    from rgbde.recordings.imu_kinect import read_kinect_imu

    res = synchronise_imus(read_kinect_imu(args.kinect), read_aedat4_imu(args.events), window_s=args.window_s)
    used = [w for w in res.windows if w.get("used")]
    drift = "not measured" if res.drift_std_ppm is None else f"{res.drift_ppm:.2f} +- {res.drift_std_ppm:.2f} ppm"
    print(f"IMU sync: t_davis = t_kinect + {res.offset_us:.1f} +- {res.offset_std_us:.1f} us + drift "
          f"(t_kinect - {res.ref_kinect_us} us); drift {drift}; {len(used)} of {len(res.windows)} windows of "
          f"{args.window_s:g} s used (global correlation {res.global_correlation:.4f})")
    _print_warnings(res.warnings)
    import json

    print(f"rig file: \"sync\": {json.dumps(res.rig_sync())} (rgbde convert and the live path apply offset and drift)")
    save_json(out, res.to_dict())
    if report is not None:
        _imu_sync_report(res, report)
    return 0


def _imu_sync_report(res, path: Path) -> None:
    from rgbde.calib.report import _figure, _save

    fig = _figure(7, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    used = [w for w in res.windows if w.get("used")]
    from rgbde.geometry.conventions import US_PER_S, s_from_us

    t_us = np.array([w["t_kinect_us"] for w in used], dtype=np.float64)
    y = np.array([w["offset_us"] for w in used])
    ax.errorbar(s_from_us(t_us), y - res.offset_us, yerr=[w["std_us"] for w in used], fmt="o", label="window offsets")
    tt_us = np.linspace(t_us.min(), t_us.max(), 2) if t_us.size else np.zeros(0)
    ax.plot(tt_us / US_PER_S, res.davis_time_us(tt_us) - tt_us - res.offset_us, label=f"fit: {res.drift_ppm:.2f} ppm")
    ax.set_xlabel("Kinect device time [s]")
    ax.set_ylabel(f"offset - {res.offset_us:.0f} [us]")
    ax.legend()
    _save(fig, path)


def _load_frames(spec: str) -> np.ndarray:
    from rgbde.calib.targets import expand_images, read_image, to_gray8
    from rgbde.errors import NUMPY_READ_ERRORS, InputError, exception_text

    p = Path(spec)
    if p.suffix.lower() in (".npy", ".npz") and p.is_file():
        try:
            raw = np.load(p, allow_pickle=False)
            if isinstance(raw, np.lib.npyio.NpzFile):
                raw = raw[raw.files[0]]
            a = np.asarray(raw)
        except (*NUMPY_READ_ERRORS, IndexError) as exc:  # IndexError: an .npz with no array
            raise InputError(p, f"cannot be read as frames ({exception_text(exc)})") from None
        if a.ndim == 4 and a.shape[-1] == 4:  # the paper's BGR + depth
            a = a[..., :3]
        return a
    paths = expand_images(spec)
    frames = [to_gray8(read_image(q)) for q in paths]
    if len({f.shape for f in frames}) > 1:
        raise InputError(spec, "frames have different sizes")
    return np.stack(frames)


def run_factory(args: argparse.Namespace) -> int:
    with _outputs(args, {"--factory": args.factory, "--compare": args.compare, "--ir": args.ir, "--rgb": args.rgb}, report=args.compare is not None) as (out, report, yaml):
        return _factory(args, out, report, yaml)


def _factory(args, out: Path, report: Path | None, yaml: Path | None) -> int:
    from rgbde.calib.extrinsics import transfer_rms_per_view
    from rgbde.calib.io import load_rig, save_json, write_opencv_yaml
    from rgbde.calib.kinect_factory import load_kinect_calibration
    from rgbde.calib.pipeline import view_key
    from rgbde.calib.report import factory_report
    from rgbde.calib.targets import detect_files, expand_images
    from rgbde.errors import InputError

    cal = load_kinect_calibration(args.factory)
    rgb, depth = cal.color_camera(args.color_mode), cal.depth_camera(args.depth_mode)
    d = cal.to_dict(args.color_mode, args.depth_mode)
    t = cal.T_rgb_depth[:3, 3]
    print(f"factory calibration of Kinect {cal.serial or '?'} ({args.factory})")
    print(f"  rgb   {args.color_mode}: {rgb.width}x{rgb.height} fx {rgb.fx:.2f} fy {rgb.fy:.2f} cx {rgb.cx:.2f} cy {rgb.cy:.2f}")
    print(f"  depth {args.depth_mode}: {depth.width}x{depth.height} fx {depth.fx:.2f} fy {depth.fy:.2f} cx {depth.cx:.2f} cy {depth.cy:.2f}")
    print(f"  T_rgb_depth: t = ({', '.join(f'{mm_from_m(x):.2f}' for x in t)}) mm, rotation {d['rotation_deg']:.2f} deg")
    if args.compare is not None:
        if not (args.ir and args.rgb and args.board and args.square):
            raise InputError("--compare", "needs --ir, --rgb, --board and --square (held-out board images)")
        target = _target(args)
        cams, T_cam_ref, ref = load_rig(args.compare)
        for n in (args.depth_name, args.rgb_name):
            if n not in cams:
                raise InputError(args.compare, f"has no camera {n!r}; it holds {sorted(cams)}")
        T_ours = T_cam_ref[args.rgb_name] @ np.linalg.inv(T_cam_ref[args.depth_name])
        obs = {}
        for name, globs, cam in (("depth", args.ir, depth), ("rgb", args.rgb, rgb)):
            paths = expand_images(globs)
            dets = detect_files(paths, target, options=_options(args))
            if dets and dets[0].image_size != cam.size:
                raise InputError(dets[0].path, f"image is {dets[0].image_size[0]}x{dets[0].image_size[1]}; the factory "
                                               f"{name} camera in this mode is {cam.width}x{cam.height} (--color-mode/--depth-mode)")
            obs[name] = {view_key(p, pair_by=args.pair_by, index=i): det.observation(target)
                         for i, (p, det) in enumerate(zip(paths, dets)) if det.ok}
        per_view = {
            "factory": transfer_rms_per_view(obs["depth"], obs["rgb"], depth, rgb, cal.T_rgb_depth),
            "ours": transfer_rms_per_view(obs["depth"], obs["rgb"], cams[args.depth_name], cams[args.rgb_name], T_ours),
        }
        d["comparison"] = {k: {"per_view_rms_px": {str(v): r for v, r in pv.items()},
                               "mean_rms_px": float(np.mean(list(pv.values())))} for k, pv in per_view.items()}
        print(f"depth -> RGB reprojection over {len(per_view['ours'])} held-out views: "
              f"factory {d['comparison']['factory']['mean_rms_px']:.3f} px, ours {d['comparison']['ours']['mean_rms_px']:.3f} px")
        factory_report(per_view, report)
    save_json(out, d)
    write_opencv_yaml(yaml, {"rgb": rgb, "depth": depth}, extrinsics={"T_rgb_depth": cal.T_rgb_depth})
    return 0


# ------------------------------------------------------------------ printing


def _print_detections(detections, target) -> None:
    n_ok = sum(d.ok for d in detections)
    print(f"{n_ok} of {len(detections)} images usable ({target.describe()})")
    for d in detections:
        if not d.ok:
            print(f"  rejected {d.describe()}")


def _print_intrinsics(r, *, brief: bool = False) -> None:
    c = r.camera
    print(f"model {r.model}: fx {c.fx:.3f} fy {c.fy:.3f} cx {c.cx:.3f} cy {c.cy:.3f} px; "
          f"dist [{', '.join(f'{x:.5g}' for x in c.opencv_distortion())}]")
    pv = r.per_view_rms_px
    how = "leave-one-out" if r.folds == len(pv) else f"{r.folds}-fold cross-validation"
    print(f"RMS {r.rms_px:.4f} px, held-out RMS {r.heldout_rms_px:.4f} px ({how} over {len(pv)} views), "
          f"per-view RMS {pv.min():.3f}-{pv.max():.3f} px")
    std = r.fit.std_devs
    print("std devs: " + ", ".join(f"{k} {v:.3g}" for k, v in std.items()))
    if not brief or r.model != "auto":
        print(r.selection)
    _print_warnings(r.warnings)


def _print_warnings(warnings) -> None:
    for w in warnings:
        print(f"warning: {w}")
