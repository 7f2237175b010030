"""Shippable network weights: safetensors (fp16) with the metadata a tracker needs, and ONNX export.

A weights file holds every parameter and buffer of the network in float16
(batch-norm statistics and normalisation buffers included) and, as string
metadata, a JSON document ``rgbde`` with: the kind, the input size and keys,
the label ranges (``trans_range_m``, ``rot_range_rad``), the input
normalisation (the event net's ``tensor_max``; the RGB-D net's mean/std), the
data configuration it was trained on (which fixes the crop box width, bins,
window), the object's name and width, the event camera model used for
training, and the epoch and validation errors of the checkpoint.

``load_weights`` rebuilds the network and refuses a file made for another
input size (or kind) than the caller asks for, with an ``InputError``.

Integrity: ``save_weights`` records ``tensors_sha256``, the SHA-256 of the
tensors as stored (``rgbde.io.checksum.tensors_sha256``: names, dtypes, shapes,
bytes), in the metadata; ``load_weights`` checks it, and refuses NaN or
infinite values, so a damaged file is an ``InputError`` naming it, not a
tracker that outputs NaN. Files written before the hash (no such key) load
unchecked but for the finiteness test.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.io.atomic import atomic_write_path
from rgbde.io.checksum import tensors_sha256
from rgbde.learn import registry

FORMAT = "rgbde-weights-1"

#: Metadata keys every reader relies on (the rest are optional or informative).
REQUIRED_METADATA = ("kind", "input_size", "input_keys", "data_config")
#: The largest ``input_size`` a weights file may name [px] (the paper's nets take 150 and 184; a net at 512
#: has 0.2 G parameters): a damaged or crafted size is refused before a network is built for it.
MAX_INPUT_SIZE = 512
#: The shipped weights of the default object (``rgbde/weights/``).
SHIPPED = {"event": "event.safetensors", "frame": "frame.safetensors"}


def shipped_path(kind: str) -> Path:
    """Path of the shipped weights of ``kind`` (may not exist)."""
    registry.kind_spec(kind)
    return Path(__file__).resolve().parent.parent / "weights" / SHIPPED[kind]


def _normalisation(model) -> dict:
    if hasattr(model, "normalisation"):
        return model.normalisation()
    out = {}
    for name, buf in model.named_buffers():
        if "running_" in name or name.endswith("num_batches_tracked"):
            continue
        out[name] = buf.detach().cpu().numpy().tolist()
    return out


def training_metadata(kind: str, data_cfg, model, *, source_stats=None, epoch=None, val=None, ctx=None,
                      object_identity: dict | None = None) -> dict:
    """The metadata document saved with the weights of a model trained on ``data_cfg``.

    The object is ``object_identity`` (``ObjectModel.identity``: the training
    data's), else ``ctx``'s, else the default object.
    """
    from rgbde.assets import default_object
    from rgbde.rig import default_event_camera, default_rgb_camera

    spec = registry.kind_spec(kind)
    obj = (object_identity if object_identity is not None
           else (ctx.object_model if ctx is not None else default_object()).identity())
    ev_cam = ctx.event_camera if ctx is not None else default_event_camera()
    rgb_cam = ctx.rgb_camera if ctx is not None else default_rgb_camera()
    cfg = registry.config_to_dict(data_cfg)
    return {
        "format": FORMAT,
        "kind": kind,
        "input_size": int(data_cfg.input_size),
        "input_keys": list(spec.input_keys),
        "trans_range_m": spec.trans_range_m,
        "rot_range_rad": spec.rot_range_rad,
        "normalisation": _normalisation(model),
        "dataset_stats": source_stats,
        "data_config": cfg,
        "object": {**obj, "crop_width_m": float(cfg.get("box_width_m") or obj["diameter_m"])},
        "event_camera": ev_cam.to_dict(),
        "rgb_camera": rgb_cam.to_dict(),
        "epoch": epoch,
        "validation": val,
    }


def save_weights(path: str | os.PathLike, model, meta: dict) -> Path:
    """Write ``model``'s state (float16) and ``meta`` (with the tensors' ``tensors_sha256``) to a safetensors
    file (atomic)."""
    import torch
    from safetensors.torch import save_file

    tensors = {}
    for name, t in model.state_dict().items():
        t = t.detach().cpu()
        if t.is_floating_point():
            t = t.to(torch.float16)
        tensors[name] = t.contiguous()
    meta = {**meta, "tensors_sha256": tensors_sha256(tensors)}
    path = Path(path)
    with atomic_write_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={"rgbde": json.dumps(meta, sort_keys=True, default=_json)})
    return path


def checked_tensors(path: str | os.PathLike, meta: dict) -> dict:
    """The tensors of a weights file, checked against ``meta``'s ``tensors_sha256`` and for NaN/inf."""
    import torch
    from safetensors.torch import load_file

    try:
        state = load_file(str(path))
    except Exception as exc:  # safetensors raises its own error types for a bad header or payload
        raise InputError(path, f"cannot read the weights' tensors: {exc}") from None
    digest = meta.get("tensors_sha256")
    if digest is not None and tensors_sha256(state) != digest:
        raise InputError(path, "weights checksum mismatch: the tensors are not the ones saved (damaged file)")
    for name, t in sorted(state.items()):
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise InputError(path, f"tensor {name} holds NaN or infinite values (damaged or diverged weights)")
    return state


