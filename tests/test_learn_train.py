"""Training: exact resume, overfitting a small set, DDP with gloo, config errors."""

import json
import os
import socket
import warnings

import numpy as np
import pytest
import torch

from rgbde.errors import InputError
from rgbde.learn import registry, shards
from rgbde.learn.checkpoint import load_checkpoint, save_checkpoint
from rgbde.learn.train import TrainConfig, cpu_has_native_bf16, epoch_order, rank_batches, train, train_config

SIZE = 48


def synthetic_dataset(folder, n=48, seed=0, num_shards=2):
    """A dataset of random spike tensors whose label is a fixed linear function of them (no rendering)."""
    cfg = registry.data_config("event", "cpu", input_size=SIZE)
    rng = np.random.default_rng(seed)
    spikes = rng.normal(0, 2, (n, 9, SIZE, SIZE)).astype(np.float16)
    W = np.random.default_rng(99).normal(size=(6, 9))
    label = np.tanh(spikes.astype(np.float32).mean(axis=(2, 3)) @ W.T).astype(np.float32)
    for k in range(num_shards):
        a, b = shards.shard_range(n, k, num_shards)
        header = shards.dataset_header("event", cfg, n=n, seed=seed, shard=k, num_shards=num_shards)
        arrays = {"spikes": spikes[a:b], "label": label[a:b]}
        header["stats"] = shards._stats(arrays)
        (folder / shards.shard_name("event", k, num_shards)).write_bytes(shards.encode_shard(header, arrays))
    return folder


def tiny_config(**kw):
    values = dict(data_scale="cpu", input_size=SIZE, epochs=2, batch_size=8, lr_step_epochs=1, threads=1,
                  normalisation_samples=16)
    values.update(kw)
    return TrainConfig(**values)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("data"))


def _state(path):
    return load_checkpoint(path / "last.pt")


