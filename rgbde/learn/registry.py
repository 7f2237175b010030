"""How a *kind* of network (``event`` or ``frame``) plugs into datasets, training and validation.

A kind names, by import path (loaded on first use, so a kind whose modules are
absent only fails when used):

- ``generate``: ``generate(rng: np.random.Generator, cfg, ctx: GenerationContext) -> dict``,
  one training sample: every key of ``input_keys`` (float16/float32 arrays of
  fixed shape) and ``"label"`` ((6,) float32 in [-1, 1]: the delta
  ``(t_d / trans_range_m, rotvec_d / rot_range_rad)``, see ``rgbde.geometry.delta``);
- ``config_class``: the data configuration dataclass (must have ``input_size``);
  ``data_config(kind, "paper"|"cpu", **overrides)`` builds it from
  ``DATA_PRESETS[kind][scale]`` below;
- ``network``: ``network(input_size=...) -> torch.nn.Module`` with
  ``forward(*inputs) -> (N, 6)`` in [-1, 1] (inputs in ``input_keys`` order);
  a network may define ``fit_normalisation(batch: dict[str, np.ndarray], stats: dict | None)``,
  which training calls once before the first epoch with a random subset of the
  training set (``batch[key]``: (n, C, S, S) float32) and the dataset's
  statistics (``stats[key]["max_abs"]``, None on the fly): the RGB-D net's
  per-channel mean/std, the event net's largest voxel. Its buffers are saved
  with the weights; ``normalisation() -> dict`` (optional) gives them as
  plain numbers for the weights' metadata.

The label ranges are part of the kind: the event net's are the paper's
sampling maxima (0.04 m, 35 deg), so a tanh output covers every sampled delta;
the RGB-D net's are Garon et al.'s (2 cm, 20 deg).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import numbers
from dataclasses import dataclass

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import rad_from_deg


@dataclass(frozen=True)
class KindSpec:
    """One kind of network. Import paths are ``"module:attribute"``."""

    name: str
    generate: str
    config_class: str
    network: str
    input_keys: tuple[str, ...]
    trans_range_m: float  # label 1.0 = this translation per axis [m]
    rot_range_rad: float  # label 1.0 = this rotation-vector component [rad]
    samples_per_background: int = 1  # consecutive samples sharing one background draw
    draw_background: str | None = None  # ``draw(rng, cfg, ctx)``, passed to generate as ``background=``
    #: Keys of the ``"info"`` dict that ``generate(..., return_info=True)`` adds (scalars that
    #: describe how a sample was drawn; ``rgbde validate --breakdown`` bins errors by them).
    #: Empty: ``generate`` takes no ``return_info``.
    info_factors: tuple[str, ...] = ()

    def load(self, what: str):
        """The object behind one of the import paths (``"generate"``, ``"config_class"``, ``"network"``)."""
        path = getattr(self, what)
        module, _, attr = path.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise InputError(f"kind {self.name!r}", f"cannot load {what} {path!r}: {exc}") from exc


KINDS: dict[str, KindSpec] = {
    "event": KindSpec(
        name="event",
        generate="rgbde.learn.event_samples:generate_event_sample",
        config_class="rgbde.learn.event_samples:EventDataConfig",
        network="rgbde.learn.event_net:EventNet",
        input_keys=("spikes",),
        trans_range_m=0.04,
        rot_range_rad=float(rad_from_deg(35.0)),
        samples_per_background=10,
        draw_background="rgbde.learn.event_samples:draw_background",
        info_factors=("distance_m", "contrast", "ambient", "renders"),
    ),
    "frame": KindSpec(
        name="frame",
        generate="rgbde.learn.frame_samples:generate_frame_sample",
        config_class="rgbde.learn.frame_samples:FrameDataConfig",
        network="rgbde.learn.frame_net:FrameNet",
        input_keys=("a", "b"),
        trans_range_m=0.02,
        rot_range_rad=float(rad_from_deg(20.0)),
    ),
}

#: Data-configuration overrides per kind and scale (fields of the kind's config class).
#: ``paper`` is the published setting; ``cpu`` is what trains here in about an hour
#: (docs/training.md says why).
#: The real-world effects each kind's samples get for hand-held recordings (docs/training.md,
#: "Training for real recordings"): the presets ``cpu-real`` / ``paper-real`` and
#: ``rgbde validate --realism real``.
REALISM_OVERRIDES: dict[str, dict] = {
    "event": {"hand_prob": 0.5, "distractor_prob": 0.25, "flicker_prob": 0.25, "flicker_depth_max": 0.15,
              "mismatch_std_max": 0.04, "hot_pixels": 20, "refractory_us_max": 200},
    "frame": {"hand3d_prob": 0.5, "rolling_shutter_prob": 0.5, "readout_s": 0.02, "depth_offset_max_s": 0.004,
              "depth_artifacts_prob": 0.5},
}
DATA_PRESETS: dict[str, dict[str, dict]] = {
    "event": {"paper": {"input_size": 150}, "cpu": {"input_size": 100}},
    "frame": {"paper": {"input_size": 184}, "cpu": {"input_size": 96}},
}
for _kind, _presets in DATA_PRESETS.items():
    for _scale in ("paper", "cpu"):
        _presets[f"{_scale}-real"] = {**_presets[_scale], **REALISM_OVERRIDES[_kind]}


def kind_spec(kind: str) -> KindSpec:
    """The ``KindSpec`` named ``kind``; ``InputError`` for an unknown one."""
    if kind not in KINDS:
        raise InputError("kind", f"unknown kind {kind!r}; expected one of {sorted(KINDS)}")
    return KINDS[kind]


def data_config(kind: str, scale: str = "paper", **overrides):
    """The data configuration of ``kind`` at ``scale`` (``"paper"`` or ``"cpu"``), with overrides.

    Unknown override keys are an ``InputError`` naming the valid ones.
    """
    spec = kind_spec(kind)
    presets = DATA_PRESETS[kind]
    if scale not in presets:
        raise InputError("scale", f"unknown data scale {scale!r} for {kind}; expected one of {sorted(presets)}")
    cls = spec.load("config_class")
    return config_from_dict(cls, {**presets[scale], **overrides}, where=f"{kind} data config")


#: Annotation names -> the JSON value types they accept (bool is no number here).
_JSON_TYPES = {"int": (numbers.Integral,), "float": (numbers.Real,), "str": (str,), "bool": (bool,),
               "None": (type(None),), "tuple": (list, tuple), "list": (list, tuple), "dict": (dict,)}


def _type_problem(annotation, value) -> str | None:
    """Why ``value`` does not fit a field annotated ``annotation`` (a string under postponed annotations)."""
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation))
    allowed = []
    for part in text.split("|"):
        base = part.strip().split("[")[0]
        if base not in _JSON_TYPES:
            return None  # a type this check does not know: leave it to the class
        allowed.extend(_JSON_TYPES[base])
    if isinstance(value, (bool, np.bool_)) and bool not in allowed:
        return f"must be {text}, got {value!r}"
    if not isinstance(value, tuple(allowed)):
        return f"must be {text}, got {value!r}"
    return None


def config_from_dict(cls, values: dict, *, where: str):
    """``cls(**values)`` for a dataclass; unknown keys, values of the wrong type and values the class
    refuses are an ``InputError`` naming ``where`` (the file) and the key."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise InputError(where, f"unknown keys {unknown}; valid keys: {sorted(fields)}")
    for name, value in values.items():
        problem = _type_problem(fields[name].type, value)
        if problem is not None:
            raise InputError(where, f"{name}: {problem}")
    try:
        return cls(**values)
    except InputError as exc:
        if exc.where == str(where):
            raise
        raise InputError(where, str(exc)) from None


def config_to_dict(cfg) -> dict:
    """A data configuration as a JSON-able dict."""
    return dataclasses.asdict(cfg)


def config_as_stored(cfg) -> dict:
    """A data configuration as it reads back from JSON (tuples become lists).

    Shard headers store the config as JSON, so this is the form to compare a
    config with one read from a file.
    """
    return json.loads(json.dumps(config_to_dict(cfg)))


def make_network(kind: str, input_size: int):
    """A fresh network of ``kind`` for square inputs of ``input_size`` pixels."""
    return kind_spec(kind).load("network")(input_size=int(input_size))
