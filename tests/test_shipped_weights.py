"""The shipped weights: their tensors are the ones their metadata names, and they still track.

The files (rgbde/weights/*.safetensors) are replaced only by a new training run;
these checks fail on a damaged or swapped file, on weights whose metadata lost
its checksum (the loader then cannot check it), and on weights that no longer
beat predicting no motion on fresh samples.
"""

import hashlib
import json

import pytest
import torch
from safetensors import safe_open

from rgbde.learn.validate import validate
from rgbde.learn.weights import load_weights, read_metadata, shipped_path

KINDS = ("event", "frame")


def sha256_of_tensors(path) -> str:
    """The tensors' SHA-256 as rgbde.io.checksum defines it, recomputed here from the file."""
    h = hashlib.sha256()
    with safe_open(str(path), framework="pt") as f:
        for name in sorted(f.keys()):
            t = f.get_tensor(name).contiguous()
            data = t.reshape(-1).view(torch.uint8).numpy().tobytes()
            h.update(json.dumps([name, str(t.dtype), list(t.shape), len(data)]).encode("utf-8"))
            h.update(data)
    return h.hexdigest()


@pytest.mark.parametrize("kind", KINDS)
def test_shipped_tensors_match_their_metadata(kind):
    path = shipped_path(kind)
    meta = read_metadata(path)
    assert meta["kind"] == kind
    assert len(meta.get("tensors_sha256", "")) == 64, "the shipped file carries no tensors_sha256"
    assert sha256_of_tensors(path) == meta["tensors_sha256"]
    model, loaded_meta = load_weights(path, kind=kind)  # the loader's own check, NaN/inf included
    assert loaded_meta["tensors_sha256"] == meta["tensors_sha256"]
    assert sum(p.numel() for p in model.parameters()) > 100_000


# Held-out errors on 24 fresh samples (seed 123) must stay well below predicting no motion
# (docs/training.md: on 500 samples the frame net removes 78% / 61% of the translation /
# rotation error, the event net 57% / 46%).
BOUNDS = {"event": (0.3, 0.35), "frame": (0.7, 0.5)}  # measured: event 0.39 / 0.46, frame 0.80 / 0.61


@pytest.mark.parametrize("kind", KINDS)
def test_shipped_weights_beat_no_motion_on_a_fixed_seed(kind):
    r = validate(kind, samples=24, seed=123, progress=False, realism="clean")  # the same samples whatever the
    # weights were trained on (the realistic fine-tuning's data config adds effects)
    trans, rot = BOUNDS[kind]
    assert r["samples"] == 24 and r["weights"] == str(shipped_path(kind))
    assert r["trans_reduction"] > trans, r
    assert r["rot_reduction"] > rot, r
    assert r["zero_trans_err_mm"] > 5.0 and r["zero_rot_err_deg"] > 5.0, r
