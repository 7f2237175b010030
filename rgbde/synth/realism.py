"""What makes a simulated sequence look like a real hand-held recording: the effects and their presets.

Each effect is off in ``CLEAN`` (today's sequences, byte for byte) and on in
``REAL`` with the defaults docs/tracking.md justifies. ``realism_config``
builds a config from a preset name or a comma-separated list of effect names
(each turned on with ``REAL``'s parameters), then explicit overrides.

Effects (``EFFECTS``):

- ``hand``: a 3D hand grasping the object (``rgbde.synth.hand``), hiding
  ``hand_occlusion`` (a range of fractions) of its silhouette at the first frame;
- ``lighting``: mains flicker (``flicker_hz``, ``flicker_depth``) and slow
  changes (``light_change``, ``light_period_s``) (``rgbde.synth.lighting``);
- ``distractor``: a person passing behind the object (``rgbde.synth.distractor``);
- ``rolling_shutter``: colour rows read over ``readout_s``; depth at
  ``depth_delay_s`` after the middle row (``rgbde.synth.rolling_shutter``);
- ``depth_artifacts``: parallax holes, flying pixels, dark and grazing
  dropouts (``rgbde.synth.depth_artifacts``);
- ``davis``: per-pixel threshold mismatch, hot pixels, refractory period, the
  photoreceptor's bandwidth in dim light (``rgbde.events.bandwidth``);
- ``rig_error``: the written rig and cameras off by a calibration residual,
  the event clock off by up to ``clock_offset_max_ms`` (``rgbde.synth.rig_error``).

Units: seconds, hertz, metres, degrees, pixels; fractions in [0, 1].
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from rgbde.errors import InputError

EFFECTS = ("hand", "lighting", "distractor", "rolling_shutter", "depth_artifacts", "davis", "rig_error")
PRESETS = ("clean", "real")


@dataclass(frozen=True)
class RealismConfig:
    """Every effect's switch and parameters (see the module docstring); the defaults are ``CLEAN``."""

    hand: bool = False
    hand_occlusion: tuple[float, float] = (0.15, 0.45)
    flicker_hz: float = 100.0
    flicker_depth: float = 0.0
    light_change: float = 0.0
    light_period_s: float = 4.0
    distractor: bool = False
    distractor_speed_m_s: float = 1.3
    readout_s: float = 0.0
    rs_bands: int = 12
    depth_delay_s: float = 0.0
    parallax_holes: bool = False
    flying_pixels: float = 0.0
    dark_level: float = 0.0
    grazing_deg: float = 90.0
    threshold_mismatch: float = 0.0
    hot_pixels: int = 0
    hot_pixel_rate_hz: float = 20.0
    refractory_us: int = 0
    bandwidth_hz: float = 0.0
    calib_translation_m: float = 0.0
    calib_rotation_deg: float = 0.0
    calib_focal_fraction: float = 0.0
    calib_principal_px: float = 0.0
    clock_offset_max_ms: float = 0.0

    def __post_init__(self):
        lo, hi = (float(v) for v in self.hand_occlusion)
        if not 0.0 <= lo <= hi <= 1.0:
            raise InputError("--hand-occlusion", f"needs 0 <= low <= high <= 100 %, got {lo * 100:g}-{hi * 100:g} %")
        object.__setattr__(self, "hand_occlusion", (lo, hi))
        checks = {
            "flicker_hz": (0.0, 10_000.0), "flicker_depth": (0.0, 0.99), "light_change": (0.0, 0.9),
            "light_period_s": (0.01, 1e4), "distractor_speed_m_s": (0.0, 20.0), "readout_s": (0.0, 0.2),
            "depth_delay_s": (-0.1, 0.1), "flying_pixels": (0.0, 1.0), "dark_level": (0.0, 1.0),
            "grazing_deg": (1.0, 90.0), "threshold_mismatch": (0.0, 0.2), "hot_pixel_rate_hz": (0.0, 1e5),
            "bandwidth_hz": (0.0, 1e6), "calib_translation_m": (0.0, 0.1), "calib_rotation_deg": (0.0, 10.0),
            "calib_focal_fraction": (0.0, 0.2), "calib_principal_px": (0.0, 50.0), "clock_offset_max_ms": (0.0, 1000.0),
        }
        for name, (a, b) in checks.items():
            value = float(getattr(self, name))
            if not (math.isfinite(value) and a <= value <= b):
                raise InputError(flag_name(name), f"must lie in [{a:g}, {b:g}], got {value:g}")
        for name, a, b in (("rs_bands", 1, 720), ("hot_pixels", 0, 10_000), ("refractory_us", 0, 1_000_000)):
            value = getattr(self, name)
            if int(value) != value or not a <= int(value) <= b:
                raise InputError(flag_name(name), f"must be an integer in [{a}, {b}], got {value}")

    # Which effects are on: what the sequence's metadata and the ablation table name.
    @property
    def effects(self) -> tuple[str, ...]:
        on = {
            "hand": self.hand,
            "lighting": self.flicker_depth > 0 or self.light_change > 0,
            "distractor": self.distractor,
            "rolling_shutter": self.readout_s > 0 or self.depth_delay_s != 0,
            "depth_artifacts": self.parallax_holes or self.flying_pixels > 0 or self.dark_level > 0
            or self.grazing_deg < 90,
            "davis": self.threshold_mismatch > 0 or self.hot_pixels > 0 or self.refractory_us > 0
            or self.bandwidth_hz > 0,
            "rig_error": self.calib_translation_m > 0 or self.calib_rotation_deg > 0 or self.calib_focal_fraction > 0
            or self.calib_principal_px > 0 or self.clock_offset_max_ms > 0,
        }
        return tuple(name for name in EFFECTS if on[name])

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hand_occlusion"] = list(self.hand_occlusion)
        d["effects"] = list(self.effects)
        return d


