"""Property-based fuzzing of the payload readers: shards, weights (and their metadata), checkpoints.

Each reader gets a small valid file and hypothesis damages a copy: truncations,
flipped bytes, overwritten runs, edits of the JSON header (any value, shapes,
dtypes, offsets included) with the lengths kept consistent, and files of another
kind in its place. The reader must give a valid result (which is then used: the
arrays read, the network run) or an ``InputError`` whose message starts with the
file's path; any other exception fails the test, and the input must be
byte-identical afterwards.

Profiles (tests/conftest.py): ``ci`` (default, fixed seed) runs the counts
below; ``--hypothesis-profile thorough`` ten times as many, freshly drawn.
"""

from __future__ import annotations

import functools
import hashlib
import json
import pickle
import tempfile
from pathlib import Path

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from rgbde.errors import InputError
from rgbde.learn import registry, shards
from rgbde.learn.checkpoint import load_checkpoint, save_checkpoint
from rgbde.learn.train import _load_checkpoint
from rgbde.learn.weights import checked_metadata, load_weights, save_weights, training_metadata

SIZE = 48
#: Examples per reader under the loaded profile (``ci``: 100 per 100 of ``max_examples``).
SCALE = settings.default.max_examples / 100

_NASTY = [None, True, False, -1, 0, 1, 3, 48, 2**31, 2**63, 10**30, -2**63, 0.5, -1e308, "", "x", "|O", "|V8",
          "<f2", ">f4", "F16", "event", [], [0], [-1], [10**12, 9], [[1]], {}, {"a": 1}, {"max_abs": "x"}]


def _samples(seed=0, n=4):
    rng = np.random.default_rng(seed)
    return {"spikes": rng.normal(0, 2, (n, 9, 8, 8)).astype(np.float16),
            "label": rng.normal(0, 0.3, (n, 6)).astype(np.float32)}


def _shard_bytes() -> bytes:
    arrays = _samples()
    header = shards.dataset_header("event", registry.data_config("event", "cpu", input_size=SIZE), n=4, seed=0,
                                   shard=0, num_shards=1)
    header["stats"] = shards._stats(arrays)
    return shards.encode_shard(header, arrays)


def _weights_bytes(folder: Path) -> bytes:
    torch.manual_seed(0)
    net = registry.make_network("event", SIZE)
    net.fit_normalisation({}, {"spikes": {"max_abs": 12.5}})
    cfg = registry.data_config("event", "cpu", input_size=SIZE)
    return save_weights(folder / "w.safetensors", net.eval(), training_metadata("event", cfg, net, epoch=1)).read_bytes()


def _checkpoint_bytes(folder: Path) -> bytes:
    model = torch.nn.Sequential(torch.nn.Conv2d(2, 3, 3), torch.nn.BatchNorm2d(3))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.StepLR(opt, 1, 0.3)
    model(torch.randn(2, 2, 6, 6)).square().mean().backward()
    opt.step()
    sched.step()
    state = {"model": model.state_dict(), "optimiser": opt.state_dict(), "scheduler": sched.state_dict(),
             "epoch": 1, "best_val_loss": 0.25, "rows": [{"epoch": 1, "val_loss": 0.25}],
             "rng": {"torch": torch.get_rng_state()}, "run": {"kind": "event", "train_config": {"lr": 1e-3}}}
    return save_checkpoint(folder / "last.pt", state).read_bytes()


