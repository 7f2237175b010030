"""``rgbde`` entry point: one sub-command per module, each with ``--help``."""

from __future__ import annotations

import argparse
import sys

from rgbde.errors import RgbdeError

# Sub-command modules; each has ``register(subparsers)`` and sets ``func``.
COMMANDS = ("object", "render", "calibrate", "simulate", "convert", "record", "inspect", "dataset", "train", "validate",
            "export", "evaluate", "bench", "demo")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rgbde",
        description="RGB-D-E: RGB-D + event camera rig, event simulation and fast 6-DoF object tracking.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    import importlib

    for name in COMMANDS:
        module = importlib.import_module(f"rgbde.cli.cmd_{name}")
        module.register(sub)  # a module may add more than one command (evaluate adds track)
    return parser


def _exit_on_sigterm() -> None:
    """Turn SIGTERM (a scheduler's or ``kill``'s stop) into ``SystemExit`` so that ``finally`` blocks
    and context managers run: atomic writers then delete their temporary files instead of leaving them.

    Python drops an exception raised where it cannot propagate (a ``__del__``, a
    weakref callback: "Exception ignored in ..."); a signal handled there would
    be lost and the command would run on. ``sys.unraisablehook`` catches that
    case and delivers the signal again a moment later, outside that code.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
        return
    signal.signal(signal.SIGTERM, _raise_exit)
    previous_hook = sys.unraisablehook

    def redeliver_dropped_exit(unraisable):
        if getattr(unraisable.exc_value, "rgbde_signal", None) is None:
            previous_hook(unraisable)
            return
        import os

        threading.Timer(0.01, os.kill, (os.getpid(), unraisable.exc_value.rgbde_signal)).start()

    sys.unraisablehook = redeliver_dropped_exit


def _raise_exit(signum, frame):
    exc = SystemExit(128 + signum)
    exc.rgbde_signal = signum  # marks it as ours for the unraisable hook
    raise exc


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _exit_on_sigterm()
    try:
        return int(args.func(args) or 0)
    except RgbdeError as exc:
        print(f"rgbde {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # permission, no space, a file where a folder must be: one line naming the path
        from rgbde.io.outputs import os_error

        print(f"rgbde {args.command}: error: {os_error(None, exc, 'cannot be read or written')}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