def test_two_epochs_equal_one_plus_resume_plus_one(data, tmp_path):
    cfg = tiny_config()
    straight = train("event", cfg, out=tmp_path / "a", data=data, progress=False)
    seen = []  # train() hands the log rows to after_epoch and draws nothing itself
    first = train("event", cfg, out=tmp_path / "b", data=data, progress=False, stop_after_epochs=1,
                  after_epoch=lambda rows: seen.append([r["epoch"] for r in rows]))
    assert first.epochs_done == 1
    second = train("event", cfg, out=tmp_path / "b", data=data, progress=False,
                   after_epoch=lambda rows: seen.append([r["epoch"] for r in rows]))
    assert second.epochs_done == 2
    assert seen == [[1], [1, 2]]
    assert not (tmp_path / "b" / "loss.png").exists()
    sa, sb = _state(tmp_path / "a"), _state(tmp_path / "b")
    for k, v in sa["model"].items():
        torch.testing.assert_close(sb["model"][k], v, atol=1e-6, rtol=0)
    for ra, rb in zip(straight.rows, second.rows):
        assert abs(ra["train_loss"] - rb["train_loss"]) < 1e-6 and abs(ra["val_loss"] - rb["val_loss"]) < 1e-6
    assert sb["optimiser"]["param_groups"][0]["lr"] == pytest.approx(1e-3 * 0.3 ** 2)
    for name in ("log.csv", "best.pt", "best.safetensors", "run.json"):
        assert (tmp_path / "b" / name).is_file()
    from rgbde.cli.cmd_train import loss_png_writer  # what `rgbde train` passes as after_epoch

    loss_png_writer("event", cfg, tmp_path / "b")(second.rows)
    assert (tmp_path / "b" / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len((tmp_path / "b" / "log.csv").read_text().strip().splitlines()) == 3
    # A finished run called again does nothing more.
    assert train("event", cfg, out=tmp_path / "b", data=data, progress=False).epochs_done == 2
    # A run of 1 epoch extended to 2 equals 2 straight.
    train("event", tiny_config(epochs=1), out=tmp_path / "c", data=data, progress=False)
    train("event", cfg, out=tmp_path / "c", data=data, progress=False)
    for k, v in sa["model"].items():
        torch.testing.assert_close(_state(tmp_path / "c")["model"][k], v, atol=1e-6, rtol=0)


def test_training_on_two_folders_sees_both(data, tmp_path):
    (tmp_path / "second").mkdir()
    second = synthetic_dataset(tmp_path / "second", n=40, seed=1)
    res = train("event", tiny_config(epochs=1, val_fraction=0.25), out=tmp_path / "run", data=[data, second],
                progress=False)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["data"] == [str(data.resolve()), str(second.resolve())]
    # 88 samples; the last 20 (whole background groups of 10) are held out, all from the second folder.
    assert run["train_samples"] == 68 and res.epochs_done == 1


def test_resume_refuses_other_data_but_not_a_moved_folder(data, tmp_path):
    (tmp_path / "second").mkdir()
    second = synthetic_dataset(tmp_path / "second", n=40, seed=1)
    cfg = tiny_config(epochs=2, val_fraction=0.25)
    train("event", cfg, out=tmp_path / "run", data=[data, second], progress=False, stop_after_epochs=1)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["datasets"] == [{"seed": 0, "n_total": 48, "samples": 48}, {"seed": 1, "n_total": 40, "samples": 40}]
    for other in ([second, data], [data], [second]):
        with pytest.raises(InputError, match="other data"):
            train("event", cfg, out=tmp_path / "run", data=other, progress=False)
    # The same samples from a moved folder continue the run.
    moved = second.rename(tmp_path / "moved")
    assert train("event", cfg, out=tmp_path / "run", data=[data, moved], progress=False).epochs_done == 2


def test_resume_refuses_another_config(data, tmp_path):
    train("event", tiny_config(epochs=1), out=tmp_path, data=data, progress=False)
    with pytest.raises(InputError, match="different"):
        train("event", tiny_config(epochs=1, batch_size=4), out=tmp_path, data=data, progress=False)
    # speed-only keys may change
    assert train("event", tiny_config(epochs=1, threads=2), out=tmp_path, data=data, progress=False).epochs_done == 1


def test_event_net_overfits_a_small_fixed_set():
    from rgbde.learn import event_samples as es
    from rgbde.learn.context import default_context
    from rgbde.learn.event_net import EventNet

    cfg = es.EventDataConfig(input_size=SIZE, max_renders=12)
    ctx = default_context()
    samples = [es.generate_event_sample(np.random.default_rng(i), cfg, ctx) for i in range(12)]
    x = torch.from_numpy(np.stack([s["spikes"] for s in samples]).astype(np.float32))
    y = torch.from_numpy(np.stack([s["label"] for s in samples]))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # oversubscribed intra-op threads are many times slower on a shared machine
    torch.manual_seed(0)
    net = EventNet(SIZE, dropout=0.0)
    net.fit_normalisation({"spikes": x.numpy()})
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    losses = []
    for _ in range(100):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(net(x), y)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    torch.set_num_threads(threads)
    assert losses[-1] < 0.1 * losses[0]


def _ddp_worker(rank, world, port, data, out, result):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    import torch.distributed as dist

    torch.set_num_threads(1)
    res = train("event", tiny_config(epochs=1), out=out, data=data, progress=False)
    state = load_checkpoint(out / "last.pt") if rank == 0 else None
    dist.barrier()
    with open(result / f"rank{rank}.json", "w") as f:
        json.dump({"epochs": res.epochs_done, "loss": res.rows[-1]["train_loss"],
                   "checksum": None if state is None else float(sum(v.double().sum() for v in state["model"].values()
                                                                     if v.is_floating_point()))}, f)
    dist.destroy_process_group()


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_gloo_two_processes(data, tmp_path):
    import torch.multiprocessing as mp

    out, result = tmp_path / "run", tmp_path / "result"
    result.mkdir()
    mp.spawn(_ddp_worker, args=(2, _free_port(), data, out, result), nprocs=2, join=True)
    r0 = json.loads((result / "rank0.json").read_text())
    r1 = json.loads((result / "rank1.json").read_text())
    assert r0["epochs"] == r1["epochs"] == 1
    assert r0["loss"] == pytest.approx(r1["loss"])  # all-reduced
    assert np.isfinite(r0["checksum"])
    assert (out / "rng-rank0-epoch1.pt").is_file() and (out / "rng-rank1-epoch1.pt").is_file()
    assert (out / "best.safetensors").is_file()


def test_batches_split_over_ranks():
    b0 = rank_batches(40, 3, 0, 8, 0, 2)
    b1 = rank_batches(40, 3, 0, 8, 1, 2)
    seen = np.concatenate([np.concatenate([a, b]) for a, b in zip(b0, b1)])
    np.testing.assert_array_equal(np.sort(seen), np.arange(40))
    assert not np.array_equal(epoch_order(40, 3, 0), epoch_order(40, 3, 1))
    np.testing.assert_array_equal(epoch_order(40, 3, 1), epoch_order(40, 3, 1))


def test_config_errors(tmp_path, data):
    assert train_config("paper") == TrainConfig()
    c = train_config("cpu")
    assert c.data_scale == "cpu" and c.batch_size == 64
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"base": "cpu", "epochs": 3}))
    assert train_config(p).epochs == 3
    p.write_text(json.dumps({"base": "cpu", "epoch": 3}))
    with pytest.raises(InputError, match="unknown keys.*epoch"):
        train_config(p)
    p.write_text("{not json")
    with pytest.raises(InputError, match="JSON"):
        train_config(p)
    with pytest.raises(InputError, match="no such config"):
        train_config(tmp_path / "missing.json")
    with pytest.raises(InputError, match="unknown keys"):
        train_config("cpu", learning_rate=1.0)
    # A dataset made for another input size.
    with pytest.raises(InputError, match="different data config"):
        train("event", tiny_config(input_size=64), out=tmp_path / "r", data=data, progress=False)