CLEAN = RealismConfig()

#: Each effect's fields and their values in the ``real`` preset (justified in docs/tracking.md).
EFFECT_FIELDS = {
    "hand": {"hand": True},
    "lighting": {"flicker_depth": 0.06, "light_change": 0.2},
    "distractor": {"distractor": True},
    "rolling_shutter": {"readout_s": 0.020, "depth_delay_s": 0.0},
    "depth_artifacts": {"parallax_holes": True, "flying_pixels": 0.3, "dark_level": 0.06, "grazing_deg": 80.0},
    "davis": {"threshold_mismatch": 0.03, "hot_pixels": 20, "refractory_us": 100, "bandwidth_hz": 300.0},
    "rig_error": {"calib_translation_m": 0.001, "calib_rotation_deg": 0.1, "calib_focal_fraction": 0.002,
                  "calib_principal_px": 0.5, "clock_offset_max_ms": 3.0},
}

REAL = RealismConfig(**{k: v for fields in EFFECT_FIELDS.values() for k, v in fields.items()})


def flag_name(field: str) -> str:
    """The command-line flag of a ``RealismConfig`` field."""
    return "--" + field.replace("_", "-")


def realism_config(spec: str = "clean", **overrides) -> RealismConfig:
    """A config from ``clean``, ``real`` or ``EFFECT[,EFFECT...]`` (each with ``real``'s values), then overrides.

    ``overrides`` with value None are ignored (flags not given).
    """
    spec = str(spec).strip()
    if spec in PRESETS:
        base = CLEAN if spec == "clean" else REAL
    else:
        names = [s.strip() for s in spec.split(",") if s.strip()]
        unknown = [n for n in names if n not in EFFECTS]
        if not names or unknown:
            raise InputError("--realism", f"unknown preset or effect {', '.join(unknown) or repr(spec)}; expected "
                                          f"{' or '.join(PRESETS)}, or a comma-separated list of {', '.join(EFFECTS)}")
        fields = {}
        for n in names:
            fields.update(EFFECT_FIELDS[n])
        base = RealismConfig(**fields)
    given = {k: v for k, v in overrides.items() if v is not None}
    unknown = sorted(set(given) - set(RealismConfig.__dataclass_fields__))
    if unknown:
        raise InputError("realism", f"unknown parameters {', '.join(unknown)}")
    return dataclasses.replace(base, **given)
