"""``rgbde record``: the Kinect and the event camera into one recording folder (docs/live.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rgbde.cli import arg_types

KINECT_HELP = ("Kinect source: 'device' (the Azure Kinect through the SDK's libk4a, which pyk4a-bundle ships), "
               "or FILE.mkv (a Kinect recording replayed at its recorded rate, the same capture interface)")
EVENTS_HELP = ("event source: 'usb' (the first iniVation camera, dv-processing), 'usb:SERIAL', or tcp://HOST:PORT "
               "(a DV software TCP stream, e.g. DV's network output or `python -m rgbde.live.serve`)")


def register(sub) -> None:
    p = sub.add_parser(
        "record", help="record the Kinect and the event camera into REC/ (MKV, AEDAT 4, clock mapping)",
        description="Record both cameras into the folder OUT: kinect.mkv (a file source: the captures it "
        "delivered, remuxed; a device: libk4arecord), events.aedat4 (dv-processing), clock.json (both device "
        "clocks fitted online against the host clock: offset and drift; the frame -> event-clock offset) and "
        "rig.json (the rig given, with that offset as sync.offset_us unless it has one calibrated). Stops at "
        "--seconds, on Ctrl-C, or when a source ends or disappears; what was recorded until then is kept, "
        "readable, with a message. `rgbde convert --kinect REC/ --out seq.h5` reads the folder.")
    p.add_argument("--rig", type=Path, required=True, metavar="rig.json",
                   help="rig file (docs/recordings.md); optional \"serials\": {\"kinect\": ..., \"event\": ...} "
                        "are checked against the cameras")
    p.add_argument("--out", type=arg_types.output_folder, required=True, metavar="REC/", help="recording folder")
    p.add_argument("--kinect", required=True, metavar="device|FILE.mkv", help=KINECT_HELP)
    p.add_argument("--events", required=True, metavar="usb|tcp://HOST:PORT", help=EVENTS_HELP)
    p.add_argument("--seconds", type=arg_types.positive_float, default=None,
                   help="stop after this many seconds (default: until Ctrl-C or a source ends)")
    p.add_argument("--speed", type=arg_types.positive_float, default=1.0,
                   help="playback speed of a FILE.mkv source (default 1: its recorded rate)")
    arg_types.add_overwrite(p, "OUT")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def load_rig_json(path: Path) -> dict:
    from rgbde.errors import InputError

    if not path.is_file():
        raise InputError("--rig", f"{path}: no such file")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(path, "must hold a JSON object (a rig file)")
    return data


def run(args: argparse.Namespace) -> int:
    from rgbde.errors import InputError
    from rgbde.io.outputs import OutputPlan
    from rgbde.live.record import record
    from rgbde.live.sources import open_event_source, open_kinect

    rig_data = load_rig_json(args.rig)
    kinect_path = None if args.kinect == "device" else Path(args.kinect)
    if kinect_path is not None and kinect_path.suffix.lower() != ".mkv":
        raise InputError("--kinect", f"{args.kinect}: expected 'device' or a Kinect .mkv")
    with OutputPlan(inputs={"--rig": args.rig, "--kinect": kinect_path}, overwrite=args.overwrite) as plan:
        tmp = plan.folder(args.out)
        kinect = open_kinect(args.kinect, speed=args.speed)
        events = open_event_source(args.events)
        summary = record(kinect, events, args.rig, rig_data, tmp, seconds=args.seconds,
                         log=lambda line: print(f"rgbde record: {line}", file=sys.stderr, flush=True))
        summary["out"] = str(args.out)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {args.out}: {summary['num_frames']} frames, {summary['num_events']} events; stopped: "
              f"{summary['stopped']}; event time = Kinect device time + {summary['frame_to_event_offset_us']} us "
              f"({summary['clock_rule']})")
    if summary["stopped_on_error"]:
        print(f"rgbde record: warning: a source stopped ({summary['stopped']}); the recording is complete up to "
              "that moment", file=sys.stderr)
    return 0
