"""Command-line flags of the realism effects (``rgbde.synth.realism``), shared by the commands that simulate.

``--realism clean|real|EFFECT[,EFFECT...]`` picks the preset or the effects;
one flag per parameter (named after the ``RealismConfig`` field, units in the
name) overrides it. Values are checked by ``RealismConfig``, whose messages
name the flag.
"""

from __future__ import annotations

import argparse

from rgbde.errors import InputError
from rgbde.synth.realism import EFFECTS, RealismConfig, flag_name, realism_config

#: Fields switched by the effect names only (no flag of their own).
_SWITCHES = ("hand", "distractor", "parallax_holes")

_HELP = {
    "flicker_hz": "mains flicker frequency [Hz] (100 on 50 Hz grids, 120 on 60 Hz)",
    "flicker_depth": "flicker modulation depth (0.06 = 6 %%)",
    "light_change": "slow light change depth (0.2 = +-20 %%)",
    "readout_s": "colour rolling-shutter readout time [s] (0 = global shutter)",
    "depth_delay_s": "depth frame time after the colour frame's middle row [s]",
    "threshold_mismatch": "std of the per-pixel DAVIS threshold mismatch [log units]",
    "bandwidth_hz": "DAVIS photoreceptor cutoff at full white [Hz] (0 = unlimited)",
    "clock_offset_max_ms": "largest residual event/frame clock offset [ms] (drawn in [0, max])",
}


def _percent_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH in percent (e.g. 15,45), got {text!r}") from None
    return lo / 100.0, hi / 100.0


def add_realism_arguments(parser: argparse.ArgumentParser) -> None:
    """``--realism`` and one flag per tunable parameter, all defaulting to the preset's value."""
    g = parser.add_argument_group("realism (docs/tracking.md: what each effect models and why)")
    g.add_argument("--realism", default="clean", metavar="PRESET|EFFECTS",
                   help=f"clean (default: no effect), real (all), or a comma-separated list of "
                        f"{', '.join(EFFECTS)} (each with the real preset's values)")
    g.add_argument("--hand-occlusion", type=_percent_range, default=None, metavar="LOW,HIGH",
                   help="share of the object the hand hides at the first frame, in percent (default 15,45)")
    for name, field in RealismConfig.__dataclass_fields__.items():
        if name in _SWITCHES or name == "hand_occlusion":
            continue
        kind = int if field.type in ("int", int) else float
        g.add_argument(flag_name(name), dest=f"realism_{name}", type=kind, default=None, metavar="V",
                       help=_HELP.get(name, f"{name.replace('_', ' ')} (default: the preset's)"))


def realism_from_args(args: argparse.Namespace) -> RealismConfig:
    """The ``RealismConfig`` the flags ask for; an ``InputError`` naming the flag if one is out of range."""
    overrides = {name: getattr(args, f"realism_{name}", None) for name in RealismConfig.__dataclass_fields__}
    overrides["hand_occlusion"] = getattr(args, "hand_occlusion", None)
    try:
        return realism_config(args.realism, **overrides)
    except TypeError as exc:  # a wrong type reached the dataclass
        raise InputError("--realism", str(exc)) from None
