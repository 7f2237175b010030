"""Issue 26 (items 1, 2, 5): no checkpoint runs code, no shard crashes or poisons training, no damaged weights load.

Each test here fails on the code before the fix: a pickled ``last.pt`` ran its
payload, an object-dtype shard memory-mapped pointers, absurd shapes gave mmap
tracebacks, flipped bytes in shards and weights went unnoticed (NaN losses, NaN
poses), and a dataset folder of another seed or size was silently regenerated.
"""

import hashlib
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from rgbde.errors import InputError
from rgbde.learn import registry, shards
from rgbde.learn.checkpoint import load_checkpoint, save_checkpoint
from rgbde.learn.train import TrainConfig, _load_rng_state, train
from rgbde.learn.weights import (load_weights, read_metadata, save_weights, shipped_path, training_metadata)

ROOT = Path(__file__).resolve().parents[1]
SIZE = 48
CFG = registry.data_config("event", "cpu", input_size=SIZE)


def _digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def synthetic_shard(folder, *, n=16, seed=0, shard=0, num_shards=1, cfg=CFG, kind="event"):
    """One shard of random spike tensors (no rendering); returns its path."""
    rng = np.random.default_rng(seed)
    a, b = shards.shard_range(n, shard, num_shards)
    arrays = {"spikes": rng.normal(0, 2, (b - a, 9, SIZE, SIZE)).astype(np.float16),
              "label": rng.normal(0, 0.3, (b - a, 6)).astype(np.float32)}
    header = shards.dataset_header(kind, cfg, n=n, seed=seed, shard=shard, num_shards=num_shards)
    header["stats"] = shards._stats(arrays)
    path = Path(folder) / shards.shard_name(kind, shard, num_shards)
    path.write_bytes(shards.encode_shard(header, arrays))
    return path


def edited_shard(path, edit) -> None:
    """Rewrite ``path``'s JSON header through ``edit(header)`` (the payload kept; lengths re-padded)."""
    header, start = shards.read_header(path)
    payload = path.read_bytes()[start:]
    edit(header)
    text = json.dumps(header, sort_keys=True).encode()
    text += b" " * ((-(16 + len(text))) % shards.ALIGN)
    path.write_bytes(shards.MAGIC + len(text).to_bytes(8, "little") + text + payload)


@pytest.fixture()
def data(tmp_path):
    folder = tmp_path / "data"
    folder.mkdir()
    synthetic_shard(folder)
    return folder


def tiny_config(**kw):
    return TrainConfig(**{**dict(data_scale="cpu", input_size=SIZE, epochs=1, batch_size=8, threads=1,
                                 normalisation_samples=8), **kw})


# ---------------------------------------------------------------- checkpoints


class _Pwn:
    def __init__(self, target):
        self.target = str(target)

    def __reduce__(self):
        import os

        return os.system, (f"touch {self.target}",)


def test_a_pickled_checkpoint_runs_nothing_and_is_refused_by_name(data, tmp_path):
    run, pwned = tmp_path / "evil", tmp_path / "PWNED"
    run.mkdir()
    (run / "last.pt").write_bytes(pickle.dumps(_Pwn(pwned)))
    before = _digest(run / "last.pt")
    with pytest.raises(InputError, match=r"evil/last.pt: is a pickled training checkpoint .*not loaded"):
        train("event", tiny_config(), out=run, data=data, progress=False)
    assert not pwned.exists()
    assert _digest(run / "last.pt") == before
    # torch.save's zip archive (what older rgbde wrote) and a DDP rank's RNG state: refused the same way.
    torch.save({"model": {}, "run": {}, "evil": _Pwn(pwned)}, run / "last.pt")
    with pytest.raises(InputError, match="is a pickled training checkpoint"):
        train("event", tiny_config(), out=run, data=data, progress=False)
    torch.save({"torch": torch.get_rng_state()}, run / "rng-rank0-epoch1.pt")
    with pytest.raises(InputError, match=r"rng-rank0-epoch1.pt: is a pickled RNG state file"):
        _load_rng_state(run / "rng-rank0-epoch1.pt")
    assert not pwned.exists()


def test_a_checkpoint_round_trips_every_type_and_names_a_flipped_byte(tmp_path):
    opt = torch.optim.Adam([torch.nn.Parameter(torch.ones(3))], lr=1e-3)
    opt.param_groups[0]["params"][0].grad = torch.full((3,), 0.5)
    opt.step()
    state = {"optimiser": opt.state_dict(), "t": (1, 2.5, None), "b": b"\x00\xff", "inf": float("inf"),
             "np": np.float32(0.1), "$odd": 1, "bf16": torch.arange(4, dtype=torch.bfloat16)}
    path = save_checkpoint(tmp_path / "c.pt", state)
    back = load_checkpoint(path)
    assert list(back["optimiser"]["state"]) == [0]  # int keys stay ints: Adam finds its state again
    assert back["optimiser"]["param_groups"][0]["betas"] == (0.9, 0.999)
    assert torch.equal(back["optimiser"]["state"][0]["exp_avg"], opt.state_dict()["state"][0]["exp_avg"])
    assert back["t"] == (1, 2.5, None) and back["b"] == b"\x00\xff" and back["inf"] == float("inf")
    assert type(back["np"]) is np.float32 and back["np"] == np.float32(0.1) and back["$odd"] == 1
    assert back["bf16"].dtype == torch.bfloat16 and torch.equal(back["bf16"], state["bf16"])
    raw = bytearray(path.read_bytes())
    raw[-3] ^= 0x10  # a tensor byte
    path.write_bytes(bytes(raw))
    with pytest.raises(InputError, match=r"c.pt: training checkpoint checksum mismatch"):
        load_checkpoint(path)