def test_on_the_fly_training_runs_and_resumes_only_on_the_same_samples(data, tmp_path):
    cfg = tiny_config(epochs=2, batch_size=4, val_fraction=0.5)
    res = train("event", cfg, out=tmp_path, on_the_fly=8, progress=False, stop_after_epochs=1)
    assert res.epochs_done == 1 and np.isfinite(res.rows[0]["val_loss"])
    # Another on-the-fly size is another sample set; so is a folder of shards.
    with pytest.raises(InputError, match="other data"):
        train("event", cfg, out=tmp_path, on_the_fly=12, progress=False)
    with pytest.raises(InputError, match="other data"):
        train("event", cfg, out=tmp_path, data=data, progress=False)
    assert train("event", cfg, out=tmp_path, on_the_fly=8, progress=False).epochs_done == 2


def test_warm_start_from_weights_keeps_their_normalisation(data, tmp_path, capsys):
    """``init_weights`` fine-tunes a weights file: training starts from its tensors and keeps its tensor_max."""
    from rgbde.learn.weights import load_weights

    base = train("event", tiny_config(epochs=1), out=tmp_path / "base", data=data, progress=False)
    assert base.epochs_done == 1
    weights = tmp_path / "base" / "best.safetensors"
    start, _ = load_weights(weights)
    # lr ~ 0: one epoch of fine-tuning leaves the weights where they started (batch-norm stats aside).
    tuned = train("event", tiny_config(epochs=1, lr=1e-12, init_weights=str(weights)), out=tmp_path / "ft",
                  data=data, progress=False)
    assert tuned.epochs_done == 1
    end = _state(tmp_path / "ft")["model"]
    for k, v in start.state_dict().items():
        if "running" in k or "num_batches" in k:
            continue
        torch.testing.assert_close(end[k].float(), v.float(), atol=1e-6, rtol=0)
    assert float(end["tensor_max"]) == pytest.approx(float(start.tensor_max))
    # At the config's lr the same epoch moves every trained parameter: train() steps the optimiser.
    train("event", tiny_config(epochs=1, init_weights=str(weights)), out=tmp_path / "ft2", data=data, progress=False)
    moved = _state(tmp_path / "ft2")["model"]
    params = [k for k, _ in start.named_parameters()]
    assert len(params) > 10
    changes = {k: float((moved[k].float() - start.state_dict()[k].float()).abs().max()) for k in params}
    assert min(changes.values()) > 1e-4, sorted(changes.items(), key=lambda kv: kv[1])[:3]
    from rgbde.cli.main import main

    assert main(["train", "event", "--data", str(data), "--out", str(tmp_path / "bad"),
                 "--init", str(tmp_path / "missing.safetensors")]) == 2
    err = capsys.readouterr().err
    assert "missing.safetensors" in err and "no such weights file" in err


