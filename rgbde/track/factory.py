"""Build trackers by name for a sequence: ``icp``, ``frame``, ``event``, ``cascade``, ``cascade-dual``, ``cascade-live``,
and any learned one followed by ICP (``frame+icp``, ``cascade+icp``, ``cascade-dual+icp``).

The learned trackers load the shipped weights (``rgbde/weights/``) or the ones
given; each factory returns a fresh tracker for a sequence (its cameras and
extrinsics come from the sequence). ``NAME+icp`` is tracker ``NAME`` followed
by a checked ICP correction of its pose (``rgbde.track.refine``).
``cascade-live`` is the cascade as ``rgbde track --live`` runs it: the event
net's single view (no test-time averaging) and 2 RGB-D iterations, a third
only where the second still moved the pose by 3 mm or 2 deg (``LIVE_EARLY_EXIT``),
for a step inside a camera's frame budget (docs/live.md gives its speed and
its failures beside the cascade's). ``cascade-dual`` is the cascade whose
RGB-D net also refines the previous pose (and, where the events saw only part
of the interval, a constant-velocity guess), keeping the refined pose the
measured depth agrees with most (``rgbde.track.depth_check``; docs/tracking.md
gives its failures on the realistic and clean benchmarks).
"""

from __future__ import annotations

from rgbde.errors import InputError
from rgbde.track.backends import BACKENDS, DEFAULT_BACKEND
from rgbde.track.learned import EarlyExit
from rgbde.track.refine import ICP_SUFFIX

#: The learned trackers; ``icp`` is the classical peer, ``NAME+icp`` a learned one followed by ICP.
LEARNED = ("frame", "event", "cascade", "cascade-dual", "cascade-live")
TRACKERS = LEARNED + ("icp", "frame+icp", "cascade+icp", "cascade-dual+icp")

#: The live cascade's event-net view averaging and RGB-D iterations (the reference cascade: the file's mode, 3).
LIVE_EVENT_TEST_TIME = "none"
LIVE_RGBD_ITERATIONS = 3
#: ... of which the third runs only where the second still moved the pose by 3 mm or 2 deg (docs/live.md, "Speed").
LIVE_EARLY_EXIT = EarlyExit()


def tracker_factory(name: str, *, weights: dict | None = None, backend: str = DEFAULT_BACKEND,
                    threads: int | None = None, object_ref: str | None = None):
    """``factory(seq) -> tracker`` for tracker ``name``.

    ``object_ref``: the tracked object (``rgbde.assets.load_object``: an embedded
    name or a user's object folder; default: the duck). ICP aligns its mesh;
    the learned trackers render it and refuse weights trained for another.

    ``weights`` may map ``"event"``/``"frame"`` to safetensors files
    (default: the shipped ones); ``backend`` runs the networks (``onnx``, the
    fast path, or ``torch``, the reference; ``rgbde.track.backends``) with
    ``threads`` intra-op threads.
    """
    if backend not in BACKENDS:
        raise InputError("backend", f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    from rgbde.assets import load_object

    weights = weights or {}
    obj = load_object(object_ref)  # early: a bad ref fails before any sequence is read
    if name.endswith(ICP_SUFFIX) and name in TRACKERS:
        from rgbde.track.refine import IcpRefinedTracker

        make_learned = tracker_factory(name.removesuffix(ICP_SUFFIX), weights=weights, backend=backend,
                                       threads=threads, object_ref=obj.ref)

        def make_refined(seq):
            return IcpRefinedTracker(make_learned(seq), obj.mesh, obj.diameter_m, seq.rgb_camera)

        return make_refined
    if name == "icp":
        from rgbde.track.icp import IcpTracker

        def make_icp(seq):
            return IcpTracker(obj.mesh, obj.diameter_m, seq.rgb_camera)

        return make_icp
    if name in LEARNED:
        from rgbde.track.depth_check import DepthCheck
        from rgbde.track.learned import CascadeTracker, EventTracker, FrameTracker
        from rgbde.track.predictors import load_event_predictor, load_frame_predictor

        opts = {"backend": backend, "threads": threads, "object_ref": obj.ref}

        def make_learned(seq):
            if name == "frame":
                return FrameTracker(load_frame_predictor(weights.get("frame"), seq.rgb_camera, **opts),
                                    seq.rgb_camera)
            live = name == "cascade-live"
            ev = load_event_predictor(weights.get("event"), seq.event_camera, **opts,
                                      test_time=LIVE_EVENT_TEST_TIME if live else None)
            if name == "event":
                return EventTracker(ev, seq.rgb_camera, seq.T_event_rgb)
            fr = load_frame_predictor(weights.get("frame"), seq.rgb_camera, **opts)
            check = (DepthCheck(obj.mesh, obj.diameter_m, seq.rgb_camera, renderer=fr.ctx.renderer)
                     if name == "cascade-dual" else None)
            tracker = CascadeTracker(ev, fr, seq.rgb_camera, seq.T_event_rgb,
                                     iterations=LIVE_RGBD_ITERATIONS if live else 3,
                                     early_exit=LIVE_EARLY_EXIT if live else None, check=check)
            tracker.name = name
            return tracker

        return make_learned
    raise InputError("trackers", f"unknown tracker {name!r}; expected one of {', '.join(TRACKERS)}")
