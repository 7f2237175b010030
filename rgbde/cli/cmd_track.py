"""``rgbde track --live``: the flags of live tracking and its run (``rgbde track`` itself: cmd_evaluate)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from rgbde.cli import arg_types
from rgbde.errors import InputError


def add_live_args(q) -> None:
    """The ``--live`` flags of ``rgbde track`` (docs/live.md)."""
    from rgbde.cli.cmd_record import EVENTS_HELP

    g = q.add_argument_group("live tracking (--live; docs/live.md)")
    g.add_argument("--live", action="store_true",
                   help="track from live sources (--kinect, --events) instead of --data; --protocol continuous "
                        "by default")
    g.add_argument("--kinect", metavar="device|FILE.mkv|SEQ.h5|REC/",
                   help="Kinect source: 'device' (the Azure Kinect through libk4a), FILE.mkv (replayed at its "
                        "recorded rate through the same capture interface; needs --rig), SEQ.h5, a sequence's frames "
                        "at their rate "
                        "(its ground truth can start the tracker), or REC/, a folder `rgbde record` wrote "
                        "(its MKV, rig and events replayed)")
    g.add_argument("--events", metavar="usb|tcp://HOST:PORT|FILE",
                   help=EVENTS_HELP + "; or an event file, replayed at its recorded rate")
    g.add_argument("--rig", type=Path, metavar="rig.json",
                   help="rig file (cameras, extrinsics, sync.offset_us); needed with a device or an MKV")
    g.add_argument("--init-pose", type=Path, metavar="POSE.npy",
                   help="the object's pose T_rgb_obj at the first frame: (4, 4) or (N, 4, 4) .npy (the first); "
                        "default: a sequence source's ground truth")
    g.add_argument("--poses-to", metavar="udp://HOST:PORT|tcp://HOST:PORT",
                   help="also send each pose as one JSON line to this local socket")
    g.add_argument("--view", action="store_true",
                   help="show an OpenCV window: overlay, frame rate, latency; r re-initialises, q quits")
    g.add_argument("--record", type=arg_types.output_folder, metavar="REC/", default=None,
                   help="record the sources meanwhile (as `rgbde record`)")
    g.add_argument("--seconds", type=arg_types.positive_float, default=None, help="stop after this many seconds")
    g.add_argument("--max-event-wait-ms", type=arg_types.positive_float, default=50.0,
                   help="how long a frame waits for the events up to its time before it is tracked (default 50)")


def _init_pose(path: Path) -> np.ndarray:
    from rgbde.errors import NUMPY_READ_ERRORS

    if not path.is_file():
        raise InputError("--init-pose", f"{path}: no such file")
    try:
        T = np.load(path, allow_pickle=False)
    except NUMPY_READ_ERRORS as exc:
        raise InputError(path, f"cannot be read as .npy ({exc})") from None
    if T.ndim == 3 and T.shape[1:] == (4, 4) and len(T):
        T = T[0]
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(path, f"must hold a finite (4, 4) or (N, 4, 4) pose, got shape {T.shape}")
    return T.astype(np.float64)


def run_live(args: argparse.Namespace) -> int:
    from rgbde.assets import load_object
    from rgbde.cli.tracker_options import tracker_from_args as _factory
    from rgbde.cli.cmd_record import load_rig_json
    from rgbde.io.outputs import OutputPlan
    from rgbde.live.record import LiveRecorder, check_rig_against
    from rgbde.live.sources import open_event_source, open_kinect
    from rgbde.live.track import SOCKET_SPEC, PoseSocket, live_clock, track_live
    from rgbde.viz.live_view import Viewer

    from rgbde.live.record import is_recording, recording_inputs

    if args.data is not None:
        raise InputError("--data", "is not read with --live (the sources are --kinect and --events)")
    if args.kinect is not None and is_recording(args.kinect):  # a recording folder, replayed live
        rec = recording_inputs(args.kinect)
        args.kinect, args.rig = str(rec["kinect"]), args.rig or rec["rig"]
        args.events = args.events or str(rec["events"])
    for flag, value in (("--kinect", args.kinect), ("--events", args.events)):
        if value is None:
            raise InputError(flag, "is needed with --live")
    if args.video is not None or args.realtime:
        raise InputError("--video" if args.video is not None else "--realtime", "is not used with --live")
    if args.poses_to is not None and not SOCKET_SPEC.match(args.poses_to):
        raise InputError("--poses-to", f"expected udp://HOST:PORT or tcp://HOST:PORT, got {args.poses_to!r}")
    rig_data = None if args.rig is None else load_rig_json(args.rig)
    T_init = None if args.init_pose is None else _init_pose(args.init_pose)
    inputs = {"--rig": args.rig, "--init-pose": args.init_pose, "--event-weights": args.event_weights,
              "--frame-weights": args.frame_weights, "--object": args.object,
              "--kinect": None if args.kinect == "device" else Path(args.kinect)}
    with OutputPlan(inputs=inputs, overwrite=args.overwrite) as plan:
        out = plan.file(args.out, "--out")
        rec_tmp = None if args.record is None else plan.folder(args.record, "--record")
        kinect = open_kinect(args.kinect) if args.kinect == "device" else open_kinect(args.kinect, speed=args.speed)
        try:
            if kinect.kind != "sequence" and rig_data is None:
                raise InputError("--rig", "is needed with a Kinect device or MKV (cameras, extrinsics, sync)")
            from rgbde.recordings.rig_file import parse_rig

            rig = None if rig_data is None else parse_rig(rig_data, source=str(args.rig))
            if kinect.kind == "sequence":
                cameras, registration, correction = kinect.seq, None, None
            else:
                from rgbde.recordings.registration import registration_for

                cameras = rig.resolve(getattr(kinect, "recording", None))
                registration = registration_for(cameras.depth_camera, cameras.rgb_camera, cameras.T_rgb_depth)
                correction = cameras.depth_correction
            tracker = _factory(args.tracker, args)(cameras)  # before connecting: the nets load in seconds
            events = open_event_source(args.events, speed=args.speed)
            if hasattr(events, "t_align_us") and kinect.kind == "kinect" and rig.sync.offset_us is not None:
                # two files replayed together: start the events at the first frame's event time
                first = next(kinect.recording.captures(("color", "depth"), decode=False))
                events.t_align_us = int(first.t_us) + rig.sync.offset_us
            if rig is not None:
                check_rig_against(args.rig, rig_data, kinect, events)
            if tuple(events.sensor_size) != tuple(cameras.event_camera.size):
                raise InputError("--events", f"{args.events} sends {events.sensor_size[0]}x{events.sensor_size[1]} "
                                             f"events, the event camera is {cameras.event_camera.width}x"
                                             f"{cameras.event_camera.height}")
            clock = live_clock(rig, kinect)
            recorder = None
            if rec_tmp is not None:
                from rgbde.recordings.rig_file import SyncSpec

                recorder = LiveRecorder(rec_tmp, kinect, events, clock, rig_data or {},
                                        rig.sync if rig is not None else SyncSpec())
            sinks = [] if args.poses_to is None else [PoseSocket(args.poses_to)]
            viewer = Viewer(cameras.rgb_camera, load_object(args.object).mesh) if args.view else None
            report = track_live(tracker, kinect, events, clock=clock, T_init=T_init, registration=registration,
                                depth_correction=correction, continuous=args.protocol == "continuous",
                                max_event_wait_s=args.max_event_wait_ms / 1e3, sinks=sinks, viewer=viewer,
                                recorder=recorder, seconds=args.seconds)
            for sink in sinks:
                sink.close()
            if recorder is not None:
                recorder.finish(report.stopped, report.stopped_on_error)
        finally:
            close = getattr(kinect, "close", None)
            if close is not None:
                close()
        if not report.poses:
            raise InputError("--kinect", f"no frame was tracked ({report.stopped})")
        with open(out, "wb") as f:
            np.save(f, np.stack(report.poses))
    summary = report.summary()
    summary.update({"tracker": args.tracker, "backend": args.backend, "protocol": args.protocol, "live": True,
                    "t_us": [int(t) for t in report.t_us], "clock_rule": clock.rule})
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {args.out}: {summary['tracked']} of {summary['frames']} frames tracked live, "
              f"{summary['dropped']} dropped; latency p50 {summary['latency_p50_ms'] or 0:.1f} ms, "
              f"p90 {summary['latency_p90_ms'] or 0:.1f} ms; stopped: {summary['stopped']}")
    if report.stopped_on_error:
        print(f"rgbde track: warning: a source stopped ({report.stopped})", file=sys.stderr)
    return 0
