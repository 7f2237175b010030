"""The trackers the weight and backend flags ask for, shared by ``rgbde evaluate``, ``track`` and ``track --live``."""

from __future__ import annotations


def weights_from_args(args) -> dict:
    """``{"event": path, "frame": path}`` of the ``--event-weights`` / ``--frame-weights`` given (shipped otherwise)."""
    return {k: v for k, v in (("event", args.event_weights), ("frame", args.frame_weights)) if v is not None}


def tracker_from_args(name: str, args):
    """``rgbde.track.factory.tracker_factory`` for tracker ``name`` with the command's flags."""
    from rgbde.track.factory import tracker_factory

    return tracker_factory(name, weights=weights_from_args(args), backend=args.backend, threads=args.threads,
                           object_ref=args.object)