def test_mirror_augmented_training_resumes_exactly(data, tmp_path):
    cfg = tiny_config(mirror_prob=0.5)
    train("event", cfg, out=tmp_path / "a", data=data, progress=False)
    train("event", cfg, out=tmp_path / "b", data=data, progress=False, stop_after_epochs=1)
    train("event", cfg, out=tmp_path / "b", data=data, progress=False)
    plain = train("event", tiny_config(), out=tmp_path / "c", data=data, progress=False)
    sa, sb = _state(tmp_path / "a"), _state(tmp_path / "b")
    for k, v in sa["model"].items():
        torch.testing.assert_close(sb["model"][k], v, atol=1e-6, rtol=0)
    assert sa["rows"][0]["train_loss"] != pytest.approx(plain.rows[0]["train_loss"], rel=1e-6)  # it did augment
    with pytest.raises(InputError, match="mirror_prob"):
        tiny_config(mirror_prob=1.5)


def test_dihedral_augmented_norm_loss_training_resumes_exactly_and_validates_with_its_loss(data, tmp_path):
    from rgbde.learn.losses import per_sample_loss
    from rgbde.learn.train import ArrayDataset, _split
    from rgbde.learn.weights import load_weights

    cfg = tiny_config(dihedral=True, loss="norm", epochs=2)
    train("event", cfg, out=tmp_path / "a", data=data, progress=False)
    train("event", cfg, out=tmp_path / "b", data=data, progress=False, stop_after_epochs=1)
    res = train("event", cfg, out=tmp_path / "b", data=data, progress=False)
    sa, sb = _state(tmp_path / "a"), _state(tmp_path / "b")
    for k, v in sa["model"].items():
        torch.testing.assert_close(sb["model"][k], v, atol=1e-6, rtol=0)
    mse = train("event", tiny_config(dihedral=True, epochs=2), out=tmp_path / "c", data=data, progress=False)
    assert res.rows[0]["train_loss"] != pytest.approx(mse.rows[0]["train_loss"], rel=1e-3)
    # The logged validation loss is the norm loss of the best weights on the held-out samples.
    source = shards.open_datasets([data], kind="event")
    _, val_idx = _split(len(source), cfg.val_fraction, registry.kind_spec("event").samples_per_background)
    items = [ArrayDataset(source, val_idx, ("spikes",))[i] for i in range(len(val_idx))]
    model, meta = load_weights(tmp_path / "b" / "best.safetensors", kind="event")
    with torch.no_grad():
        pred = model(torch.stack([x for x, _ in items]))
    got = float(per_sample_loss("norm", pred.float(), torch.stack([y for _, y in items])).mean())
    best = min(r["val_loss"] for r in res.rows)
    assert got == pytest.approx(best, rel=2e-2)  # the file holds float16 weights
    with pytest.raises(InputError, match="dihedral"):
        tiny_config(dihedral=True, mirror_prob=0.5)
    with pytest.raises(InputError, match="loss"):
        tiny_config(loss="l1")


