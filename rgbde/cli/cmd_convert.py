"""``rgbde convert``: a Kinect MKV + an event recording + a rig file -> a sequence; or event file -> event file."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rgbde.cli import arg_types


def register(sub) -> None:
    p = sub.add_parser(
        "convert",
        help="build a sequence from an Azure Kinect .mkv and an event file (or convert an event file)",
        description="With --kinect: read the Azure Kinect recording (colour, depth, factory calibration), "
        "register depth into the colour camera, pair the frames with the events in time (the rig file's "
        "sync section, or the paper's rule delta = floor(t0 * fps)) and write a sequence: an rgbde .h5 "
        "file (streamed) or, for any other OUT, a folder in the paper's layout. Without --kinect: convert "
        "the event file given by --events to the format of OUT (.h5 DSEC-style, .txt RPG text, .npz the "
        "paper's fevents). Formats: docs/recordings.md.",
    )
    p.add_argument("--kinect", type=Path, metavar="REC.mkv",
                   help="Azure Kinect recording (k4arecorder .mkv), or a folder `rgbde record` wrote (its "
                        "events and rig are then the defaults of --events and --rig)")
    p.add_argument("--events", type=Path, metavar="EVENTS",
                   help="event file: .aedat4 (DV), .h5 (DSEC-style), .txt (RPG 't x y p', seconds) or .npz")
    p.add_argument("--rig", type=Path, metavar="rig.json",
                   help="rig file: event camera, extrinsics, optional depth correction and sync (needed with --kinect)")
    p.add_argument("--sync", type=Path, metavar="sync.json",
                   help="clock sync replacing the rig file's: the output of `rgbde calibrate sync --imu` (offset "
                        "and drift), a rig file, or {offset_us, drift_ppm, ref_device_us}")
    p.add_argument("--poses", type=Path, metavar="POSES.npy",
                   help="ground truth, one per capture: (N, 4, 4) T_rgb_obj [m, OpenCV axes] or the paper's (N, 6)")
    p.add_argument("--out", type=Path, required=True, metavar="OUT",
                   help="sequence .h5 file or paper-layout folder; or, without --kinect, the event file to write")
    p.add_argument("--sensor-size", type=arg_types.count, nargs=2, metavar=("W", "H"),
                   help="event sensor size, for event files that do not store it")
    p.add_argument("--max-frames", type=arg_types.count, help="keep only the first N captures")
    p.add_argument("--no-aps", action="store_true", help="do not copy the APS frames of an AEDAT 4 file")
    arg_types.add_overwrite(p, "OUT")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.errors import InputError
    from rgbde.io.outputs import OutputPlan
    from rgbde.io.sequence import H5_SUFFIXES
    from rgbde.recordings.convert import convert_events, convert_recording

    quiet = args.json
    from rgbde.live.record import is_recording, recording_inputs

    if args.kinect is not None and is_recording(args.kinect):
        rec = recording_inputs(args.kinect)
        args.kinect, args.events, args.rig = rec["kinect"], args.events or rec["events"], args.rig or rec["rig"]
    if args.events is None:
        raise InputError("--events", "is needed (an event file), unless --kinect is a recording folder")
    if args.kinect is None and (args.rig is not None or args.poses is not None or args.sync is not None):
        raise InputError("--kinect", "--rig, --sync and --poses need --kinect (a sequence is built from a recording)")
    if args.kinect is not None and args.rig is None:
        raise InputError("--rig", "is needed with --kinect: it gives the event camera and T_event_rgb")
    inputs = {"--kinect": args.kinect, "--events": args.events, "--rig": args.rig, "--poses": args.poses,
              "--sync": args.sync}
    rig = args.rig
    if args.sync is not None:
        from rgbde.recordings.rig_file import load_rig_file, load_sync_file, with_sync

        rig = with_sync(load_rig_file(args.rig), load_sync_file(args.sync))
    to_folder = args.kinect is not None and args.out.suffix.lower() not in H5_SUFFIXES
    with OutputPlan(inputs=inputs, overwrite=args.overwrite) as plan:
        tmp = plan.folder(args.out) if to_folder else plan.file(args.out)
        if args.kinect is None:
            summary = convert_events(args.events, tmp, overwrite=True,
                                     sensor_size=None if args.sensor_size is None else tuple(args.sensor_size))
        else:
            summary = convert_recording(args.kinect, args.events, rig, tmp, poses=args.poses, overwrite=True,
                                        max_frames=args.max_frames, with_aps=not args.no_aps,
                                        log=None if quiet else (lambda line: print(plan.public(line))))
    summary = json.loads(plan.public(json.dumps(summary)))
    if quiet:
        print(json.dumps(summary, indent=2))
    elif args.kinect is None:
        print(f"wrote {summary['out']} ({summary['num_events']} events)")
    return 0