def _json(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def read_metadata(path: str | os.PathLike) -> dict:
    """The ``rgbde`` metadata document of a weights file."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "weights file does not exist")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
    except Exception as exc:  # safetensors raises its own error types for a bad header
        raise InputError(path, f"not a safetensors weights file: {exc}") from None
    if "rgbde" not in meta:
        raise InputError(path, "safetensors file lacks rgbde metadata (not made by rgbde)")
    try:
        doc = json.loads(meta["rgbde"])
    except json.JSONDecodeError as exc:
        raise InputError(path, f"its rgbde metadata is not valid JSON ({exc.msg} at column {exc.colno})") from None
    if not isinstance(doc, dict):
        raise InputError(path, f"its rgbde metadata is a JSON {type(doc).__name__}, expected an object")
    if doc.get("format") != FORMAT:
        raise InputError(path, f"unsupported weights format {doc.get('format')!r}")
    missing = [k for k in REQUIRED_METADATA if k not in doc]
    if missing:
        raise InputError(path, f"its rgbde metadata lacks {missing} (damaged, or not written by rgbde)")
    if doc["kind"] not in ("event", "frame"):
        raise InputError(path, f"its metadata names an unknown kind {doc['kind']!r}")
    if not isinstance(doc["data_config"], dict) or not isinstance(doc["input_keys"], list):
        raise InputError(path, "its metadata's data_config must be an object and input_keys a list")
    size = doc["input_size"]
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_INPUT_SIZE:
        raise InputError(path, f"its metadata's input_size must be a whole number in [1, {MAX_INPUT_SIZE}], got "
                               f"{size!r}")
    digest = doc.get("tensors_sha256")
    if digest is not None and not (isinstance(digest, str) and len(digest) == 64):
        raise InputError(path, f"its metadata's tensors_sha256 must be 64 hex digits, got {digest!r}")
    return doc


def checked_metadata(path: str | os.PathLike, *, kind: str | None = None, input_size: int | None = None) -> dict:
    """A weights file's metadata; a file for another kind or input size than the caller's is an ``InputError``."""
    meta = read_metadata(path)
    if kind is not None and meta["kind"] != kind:
        raise InputError(path, f"weights are for the {meta['kind']} net, not the {kind} net")
    from rgbde.learn.test_time import TEST_TIME_MODES

    if meta.get("test_time", "none") not in TEST_TIME_MODES:
        raise InputError(path, f"unknown test_time {meta['test_time']!r} in its metadata; expected one of "
                               f"{', '.join(TEST_TIME_MODES)}")
    if input_size is not None and int(meta["input_size"]) != int(input_size):
        raise InputError(path, f"weights were trained for {meta['input_size']}x{meta['input_size']} inputs; "
                               f"got {input_size}x{input_size}")
    return meta


def check_object(meta: dict, obj, where) -> None:
    """Refuse weights trained for another object than ``obj`` (an ``ObjectModel``), naming ``where``.

    Weights that record the object's mesh SHA-256 must match it; older ones
    (name and diameter only, as the first shipped weights) must match both.
    """
    trained = meta.get("object") or {}
    if "mesh_sha256" in trained:
        same = trained["mesh_sha256"] == obj.mesh_sha256
    else:
        same = trained.get("name") == obj.name and abs(float(trained.get("diameter_m", -1)) - obj.diameter_m) < 1e-6
    if not same:
        raise InputError(where, f"weights were trained for object {trained.get('name')!r} "
                                f"({trained.get('diameter_m')} m), not {obj.name!r} ({obj.diameter_m:g} m): "
                                "pass the object they were made for (--object), or train weights for this one")


def load_weights(path: str | os.PathLike, *, kind: str | None = None, input_size: int | None = None,
                 test_time: bool = True):
    """``(model, meta)``: the network rebuilt from a weights file, in eval mode, float32.

    ``kind``/``input_size``: what the caller will feed; a file for another kind
    or size is an ``InputError`` (not a silent shape error later).
    ``test_time``: wrap the net as the file's ``test_time`` metadata asks
    (``rgbde.learn.test_time``; the predictor validation and the trackers run);
    False gives the bare net (training, batch-norm statistics, `rgbde test-time`).
    """
    meta = checked_metadata(path, kind=kind, input_size=input_size)
    state = checked_tensors(path, meta)
    try:
        model = registry.make_network(meta["kind"], meta["input_size"])
    except ValueError as exc:  # InputError included: a size the net cannot take
        raise InputError(path, f"its metadata's input_size {meta['input_size']} does not fit the {meta['kind']} "
                               f"net ({exc})") from None
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        what = [f"lack tensors {missing[:5]}"] * bool(missing) + [f"hold unknown tensors {extra[:5]}"] * bool(extra)
        raise InputError(path, f"weights {' and '.join(what)} for a {meta['kind']} net")
    for name, t in state.items():
        if name in expected and tuple(t.shape) != tuple(expected[name].shape):
            raise InputError(path, f"tensor {name} has shape {tuple(t.shape)}, the {meta['kind']} net at "
                                   f"{meta['input_size']} px needs {tuple(expected[name].shape)}")
    model.load_state_dict({k: (v.to(expected[k].dtype) if k in expected else v) for k, v in state.items()},
                          strict=True)
    model.float().eval()
    if test_time:
        from rgbde.learn.test_time import with_test_time

        model = with_test_time(model, meta.get("test_time"))
    return model, meta


def example_inputs(meta: dict, batch: int = 2, seed: int = 0):
    """Random inputs of the right shapes for the network of ``meta`` (float32 tensors)."""
    import torch

    g = torch.Generator().manual_seed(seed)
    model = registry.make_network(meta["kind"], meta["input_size"])
    shapes = getattr(model, "input_shapes", None)
    if shapes is None:
        channels = {"spikes": meta["data_config"].get("bins", 9), "a": 4, "b": 4}
        shapes = {k: (channels.get(k, 4), meta["input_size"], meta["input_size"]) for k in meta["input_keys"]}
    scale = float(meta["normalisation"].get("tensor_max", 1.0)) if isinstance(meta["normalisation"], dict) else 1.0
    return tuple(torch.randn(batch, *shapes[k], generator=g) * scale for k in meta["input_keys"])


def export_onnx(weights: str | os.PathLike, out: str | os.PathLike, *, check: bool = True, atol: float = 1e-3) -> dict:
    """Export a weights file to ONNX (dynamic batch) and compare with PyTorch on random inputs.

    Returns ``{"path", "max_abs_diff"}``; a difference above ``atol`` is an ``InputError``.
    """
    import torch

    model, meta = load_weights(weights)
    inputs = example_inputs(meta)
    names = list(meta["input_keys"])
    out = Path(out)
    import warnings

    with atomic_write_path(out) as tmp, warnings.catch_warnings():
        # The TorchScript exporter needs no onnxscript; torch marks it deprecated.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(model, inputs, str(tmp), input_names=names, output_names=["delta"],
                          dynamic_axes={**{n: {0: "batch"} for n in names}, "delta": {0: "batch"}},
                          opset_version=17, dynamo=False)
    result = {"path": str(out), "max_abs_diff": None}
    if check:
        import onnxruntime as ort

        sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
        with torch.no_grad():
            ref = model(*inputs).numpy()
        got = sess.run(None, {n: x.numpy() for n, x in zip(names, inputs)})[0]
        diff = float(np.max(np.abs(got - ref)))
        result["max_abs_diff"] = diff
        if not diff <= atol:
            raise InputError(out, f"ONNX output differs from PyTorch by {diff:.2e} (> {atol})")
    return result