def test_precise_bn_recomputes_the_statistics_of_the_final_weights(data, tmp_path, capsys):
    """Corrupted running statistics are replaced by the average over training batches (the CLI too)."""
    from rgbde.cli.main import main
    from rgbde.learn.precise_bn import batch_norm_layers, recompute_bn_stats, subset_batches
    from rgbde.learn.train import ArrayDataset
    from rgbde.learn.shards import open_dataset
    from rgbde.learn.weights import load_weights, save_weights

    train("event", tiny_config(epochs=1), out=tmp_path / "run", data=data, progress=False)
    model, meta = load_weights(tmp_path / "run" / "best.safetensors")
    source = open_dataset(data, kind="event")
    ds = ArrayDataset(source, np.arange(len(source)), ("spikes",))
    x = torch.stack([ds[i][0] for i in range(len(ds))])
    # The truth: with every sample in one pass, each BN layer's cumulative mean is the batch mean.
    recompute_bn_stats(model, [(x,)])
    ref = [m.running_mean.clone() for m in batch_norm_layers(model)]
    for m in batch_norm_layers(model):
        m.running_mean.fill_(5.0)
        m.running_var.fill_(1e-3)
    save_weights(tmp_path / "broken.safetensors", model, meta)
    seen = recompute_bn_stats(model, subset_batches(ds, 48, 48, seed=0, epoch=0))
    assert seen == 48
    for m, r in zip(batch_norm_layers(model), ref):
        torch.testing.assert_close(m.running_mean, r, atol=1e-5, rtol=1e-4)
        assert m.momentum == 0.1  # restored
    assert main(["precise-bn", "event", "--weights", str(tmp_path / "broken.safetensors"), "--data", str(data),
                 "--samples", "40", "--out", str(tmp_path / "fixed.safetensors")]) == 0
    fixed, fixed_meta = load_weights(tmp_path / "fixed.safetensors")
    assert fixed_meta["precise_bn"]["samples"] > 0
    assert all(float(m.running_var.min()) > 1e-3 for m in batch_norm_layers(fixed))
    capsys.readouterr()


def test_shipped_training_configs_load():
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "configs"
    files = sorted(folder.glob("*.json"))
    assert files
    for f in files:
        cfg = train_config(f)
        assert cfg.data_scale in ("cpu", "cpu-real") and cfg.threads == 1


@pytest.mark.filterwarnings("ignore:precision bf16 on a CPU without native bfloat16")  # tested on its own below
def test_bf16_training_learns_resumes_exactly_and_validates_in_float32(data, tmp_path):
    """Mixed precision: the same schedule, exact resume, a differing (bf16) path, float32 weights."""
    cfg = tiny_config(precision="bf16", epochs=3, lr_step_epochs=3)
    straight = train("event", cfg, out=tmp_path / "a", data=data, progress=False)
    train("event", cfg, out=tmp_path / "b", data=data, progress=False, stop_after_epochs=1)
    train("event", cfg, out=tmp_path / "b", data=data, progress=False)
    sa, sb = _state(tmp_path / "a"), _state(tmp_path / "b")
    for k, v in sa["model"].items():
        assert v.dtype != torch.bfloat16
        torch.testing.assert_close(sb["model"][k], v, atol=1e-6, rtol=0)
    fp32 = train("event", tiny_config(epochs=3, lr_step_epochs=3), out=tmp_path / "c", data=data, progress=False)
    # Rounded products: not the float32 run, but close to it.
    assert straight.rows[0]["train_loss"] != fp32.rows[0]["train_loss"]
    assert straight.rows[0]["train_loss"] == pytest.approx(fp32.rows[0]["train_loss"], rel=0.05)
    # A run started in one precision does not resume in the other.
    with pytest.raises(InputError, match="different"):
        train("event", tiny_config(epochs=4, lr_step_epochs=3), out=tmp_path / "a", data=data, progress=False)
    with pytest.raises(InputError, match="precision"):
        tiny_config(precision="fp16")


AMX_CPUINFO = """processor\t: 0
vendor_id\t: GenuineIntel
flags\t\t: fpu sse sse2 avx2 avx512f avx512_bf16 amx_bf16 amx_tile
"""