@functools.lru_cache(maxsize=1)
def _originals() -> dict[str, bytes]:
    """The valid files (and files of other kinds) the fuzzers damage, made once."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        return {"shard": _shard_bytes(), "weights": _weights_bytes(folder), "checkpoint": _checkpoint_bytes(folder),
                "pickle": pickle.dumps({"model": {}, "run": {}}), "json": b'{"format": "rgbde-weights-1"}',
                "png": b"\x89PNG\r\n\x1a\n" + bytes(100), "empty": b""}


# ---------------------------------------------------------------- damage


def _json_paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _json_paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:4]):
            yield from _json_paths(v, (*prefix, i))


def _edit_json(doc, path, value, delete):
    if not path:
        return value
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if delete and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return doc


def _split_header(kind: str, data: bytes):
    """``(prefix_len, json_doc, rest)`` of a shard or safetensors file, or None if it has no readable header."""
    try:
        if kind == "shard":
            n = int.from_bytes(data[8:16], "little")
            return 16, json.loads(data[16:16 + n]), data[16 + n:]
        n = int.from_bytes(data[:8], "little")
        return 8, json.loads(data[8:8 + n]), data[8 + n:]
    except (ValueError, UnicodeDecodeError):
        return None


def _join_header(kind: str, doc, rest: bytes) -> bytes:
    text = json.dumps(doc, sort_keys=True).encode()
    if kind == "shard":
        text += b" " * ((-(16 + len(text))) % shards.ALIGN)
        return shards.MAGIC + len(text).to_bytes(8, "little") + text + rest
    text += b" " * ((-(8 + len(text))) % 8)
    return len(text).to_bytes(8, "little") + text + rest


@st.composite
def damaged(draw, kind: str) -> bytes:
    """A damaged copy of the valid file of ``kind`` (or another kind's file)."""
    originals = _originals()
    data = originals[kind]
    how = draw(st.sampled_from(["truncate", "flip", "overwrite", "header", "header", "header", "other"]))
    if how == "truncate":
        return data[:draw(st.integers(0, len(data) - 1))]
    if how == "flip":
        out = bytearray(data)
        for _ in range(draw(st.integers(1, 4))):
            # Half the flips land in the first 2 KB (header and the first tensors), half anywhere.
            at = draw(st.integers(0, min(2047, len(data) - 1)) | st.integers(0, len(data) - 1))
            out[at] ^= draw(st.integers(1, 255))
        return bytes(out)
    if how == "overwrite":
        at = draw(st.integers(0, len(data) - 1))
        run = draw(st.binary(min_size=1, max_size=64))
        return data[:at] + run + data[at + len(run):]
    if how == "other":
        return originals[draw(st.sampled_from(sorted(set(originals) - {kind})))]
    prefix, doc, rest = _split_header("shard" if kind == "shard" else "safetensors", data)
    if kind != "shard" and draw(st.booleans()):  # the rgbde JSON inside the safetensors metadata
        key = "rgbde" if kind == "weights" else "rgbde-checkpoint"
        inner = json.loads(doc["__metadata__"][key])
        path = draw(st.sampled_from(list(_json_paths(inner))))
        inner = _edit_json(inner, path, draw(st.sampled_from(_NASTY)), draw(st.booleans()))
        doc["__metadata__"][key] = json.dumps(inner)
    else:
        path = draw(st.sampled_from(list(_json_paths(doc))))
        doc = _edit_json(doc, path, draw(st.sampled_from(_NASTY)), draw(st.booleans()))
    return _join_header("shard" if kind == "shard" else "safetensors", doc, rest)


def _check(read, data: bytes, name: str):
    """Run ``read(path)`` on ``data`` saved as ``name``; a valid result or an InputError naming the file."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(data)
        before = hashlib.sha256(data).hexdigest()
        try:
            read(path)
        except InputError as exc:
            assert str(exc).startswith(str(path)), str(exc)
        assert hashlib.sha256(path.read_bytes()).hexdigest() == before


# ---------------------------------------------------------------- readers


def _read_shard(path):
    header, arrays = shards.load_shard(path)
    for a in arrays.values():  # every byte mapped is read
        np.asarray(a, dtype=np.float64).sum()


def _open_dataset(path):
    data = shards.open_dataset(path.parent)
    data.get(len(data) - 1)


@given(data=st.data())
@settings(max_examples=int(300 * SCALE))
def test_fuzz_shard_readers(data):
    damage = data.draw(damaged("shard"))
    _check(_read_shard if data.draw(st.booleans()) else _open_dataset, damage, "event-00000-of-00001.shard")


def _read_weights(path):
    model, meta = load_weights(path, kind="event")
    with torch.no_grad():
        assert torch.isfinite(model(torch.zeros(1, 9, meta["input_size"], meta["input_size"]))).all()


@given(data=st.data())
@settings(max_examples=int(200 * SCALE))
def test_fuzz_weights(data):
    damage = data.draw(damaged("weights"))
    _check(_read_weights, damage, "event.safetensors")


@given(data=st.data())
@settings(max_examples=int(200 * SCALE))
def test_fuzz_weights_metadata(data):
    damage = data.draw(damaged("weights"))
    _check(lambda p: checked_metadata(p, kind="event", input_size=SIZE), damage, "event.safetensors")


@given(data=st.data())
@settings(max_examples=int(300 * SCALE))
def test_fuzz_checkpoints(data):
    damage = data.draw(damaged("checkpoint"))
    _check(_load_checkpoint if data.draw(st.booleans()) else load_checkpoint, damage, "last.pt")
