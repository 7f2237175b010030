"""Training checkpoints without pickle: the tensors in safetensors, everything else as JSON beside them.

A checkpoint (a run's ``last.pt``, ``best.pt`` and ``rng-rankR-epochE.pt``;
the names are kept, the content is not ``torch.save``'s) is one safetensors
file, written atomically. Every tensor of the state (model, optimiser and RNG
states) is a safetensors entry ``t0``, ``t1``, ...; the rest of the state, its
nesting, numbers and strings, is a JSON document in the metadata key
``rgbde-checkpoint``, where a tensor stands as ``{"$tensor": "t3"}``, a tuple as
``{"$tuple": [...]}``, a dict with keys other than strings (the optimiser's
parameter indices) as ``{"$items": [[key, value], ...]}``, bytes as
``{"$bytes": base64}`` and a numpy scalar as ``{"$numpy": [dtype, value]}``.
The metadata key ``sha256`` holds ``rgbde.io.checksum.tensors_sha256`` of the
tensors followed by the JSON text; it is checked on load, so a flipped byte
anywhere is named, not resumed from.

Reading builds nothing but dicts, lists, tuples, numbers, strings and tensors:
no code from the file runs. A pickled file (``torch.save``: an older rgbde's
checkpoint, or anybody's) is refused by name without being unpickled.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.io.atomic import atomic_write_path
from rgbde.io.checksum import tensors_sha256

FORMAT = "rgbde-checkpoint-1"
STATE_KEY = "rgbde-checkpoint"
_TAGS = ("$tensor", "$tuple", "$items", "$bytes", "$numpy")
#: How pickled files begin: ``torch.save``'s zip archive, a bare pickle (protocol 2-5), torch's legacy tar.
_PICKLE_MAGIC = (b"PK\x03\x04", b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05")


def save_checkpoint(path: str | os.PathLike, state) -> Path:
    """Write ``state`` (nested dicts, lists, tuples, numbers, strings, bytes, numpy scalars, tensors) to ``path``."""
    from safetensors.torch import save_file

    tensors: dict[str, object] = {}
    seen: set[int] = set()

    def encode(obj):
        import torch

        if isinstance(obj, torch.Tensor):
            t = obj.detach().cpu().contiguous()
            if t.data_ptr() in seen and t.numel():  # safetensors refuses shared memory
                t = t.clone()
            seen.add(t.data_ptr())
            name = f"t{len(tensors)}"
            tensors[name] = t
            return {"$tensor": name}
        if obj is None or isinstance(obj, (bool, int, float, str)) and not isinstance(obj, np.generic):
            return obj
        if isinstance(obj, np.generic):
            return {"$numpy": [obj.dtype.str, obj.item()]}
        if isinstance(obj, (bytes, bytearray)):
            return {"$bytes": base64.b64encode(bytes(obj)).decode("ascii")}
        if isinstance(obj, tuple):
            return {"$tuple": [encode(v) for v in obj]}
        if isinstance(obj, list):
            return [encode(v) for v in obj]
        if isinstance(obj, dict):
            if all(isinstance(k, str) and not k.startswith("$") for k in obj):
                return {k: encode(v) for k, v in obj.items()}
            return {"$items": [[encode(k), encode(v)] for k, v in obj.items()]}
        raise TypeError(f"a checkpoint cannot hold a {type(obj).__name__}")

    text = json.dumps({"format": FORMAT, "state": encode(state)}, sort_keys=True, separators=(",", ":"))
    metadata = {STATE_KEY: text, "sha256": tensors_sha256(tensors, text.encode("utf-8"))}
    path = Path(path)
    with atomic_write_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=metadata)
    return path


def is_pickled(path: str | os.PathLike) -> bool:
    """Whether ``path`` begins like a pickle or a ``torch.save`` file (never unpickles it)."""
    with open(path, "rb") as f:
        return f.read(4).startswith(_PICKLE_MAGIC)


def load_checkpoint(path: str | os.PathLike, *, what: str = "training checkpoint"):
    """The state ``save_checkpoint`` wrote; anything else is an ``InputError`` naming ``path``, nothing run.

    ``what`` names the file's role in the messages.
    """
    from safetensors import safe_open

    path = Path(path)
    try:
        pickled = is_pickled(path)
    except OSError as exc:
        raise InputError(path, f"cannot read the {what}: {exc.strerror or exc}") from None
    if pickled:
        raise InputError(path, f"is a pickled {what} (torch.save, as an older rgbde wrote it, or another program's); "
                               "pickle can run code, so it is not loaded: move it away to start the run over")
    try:
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
            tensors = {name: f.get_tensor(name) for name in f.keys()}
    except Exception as exc:  # safetensors raises its own error types for a bad header or payload
        raise InputError(path, f"cannot be read as a {what} ({type(exc).__name__}: {exc}); restore it, or move "
                               "it away to start the run over") from None
    text = metadata.get(STATE_KEY)
    if not isinstance(text, str) or not isinstance(metadata.get("sha256"), str):
        raise InputError(path, f"is not an rgbde {what} (a safetensors file without its rgbde state)")
    if tensors_sha256(tensors, text.encode("utf-8")) != metadata["sha256"]:
        raise InputError(path, f"{what} checksum mismatch (damaged file); restore it, or move it away to start "
                               "the run over")
    try:
        doc = json.loads(text)
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f"format {doc.get('format') if isinstance(doc, dict) else None!r}, expected {FORMAT}")
        return _decode(doc["state"], tensors)
    except (ValueError, KeyError, TypeError, IndexError, OverflowError, RecursionError) as exc:
        raise InputError(path, f"is not a readable rgbde {what} ({type(exc).__name__}: {exc})") from None


def _decode(obj, tensors: dict):
    if isinstance(obj, list):
        return [_decode(v, tensors) for v in obj]
    if not isinstance(obj, dict):
        return obj
    tag = next((k for k in obj if k in _TAGS), None)
    if tag is None:
        return {k: _decode(v, tensors) for k, v in obj.items()}
    if len(obj) != 1:
        raise ValueError(f"tagged value {tag} with other keys")
    value = obj[tag]
    if tag == "$tensor":
        return tensors[value]
    if tag == "$tuple":
        return tuple(_decode(v, tensors) for v in value)
    if tag == "$items":
        out = {}
        for k, v in value:
            k = _decode(k, tensors)
            if not isinstance(k, (str, int, float, bool, tuple)) and k is not None:
                raise TypeError(f"unusable key of type {type(k).__name__}")
            out[k] = _decode(v, tensors)
        return out
    if tag == "$bytes":
        return base64.b64decode(value, validate=True)
    dtype, item = value
    if np.dtype(dtype).kind not in "biuf":
        raise ValueError(f"numpy scalar of dtype {dtype!r}")
    return np.array(item, dtype=np.dtype(dtype))[()]
