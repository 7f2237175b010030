"""The rig configuration file of ``rgbde calibrate rig CONFIG.yaml``.

A small YAML (or JSON) file; paths are relative to the file's folder::

    board:                  # the target
      type: chessboard      # or charuco (squares_x, squares_y, square_m, marker_m, dictionary)
      cols: 13              # inner corners per row (OpenCV patternSize); 9 x 14 squares -> 13 x 8
      rows: 8
      square_m: 0.054
    reference: depth        # the camera the others are expressed in
    pair_by: number         # match views across cameras: by the number in the file name, or by index
    model: auto             # distortion model for every camera: k1k2, 5, rational, auto
    refine_intrinsics: true # refine intrinsics in the joint adjustment
    cameras:
      depth: {images: "ir/*.png", model: rational}
      rgb:   {images: "rgb/*.jpg"}
      event: {images: "aps/*.png"}
    check:                  # optional: the paper's Fig. 3 check image
      events: check/events.npz   # x, y, t, p (or the paper's N x 4 [t_us, x, y, p])
      rgb_image: check/rgb.png
      event_camera: event        # default "event"
      rgb_camera: rgb            # default "rgb"
      distance_m: 0.8            # plane distance when the board is not found in rgb_image
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from rgbde.calib.intrinsics import MODELS
from rgbde.calib.targets import Target, target_from_dict
from rgbde.errors import InputError


@dataclass(frozen=True)
class CameraConfig:
    name: str
    images: list  # glob patterns, absolute
    model: str


@dataclass(frozen=True)
class CheckConfig:
    events: str
    rgb_image: str
    event_camera: str = "event"
    rgb_camera: str = "rgb"
    distance_m: float | None = None


@dataclass(frozen=True)
class RigConfig:
    path: str
    target: Target
    cameras: list  # CameraConfig, in file order
    reference: str
    pair_by: str = "number"
    refine_intrinsics: bool = True
    check: CheckConfig | None = None
    extra: dict = field(default_factory=dict)


def _load_mapping(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(path, "is not a text file (expected a JSON or YAML rig config)") from None
    if path.suffix.lower() == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(path, f"not valid JSON ({exc.msg} at line {exc.lineno})") from None
    try:
        import yaml
    except ImportError:  # pragma: no cover - pyyaml is a dependency
        raise InputError(path, "reading YAML needs PyYAML (pip install pyyaml); or write the config as JSON") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(path, f"not valid YAML ({exc})") from None
    return data


def load_rig_config(path: str | os.PathLike) -> RigConfig:
    """Read and check a rig config; every problem is an ``InputError`` naming the file and key."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    data = _load_mapping(path)
    if not isinstance(data, dict):
        raise InputError(path, "expected a mapping at the top level")
    base = path.parent

    def where(key):
        return f"{path}: {key}"

    if "board" not in data or not isinstance(data["board"], dict):
        raise InputError(where("board"), "missing (the calibration target)")
    target = target_from_dict(data["board"], where=where("board"))
    cams = data.get("cameras")
    if not isinstance(cams, dict) or not cams:
        raise InputError(where("cameras"), "missing or empty (name: {images: GLOB})")
    default_model = str(data.get("model", "auto"))
    cameras = []
    for name, c in cams.items():
        if isinstance(c, str):
            c = {"images": c}
        if not isinstance(c, dict) or "images" not in c:
            raise InputError(where(f"cameras.{name}"), "needs 'images: GLOB'")
        globs = c["images"] if isinstance(c["images"], list) else [c["images"]]
        globs = [str(g) if os.path.isabs(str(g)) else str(base / str(g)) for g in globs]
        model = str(c.get("model", default_model))
        if model not in MODELS + ("auto",):
            raise InputError(where(f"cameras.{name}.model"), f"unknown model {model!r}; expected one of {list(MODELS) + ['auto']}")
        cameras.append(CameraConfig(str(name), globs, model))
    names = [c.name for c in cameras]
    reference = str(data.get("reference", names[0]))
    if reference not in names:
        raise InputError(where("reference"), f"{reference!r} is not one of the cameras {names}")
    pair_by = str(data.get("pair_by", "number"))
    if pair_by not in ("number", "index"):
        raise InputError(where("pair_by"), f"expected 'number' or 'index', got {pair_by!r}")
    check = None
    if data.get("check"):
        ch = data["check"]
        try:
            def rel(p):
                return str(p) if os.path.isabs(str(p)) else str(base / str(p))

            check = CheckConfig(rel(ch["events"]), rel(ch["rgb_image"]), str(ch.get("event_camera", "event")),
                                str(ch.get("rgb_camera", "rgb")),
                                None if ch.get("distance_m") is None else float(ch["distance_m"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(where("check"), f"needs events and rgb_image ({exc})") from None
        for cam in (check.event_camera, check.rgb_camera):
            if cam not in names:
                raise InputError(where("check"), f"camera {cam!r} is not one of {names}")
    known = {"board", "cameras", "model", "reference", "pair_by", "refine_intrinsics", "check"}
    return RigConfig(str(path), target, cameras, reference, pair_by, bool(data.get("refine_intrinsics", True)), check,
                     {k: v for k, v in data.items() if k not in known})


__all__ = ["CameraConfig", "CheckConfig", "RigConfig", "load_rig_config"]