def test_native_bf16_is_read_from_the_cpu_flags():
    """AMX or AVX-512 BF16 counts as native; AVX2 alone does not; no x86 flag list: unknown."""
    assert cpu_has_native_bf16(AMX_CPUINFO) is True
    assert cpu_has_native_bf16(AMX_CPUINFO.replace(" avx512_bf16 amx_bf16", "")) is False
    assert cpu_has_native_bf16(AMX_CPUINFO.replace(" avx512_bf16", "")) is True  # AMX alone
    assert cpu_has_native_bf16("processor : 0\nFeatures : fp asimd bf16\n") is None  # an ARM CPU
    assert cpu_has_native_bf16("") is None


def test_bf16_training_warns_on_a_cpu_without_native_bf16(data, tmp_path, monkeypatch):
    """Emulated bf16 is several times slower than fp32: training says so and names the way out."""
    import rgbde.learn.train as train_mod

    monkeypatch.setattr(train_mod, "cpu_has_native_bf16", lambda cpuinfo=None: False)
    with pytest.warns(RuntimeWarning, match="--precision fp32"):
        train("event", tiny_config(precision="bf16", epochs=1), out=tmp_path / "slow", data=data, progress=False)
    monkeypatch.setattr(train_mod, "cpu_has_native_bf16", lambda cpuinfo=None: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        train("event", tiny_config(precision="bf16", epochs=1), out=tmp_path / "native", data=data, progress=False)
    monkeypatch.setattr(train_mod, "cpu_has_native_bf16", lambda cpuinfo=None: False)
    with warnings.catch_warnings():  # fp32 never warns
        warnings.simplefilter("error", RuntimeWarning)
        train("event", tiny_config(epochs=1), out=tmp_path / "fp32", data=data, progress=False)


def test_event_net_overfits_under_bf16_autocast(data):
    """The bf16 forward pass still drives the loss on a small fixed set far down (float32 weights)."""
    from rgbde.learn.event_net import EventNet
    from rgbde.learn.train import ArrayDataset

    source = shards.open_dataset(data, kind="event")
    ds = ArrayDataset(source, np.arange(16), ("spikes",))
    x = torch.stack([ds[i][0] for i in range(len(ds))])
    y = torch.stack([ds[i][1] for i in range(len(ds))])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = EventNet(SIZE, dropout=0.0)
    net.fit_normalisation({"spikes": x.numpy()}, source.stats)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    losses = []
    for _ in range(200):  # float32 reaches the same loss (0.013 from 0.23) in these 200 steps
        opt.zero_grad()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            prediction = net(x)
        assert prediction.dtype == torch.bfloat16
        loss = torch.nn.functional.mse_loss(prediction.float(), y)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    torch.set_num_threads(threads)
    assert all(p.dtype == torch.float32 for p in net.parameters())
    # bf16 rounding slows the last steps by how much depends on the CPU: below 0.023 with AMX (Intel), 0.040
    # without native bf16 (an AMD EPYC without AVX-512). A forward pass that does not learn stays near 0.23.
    assert losses[-1] < 0.25 * losses[0]
    assert np.mean(losses[-20:]) < 0.3 * np.mean(losses[:20])


def test_dropout_key_sets_every_dropout_layer_and_is_part_of_the_run(data, tmp_path, monkeypatch):
    """``dropout`` overrides the networks' 0.3 for a run (train mode becomes deterministic at 0)."""
    import torch.nn.functional as F

    from rgbde.learn.event_net import EventNet
    from rgbde.learn.train import set_dropout

    net = EventNet(input_size=SIZE).train()
    x = torch.rand(4, 9, SIZE, SIZE)
    torch.manual_seed(0)
    assert not torch.equal(net(x), net(x))  # the paper's 0.3: two passes differ
    assert set_dropout(net, 0.0) == 5  # four fire blocks and the FC layer
    assert torch.equal(net(x), net(x))

    used = []  # the probability every dropout layer runs with during training
    real_dropout = F.dropout
    monkeypatch.setattr(F, "dropout", lambda x, p=0.5, training=True, inplace=False:
                        used.append(p) or real_dropout(x, p, training, inplace))
    train("event", tiny_config(epochs=1), out=tmp_path / "default", data=data, progress=False)
    assert used and set(used) == {0.3}
    used.clear()
    run = train("event", tiny_config(epochs=1, dropout=0.0), out=tmp_path / "run", data=data, progress=False)
    assert run.epochs_done == 1
    assert used and set(used) == {0.0}
    assert _state(tmp_path / "run")["run"]["train_config"]["dropout"] == 0.0
    with pytest.raises(InputError, match="train_config"):
        train("event", tiny_config(epochs=2, dropout=0.1), out=tmp_path / "run", data=data, progress=False)
    with pytest.raises(InputError, match="dropout"):
        tiny_config(dropout=1.5)


def test_warm_start_and_precise_bn_use_the_bare_net_of_a_flip_averaged_file(data, tmp_path, capsys):
    """``--init`` and ``precise-bn`` read a file with ``test_time`` as its bare net; the new run's weights are bare,
    the precise-bn copy keeps the file's mode."""
    from rgbde.cli.main import main
    from rgbde.learn.test_time import FlipAveraged
    from rgbde.learn.weights import load_weights, read_metadata

    train("event", tiny_config(epochs=1), out=tmp_path / "base", data=data, progress=False)
    flip4 = tmp_path / "flip4.safetensors"
    assert main(["test-time", "event", "--weights", str(tmp_path / "base" / "best.safetensors"), "--mode", "flip4",
                 "--out", str(flip4)]) == 0
    tuned = train("event", tiny_config(epochs=1, init_weights=str(flip4)), out=tmp_path / "ft", data=data,
                  progress=False)
    assert tuned.epochs_done == 1
    assert "test_time" not in read_metadata(tmp_path / "ft" / "best.safetensors")
    assert not isinstance(load_weights(tmp_path / "ft" / "best.safetensors")[0], FlipAveraged)
    assert main(["precise-bn", "event", "--weights", str(flip4), "--data", str(data), "--samples", "16",
                 "--out", str(tmp_path / "bn.safetensors")]) == 0
    assert read_metadata(tmp_path / "bn.safetensors")["test_time"] == "flip4"
    assert isinstance(load_weights(tmp_path / "bn.safetensors")[0], FlipAveraged)
    capsys.readouterr()


def test_a_damaged_checkpoint_is_named_and_left_alone(data, tmp_path):
    """A run whose last.pt cannot be read: an InputError naming it (restore or move it), the file untouched."""
    run = tmp_path / "run"
    run.mkdir()
    junk = bytes(np.random.default_rng(3).integers(0, 256, 3000, dtype=np.uint8))
    (run / "last.pt").write_bytes(junk)
    with pytest.raises(InputError, match="last.pt: cannot be read as a training checkpoint"):
        train("event", tiny_config(epochs=1), out=run, data=data, progress=False)
    assert (run / "last.pt").read_bytes() == junk
    save_checkpoint(run / "last.pt", {"something": 1})
    with pytest.raises(InputError, match="last.pt: is not an rgbde training checkpoint"):
        train("event", tiny_config(epochs=1), out=run, data=data, progress=False)


def test_every_epoch_steps_the_optimiser(data, tmp_path):
    """Training moves every convolution and linear weight: the same run at a learning rate of 1e-12 (same
    initial weights, batches and dropout draws) ends elsewhere. A loop that forgot ``optimiser.step()``
    would leave both runs on their identical initial weights."""
    for name, lr in (("moved", 1e-3), ("still", 1e-12)):
        train("event", tiny_config(epochs=1, lr=lr, precise_bn_samples=0), out=tmp_path / name, data=data,
              progress=False)
    moved, still = _state(tmp_path / "moved")["model"], _state(tmp_path / "still")["model"]
    weights = [k for k, v in moved.items() if k.endswith(".weight") and v.dim() > 1]
    assert len(weights) >= 5
    for k in weights:
        assert (moved[k] - still[k]).abs().max() > 1e-5, k