# ---------------------------------------------------------------- shards


_SUBPROCESS = """
import sys
from rgbde.errors import InputError
from rgbde.learn import shards
try:
    header, arrays = shards.load_shard(sys.argv[1])
    print("LOADED", repr(arrays["spikes"].ravel()[:4]))
except InputError as exc:
    print("REFUSED", exc)
    sys.exit(3)
"""


@pytest.mark.parametrize("dtype", ["|O", "|V8", [["x", "|O"]], ">f2"])
def test_an_object_or_structured_dtype_shard_is_refused_without_a_crash(data, dtype):
    path = data / "event-00000-of-00001.shard"
    edited_shard(path, lambda h: h["arrays"]["spikes"].update(dtype=dtype))
    before = _digest(path)
    proc = subprocess.run([sys.executable, "-c", _SUBPROCESS, str(path)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 3, (proc.returncode, proc.stdout, proc.stderr)
    assert f"{path}: shard array 'spikes' has dtype" in proc.stdout and "a shard holds only" in proc.stdout
    assert _digest(path) == before


@pytest.mark.parametrize("edit, message", [
    (lambda a: a.update(shape=[10**12, 9, SIZE, SIZE]), "needs 41472000000000000 bytes, its header says"),
    (lambda a: a.update(offset=-64), "offset -64"),
    (lambda a: a.update(offset=10**15), "truncated shard: array 'spikes' ends at payload byte"),
    (lambda a: a.update(offset=3), "a multiple of 64"),
    (lambda a: a.update(shape=[16, 9, SIZE, -SIZE]), "not a list of sizes >= 0"),
    (lambda a: a.update(offset=0), "arrays 'label' and 'spikes' overlap"),  # label sits at offset 0
])
def test_absurd_shapes_and_offsets_are_named_before_mapping(data, edit, message):
    path = data / "event-00000-of-00001.shard"
    edited_shard(path, lambda h: edit(h["arrays"]["spikes"]))
    with pytest.raises(InputError, match=message) as info:
        shards.load_shard(path)
    assert str(info.value).startswith(str(path))


def test_a_shard_with_flipped_bytes_is_named_never_trained_on(data, tmp_path):
    path = data / "event-00000-of-00001.shard"
    header, start = shards.read_header(path)
    raw = bytearray(path.read_bytes())
    at = start + header["arrays"]["spikes"]["offset"] + 1000
    raw[at:at + 2] = b"\x00\x7e"  # a float16 NaN
    path.write_bytes(bytes(raw))
    before = _digest(path)
    with pytest.raises(InputError, match=r"event-00000-of-00001.shard: shard checksum mismatch in spikes"):
        shards.load_shard(path)
    with pytest.raises(InputError, match=r"event-00000-of-00001.shard: shard checksum mismatch in spikes"):
        train("event", tiny_config(), out=tmp_path / "run", data=data, progress=False)
    assert not (tmp_path / "run" / "last.pt").exists()
    assert _digest(path) == before


def test_checksums_are_checked_once_per_process_per_file_and_again_when_it_changes(data, monkeypatch):
    path = data / "event-00000-of-00001.shard"
    calls = []
    monkeypatch.setattr(shards, "crc32c", lambda b: calls.append(len(b)) or __import__("crc32c").crc32c(b))
    shards.load_shard(path)
    shards.load_shard(path)
    shards.open_dataset(data)
    assert len(calls) == 2  # spikes and label, the first time only
    assert shards.validate_shard(path)["kind"] == "event" and len(calls) == 4  # check_hash: checked now
    header, start = shards.read_header(path)
    raw = bytearray(path.read_bytes())
    raw[start + header["arrays"]["label"]["offset"]] ^= 1
    stamp = path.stat().st_mtime_ns
    path.write_bytes(bytes(raw))
    os.utime(path, ns=(stamp + 10**9, stamp + 10**9))  # a changed file has a new mtime: checked again
    with pytest.raises(InputError, match="checksum mismatch in label"):
        shards.load_shard(path)


def test_a_shard_written_before_the_crcs_is_checked_against_its_sha256(data):
    path = data / "event-00000-of-00001.shard"
    edited_shard(path, lambda h: [a.pop("crc32c") for a in h["arrays"].values()])
    header, arrays = shards.load_shard(path, check_hash=True)
    assert "crc32c" not in header["arrays"]["spikes"] and arrays["spikes"].shape == (16, 9, SIZE, SIZE)
    raw = bytearray(path.read_bytes())
    raw[-1] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(InputError, match="shard checksum mismatch in payload"):
        shards.load_shard(path)


def test_header_fields_of_the_wrong_type_are_named(data):
    path = data / "event-00000-of-00001.shard"
    edited_shard(path, lambda h: h.update(stats={"spikes": "big"}))
    with pytest.raises(InputError, match="statistics of 'spikes'"):
        shards.open_dataset(data)
    edited_shard(path, lambda h: h.update(count="16"))
    with pytest.raises(InputError, match="field 'count' is '16', expected a int"):
        shards.open_dataset(data)


def test_encode_shard_refuses_what_a_reader_would(tmp_path):
    with pytest.raises(ValueError, match="cannot hold dtype '|O'"):
        shards.encode_shard({}, {"x": np.array([object()])})


# ---------------------------------------------------------------- dataset folders


def test_a_folder_of_another_dataset_is_refused_unless_overwrite(data):
    path = data / "event-00000-of-00001.shard"
    before = _digest(path)
    for kw, why in [({"seed": 1}, "seed 0, not 1"), ({"n": 32}, "n_total 16, not 32"),
                    ({"num_shards": 2, "shards": [1]}, "num_shards 1, not 2"),
                    ({"cfg": registry.data_config("event", "cpu", input_size=64)}, "another data config")]:
        args = {"n": 16, "seed": 0, "cfg": CFG, **kw}
        with pytest.raises(InputError, match=f"{path}: holds a shard of another dataset .{why}.*--overwrite"):
            shards.write_dataset(data, "event", args.pop("cfg"), progress=False, **args)
        assert _digest(path) == before and sorted(p.name for p in data.iterdir()) == [path.name]
    with pytest.raises(InputError, match="holds a shard of another dataset .kind 'event', not 'frame'"):
        shards.write_dataset(data, "frame", registry.data_config("frame", "cpu"), n=16, seed=0, progress=False)
    # The same dataset again: kept as it is (nothing rendered).
    assert shards.write_dataset(data, "event", CFG, n=16, seed=0, progress=False) == [path]
    assert _digest(path) == before


def test_overwrite_replaces_the_other_dataset(tmp_path):
    from rgbde.learn import frame_samples as fs

    folder = tmp_path / "data"
    folder.mkdir()
    old = synthetic_shard(folder)  # an event dataset
    cfg = fs.FrameDataConfig(input_size=32)
    with pytest.raises(InputError, match="kind 'event', not 'frame'"):
        shards.write_dataset(folder, "frame", cfg, n=1, seed=2, progress=False)
    paths = shards.write_dataset(folder, "frame", cfg, n=1, seed=2, progress=False, overwrite=True)
    assert not old.exists() and sorted(folder.iterdir()) == paths
    assert shards.open_dataset(folder).seed == 2


# ---------------------------------------------------------------- weights


@pytest.fixture()
def weights(tmp_path):
    torch.manual_seed(0)
    net = registry.make_network("event", SIZE)
    net.fit_normalisation({}, {"spikes": {"max_abs": 12.5}})
    path = save_weights(tmp_path / "event.safetensors", net.eval(), training_metadata("event", CFG, net, epoch=1))
    return path, net


def _flip_tensor_byte(path):
    raw = bytearray(Path(path).read_bytes())
    raw[-100] ^= 0x04
    Path(path).write_bytes(bytes(raw))


def test_weights_with_flipped_bytes_are_refused_and_validate_exits_2(weights, capsys):
    from rgbde.cli.main import main

    path, _ = weights
    assert len(read_metadata(path)["tensors_sha256"]) == 64
    load_weights(path, kind="event")
    _flip_tensor_byte(path)
    before = _digest(path)
    with pytest.raises(InputError, match=r"event.safetensors: weights checksum mismatch"):
        load_weights(path, kind="event")
    assert main(["validate", "event", "--weights", str(path), "--samples", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"rgbde validate: error: {path}: weights checksum mismatch")
    assert _digest(path) == before


def test_nan_or_inf_weights_are_refused(weights, tmp_path):
    path, net = weights
    with torch.no_grad():
        net.fc2.bias[3] = float("nan")
    bad = save_weights(tmp_path / "nan.safetensors", net, read_metadata(path))  # a valid hash of NaN weights
    with pytest.raises(InputError, match=r"nan.safetensors: tensor fc2.bias holds NaN or infinite values"):
        load_weights(bad)
    with torch.no_grad():
        net.fc2.bias[3] = float("inf")
    save_weights(bad, net, read_metadata(path))
    with pytest.raises(InputError, match="fc2.bias holds NaN or infinite"):
        load_weights(bad)


@pytest.mark.parametrize("kind", ["event", "frame"])
def test_the_shipped_weights_carry_their_tensor_hash(kind):
    meta = read_metadata(shipped_path(kind))
    assert len(meta["tensors_sha256"]) == 64
    model, _ = load_weights(shipped_path(kind), kind=kind, test_time=False)
    assert all(bool(torch.isfinite(p).all()) for p in model.state_dict().values() if p.is_floating_point())
