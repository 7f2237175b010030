"""argparse ``type=`` checks for numbers, so a bad value is refused by name before any work starts.

Each returns a converter that raises ``argparse.ArgumentTypeError``; argparse then
prints ``argument --fps: must be > 0, got '0'`` with the usage and exits with 2.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def _number(text: str, convert, what: str):
    try:
        value = convert(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def int_at_least(low: int):
    """Whole numbers >= ``low`` (seeds: 0; counts, threads: 1)."""

    def convert(text: str) -> int:
        value = _number(text, int, "a whole number")
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {text!r}")
        return value

    return convert


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, rates, speeds)."""
    value = _number(text, float, "a number")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def frame_rate(text: str) -> float:
    """A frame rate in (0, 1000] Hz (frame times are whole microseconds; no camera here runs faster)."""
    value = positive_float(text)
    if value > 1000:
        raise argparse.ArgumentTypeError(f"must be at most 1000 Hz, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0 (an exposure, a sway speed: 0 turns it off)."""
    value = _number(text, float, "a number")
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def fraction(text: str) -> float:
    """A number in [0, 1] (a share of the light)."""
    value = _number(text, float, "a number")
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text!r}")
    return value


def positive_int_list(text: str) -> list[int]:
    """Comma-separated whole numbers > 0, at least one (frame rates)."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(f"expected comma-separated whole numbers, got {text!r}")
    return [int_at_least(1)(p) for p in parts]


#: The common cases.
seed = int_at_least(0)
count = int_at_least(1)


def _check_parents(text: str, path: Path) -> Path:
    """``path``, unless an existing ancestor that is a file stands where a folder must be made."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{text}: {parent} exists and is not a folder")
            break
    return path


def output_file(text: str) -> Path:
    """A path to write a file to: not an existing folder, and no parent that is a file."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; expected a file path")
    return _check_parents(text, path)


def output_folder(text: str) -> Path:
    """A folder to write into (made if missing): not an existing file, and no parent that is a file."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a folder")
    return _check_parents(text, path)


def mp4_file(text: str) -> Path:
    """An ``output_file`` ending in .mp4 (OpenCV picks the container by the suffix)."""
    path = output_file(text)
    if path.suffix.lower() != ".mp4":
        raise argparse.ArgumentTypeError(f"{text}: a video path must end in .mp4")
    return path


def add_overwrite(parser, what: str = "the outputs") -> None:
    """The one ``--overwrite`` flag every writing command has (rgbde/io/outputs.py)."""
    parser.add_argument("--overwrite", action="store_true", help=f"replace {what} where present (otherwise an existing output is an error)")
