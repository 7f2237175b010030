"""Training of either network (``rgbde train event|frame``): the paper's schedule, exact resume, DDP.

The paper's schedule: Adam, lr 1e-3, batch 256, 40 epochs, lr x 0.3 every 8
epochs, MSE on the normalised delta. Every epoch ends with a validation pass,
a row of ``log.csv``, ``last.pt`` (everything needed to
continue: model, optimiser, scheduler, epoch, every RNG state) and, when the
validation loss improves, ``best.pt`` and ``best.safetensors`` (the shippable
weights), then ``after_epoch(rows)`` (``rgbde train`` draws ``loss.png``
there). The ``.pt`` files hold no pickle (``rgbde.learn.checkpoint``:
safetensors and JSON, checksummed); a pickled one is refused. All files are
written atomically. Running the same command again after a kill continues
from ``last.pt`` exactly as if never stopped: the batch order of epoch ``e``
depends only on ``(seed, e)``, dropout draws come from the saved torch RNG
state.

Multi-process: launch with ``torchrun --nproc_per_node=P -m rgbde.cli.main train ...``
(the ``rgbde train`` arguments); each process takes every
P-th sample of the epoch's permutation and a batch of ``batch_size // P``;
gradients are averaged by ``DistributedDataParallel`` (gloo on CPU, NCCL on
CUDA). Rank 0 writes the files; each rank keeps its own RNG state file
(``rng-rankR-epochE.pt``).

Mixed precision (``precision: "bf16"``): the training forward pass runs under
``torch.autocast`` in bfloat16 (convolutions and matrix products; batch norm,
the loss, the weights and Adam's state stay float32). On a CPU with AMX
(Sapphire Rapids and later) a training step of either cpu-scale net is about
1.8x faster (``rgbde bench train``, docs/training.md); validation always runs
in float32, so its figures compare across precisions.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
import warnings
from dataclasses import dataclass
from typing import Callable
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.io.atomic import atomic_write_path
from rgbde.learn import registry
from rgbde.learn.augment import dihedral_batch, dihedral_choices, mirror_batch, mirror_flags
from rgbde.learn.checkpoint import load_checkpoint, save_checkpoint
from rgbde.learn.distributed import Dist, init_distributed
from rgbde.learn.losses import per_sample_loss
from rgbde.learn.precise_bn import recompute_bn_stats, subset_batches
# The configuration and the data of a run live in their own modules; their names stay importable from here.
from rgbde.learn.train_config import (  # noqa: F401
    LEGACY_KEYS,
    NATIVE_BF16_FLAGS,
    PRECISIONS,
    RUNTIME_KEYS,
    TRAIN_PRESETS,
    TrainConfig,
    cpu_has_native_bf16,
    run_data_config,
    train_config,
)
from rgbde.learn.train_data import ArrayDataset, OnTheFlySource, epoch_order, rank_batches  # noqa: F401
from rgbde.learn.train_data import split_indices as _split  # the old name


def set_dropout(model, p: float) -> int:
    """Set the probability of every dropout layer of ``model`` (a torch module) to ``p``; returns how many.

    Layers a network built as identities (dropout 0 at construction) stay identities.
    """
    import torch

    kinds = (torch.nn.Dropout, torch.nn.Dropout1d, torch.nn.Dropout2d, torch.nn.Dropout3d)
    layers = [m for m in model.modules() if isinstance(m, kinds)]
    for m in layers:
        m.p = float(p)
    return len(layers)


# ---------------------------------------------------------------- data


# ---------------------------------------------------------------- distributed


# ---------------------------------------------------------------- files


def _rng_path(out: Path, rank: int, epoch: int) -> Path:
    return out / f"rng-rank{rank}-epoch{epoch}.pt"


def _rng_state() -> dict:
    import torch

    return {"torch": torch.get_rng_state()}


def _set_rng_state(state: dict) -> None:
    import torch

    torch.set_rng_state(state["torch"])


LOG_FIELDS = ("epoch", "lr", "train_loss", "val_loss", "val_trans_err_mm", "val_rot_err_deg", "epoch_seconds",
              "train_samples_per_s")


def _write_log(path: Path, rows: list[dict]) -> None:
    with atomic_write_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            w.writeheader()
            for r in rows:
                w.writerow({k: r[k] for k in LOG_FIELDS})


# ---------------------------------------------------------------- the run


@dataclass
class RunResult:
    epochs_done: int
    best_val_loss: float
    rows: list[dict]
    out: Path


def _evaluate(model, loader, spec, device, channels_last, dist_: Dist, loss: str = "mse"):
    import torch

    model.eval()
    preds, labels = [], []
    with torch.no_grad():
        for batch in loader:
            *inputs, label = batch
            inputs = [_to(x, device, channels_last) for x in inputs]
            preds.append(model(*inputs).float().cpu())
            labels.append(label)
    pred = torch.cat(preds) if preds else torch.zeros(0, 6)
    label = torch.cat(labels) if labels else torch.zeros(0, 6)
    total = torch.tensor([float(per_sample_loss(loss, pred, label).sum()), float(pred.shape[0])],
                         dtype=torch.float64)
    from rgbde.learn.metrics import delta_errors

    t_mm, r_deg = delta_errors(pred.numpy(), label.numpy(), spec.trans_range_m, spec.rot_range_rad)
    errs = torch.tensor([t_mm.sum(), r_deg.sum()], dtype=torch.float64)
    if dist_.world > 1:
        import torch.distributed as dist

        dist.all_reduce(total)
        dist.all_reduce(errs)
    n = max(total[1].item(), 1.0)
    return total[0].item() / n, errs[0].item() / n, errs[1].item() / n


def _to(x, device, channels_last):
    import torch

    x = x.to(device, non_blocking=True)
    if channels_last and x.dim() == 4:
        x = x.contiguous(memory_format=torch.channels_last)
    return x


def _training_data(kind: str, cfg: TrainConfig, spec, dist_: Dist, *, data, val_data, on_the_fly, object_ref):
    """The run's samples: ``(data folders as a list or None, data config, training source, source stats,
    training set, this rank's validation set)``, every dataset checked against the config and the object."""
    from rgbde.learn.shards import open_dataset, open_datasets

    data_cfg = run_data_config(kind, cfg)
    stats = None
    if on_the_fly:
        source = OnTheFlySource(kind, data_cfg, cfg.seed, on_the_fly, object_ref)
        train_idx = np.arange(int(on_the_fly))
        val_source = OnTheFlySource(kind, data_cfg, cfg.seed + 1_000_003, max(spec.samples_per_background,
                                    int(round(on_the_fly * cfg.val_fraction)) or spec.samples_per_background),
                                    object_ref)
        val_idx = np.arange(len(val_source))
    else:
        if data is None:
            raise InputError("--data", "give a dataset folder or --on-the-fly N")
        data = [data] if isinstance(data, (str, os.PathLike)) else list(data)
        source = open_datasets(data, kind=kind)
        if not cfg.box_width_m and "box_width_m" in source.config:
            # The crop box is the data's (rgbde dataset --crop-width): adopt it.
            data_cfg = dataclasses.replace(data_cfg, box_width_m=source.config["box_width_m"])
        _check_data_config(source.config, data_cfg, data[0])
        stats = source.stats
        if object_ref is not None:
            _check_data_object(source.object, object_ref, data[0])
        if val_data is not None:
            val_source = open_dataset(val_data, kind=kind)
            _check_data_config(val_source.config, data_cfg, val_data)
            if val_source.object != source.object:
                raise InputError(val_data, f"validation samples show object {val_source.object['name']!r}, "
                                           f"the training data {source.object['name']!r}")
            train_idx, val_idx = np.arange(len(source)), np.arange(len(val_source))
        else:
            val_source = source
            train_idx, val_idx = _split(len(source), cfg.val_fraction, spec.samples_per_background)
    val_idx = val_idx[: cfg.max_val_samples]
    val_idx = val_idx[dist_.rank::dist_.world]
    train_set = ArrayDataset(source, train_idx, spec.input_keys)
    val_set = ArrayDataset(val_source, val_idx, spec.input_keys)
    return data, data_cfg, source, stats, train_set, val_set


def train(kind: str, cfg: TrainConfig, *, out: str | os.PathLike, data=None, val_data=None,
          on_the_fly: int | None = None, progress: bool = True, stop_after_epochs: int | None = None,
          dist_: Dist | None = None, object_ref: str | None = None,
          after_epoch: Callable[[list[dict]], None] | None = None) -> RunResult:
    """Train ``kind`` with ``cfg``; files go to ``out``; continues a run found there.

    Args:
        data: dataset folder (``rgbde dataset``), a list of such folders
            trained as one (``shards.open_datasets``), or None with ``on_the_fly``.
        val_data: validation folder; None holds out ``cfg.val_fraction`` of ``data``.
        on_the_fly: instead of ``data``, generate this many training samples
            (seed ``cfg.seed``) inside the DataLoader workers, every epoch anew
            from the same indices (so the same samples each epoch).
        object_ref: the object (``rgbde.assets.load_object`` ref) of the
            on-the-fly samples; with ``data``, if given, it must be the object
            the shards show (the weights record the data's object either way).
        stop_after_epochs: stop after this many epochs *of this call* (tests,
            time-boxed runs); the run stays resumable.
        after_epoch: called on the main process with the log rows so far after
            each epoch's checkpoint and ``log.csv`` are written (``rgbde train``
            draws ``loss.png`` with ``rgbde.viz.plots.loss_curve_plot`` there:
            this module returns data and draws nothing).
    """
    import torch
    from torch.utils.data import DataLoader

    from rgbde.learn import weights as weights_mod
    from rgbde.learn.shards import default_object_identity

    spec = registry.kind_spec(kind)
    dist_ = dist_ or init_distributed()
    out = Path(out)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0"))) if torch.cuda.is_available() \
        else torch.device("cpu")

    # ---- data
    data, data_cfg, source, stats, train_set, val_set = _training_data(
        kind, cfg, spec, dist_, data=data, val_data=val_data, on_the_fly=on_the_fly, object_ref=object_ref)
    # Workers that render (on the fly) must not inherit this process's OpenGL context: spawn them.
    mp_context = "spawn" if (on_the_fly and cfg.num_workers > 0) else None
    val_loader = DataLoader(val_set, batch_size=max(1, cfg.batch_size // dist_.world), shuffle=False,
                            num_workers=cfg.num_workers, multiprocessing_context=mp_context)

    # ---- model, optimiser, schedule
    torch.manual_seed(cfg.seed * 1000 + 0)  # identical initial weights on every rank
    if cfg.init_weights:
        # Fine-tuning keeps the weights' own normalisation buffers: refitting
        # them would change what every trained filter sees.
        model, _ = weights_mod.load_weights(cfg.init_weights, kind=kind, input_size=data_cfg.input_size,
                                            test_time=False)
        model.train()
    else:
        model = registry.make_network(kind, data_cfg.input_size)
    if hasattr(model, "fit_normalisation") and not cfg.init_weights:
        n_fit = min(cfg.normalisation_samples, len(train_set))
        fit_idx = epoch_order(len(train_set), cfg.seed, 2**31 - 1)[:n_fit]  # its own stream
        items = [train_set[int(i)] for i in fit_idx]
        batch = {k: np.stack([it[j].numpy() for it in items]) for j, k in enumerate(spec.input_keys)}
        if stats is None and kind == "event":  # on the fly: the largest voxel of the subset
            stats = {"spikes": {"max_abs": float(np.abs(batch["spikes"]).max())}}
        model.fit_normalisation(batch, stats)
    if cfg.dropout is not None:
        set_dropout(model, cfg.dropout)
    model.to(device)
    if cfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.StepLR(optimiser, step_size=cfg.lr_step_epochs, gamma=cfg.lr_gamma)
    torch.manual_seed(cfg.seed * 1000 + 1 + dist_.rank)  # dropout draws differ per rank

    # ---- resume
    run_meta = {"kind": kind, "train_config": dataclasses.asdict(cfg),
                "data_config": registry.config_to_dict(data_cfg),
                "data": None if data is None else [str(Path(d).resolve()) for d in data],
                "val_data": None if val_data is None else str(Path(val_data).resolve()),
                "on_the_fly": on_the_fly, "world_size": dist_.world, "train_samples": int(len(train_set)),
                "datasets": None if data is None else list(source.parts), "object": source.object}
    rows: list[dict] = []
    start_epoch, best = 0, math.inf
    last = out / "last.pt"
    if last.exists():
        state = _load_checkpoint(last)
        for key in ("kind", "train_config", "data_config", "world_size"):
            old, new = state["run"][key], run_meta[key]
            if key == "train_config":
                old = {**LEGACY_KEYS, **old}
                old, new = ({k: v for k, v in c.items() if k not in RUNTIME_KEYS} for c in (old, new))
            if old != new:
                raise InputError(out, f"holds a run with a different {key} ({old!r}); use a new --out folder")
        # Checkpoints written before objects were recorded carry no "object" (they are the duck's).
        trained_on = state["run"].get("object") or default_object_identity()
        if trained_on != run_meta["object"]:
            raise InputError(out, f"holds a run trained for object {trained_on['name']!r}, this data shows "
                                  f"{run_meta['object']['name']!r}; use a new --out folder")
        # The samples themselves (seed, size, count per folder, in order): another
        # --data list would renumber them and the run would not continue exactly.
        # Checkpoints written before this record existed carry no "datasets".
        old_sets = state["run"].get("datasets")
        if (old_sets is not None and old_sets != run_meta["datasets"]) \
                or state["run"].get("on_the_fly") != on_the_fly:
            raise InputError(out, f"holds a run trained on other data (datasets {old_sets!r}, on the fly "
                                  f"{state['run'].get('on_the_fly')!r}; now {run_meta['datasets']!r}, "
                                  f"{on_the_fly!r}); give the same data or a new --out folder")
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        scheduler.load_state_dict(state["scheduler"])
        start_epoch, best, rows = state["epoch"], state["best_val_loss"], state["rows"]
        rng_path = _rng_path(out, dist_.rank, start_epoch)
        if dist_.world > 1 and not rng_path.is_file():
            raise InputError(rng_path, "missing: this rank's RNG state at the checkpoint's epoch")
        _set_rng_state(_load_rng_state(rng_path) if dist_.world > 1 else state["rng"])
    elif dist_.main:
        out.mkdir(parents=True, exist_ok=True)
        with atomic_write_path(out / "run.json") as tmp:
            tmp.write_text(json.dumps(run_meta, indent=2, sort_keys=True), encoding="utf-8")

    net = model
    if dist_.world > 1:
        from torch.nn.parallel import DistributedDataParallel

        net = DistributedDataParallel(model)

    bf16 = cfg.precision == "bf16"
    if bf16 and device.type == "cpu" and dist_.main and cpu_has_native_bf16() is False:
        warnings.warn("precision bf16 on a CPU without native bfloat16 (no avx512_bf16 or amx_bf16 flag): "
                      "autocast emulates it and trains about six times slower than fp32 (measured on an AMD "
                      "EPYC); pass --precision fp32", RuntimeWarning, stacklevel=2)
    epochs_run = 0
    for epoch in range(start_epoch, cfg.epochs):
        if stop_after_epochs is not None and epochs_run >= stop_after_epochs:
            break
        t0 = time.perf_counter()
        net.train()
        batches = rank_batches(len(train_set), cfg.seed, epoch, cfg.batch_size, dist_.rank, dist_.world)
        loader = DataLoader(train_set, batch_sampler=[b.tolist() for b in batches], num_workers=cfg.num_workers,
                            multiprocessing_context=mp_context)
        total, count = 0.0, 0
        bar = None
        if progress and dist_.main:
            from tqdm import tqdm

            bar = tqdm(total=len(batches), desc=f"{kind} epoch {epoch + 1}/{cfg.epochs}", unit="batch",
                       mininterval=5.0)
        for step, batch in enumerate(loader):
            *inputs, label = batch
            if cfg.mirror_prob > 0:
                flags = mirror_flags(label.shape[0], cfg.mirror_prob, cfg.seed, epoch, step, dist_.rank)
                inputs, label = mirror_batch(inputs, label, flags)
            if cfg.dihedral:
                inputs, label = dihedral_batch(inputs, label,
                                               dihedral_choices(label.shape[0], cfg.seed, epoch, step, dist_.rank))
            inputs = [_to(x, device, cfg.channels_last) for x in inputs]
            label = label.to(device)
            optimiser.zero_grad(set_to_none=True)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                prediction = net(*inputs)
            loss = per_sample_loss(cfg.loss, prediction.float(), label).mean()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * label.shape[0]
            count += label.shape[0]
            if bar is not None:
                bar.update(1)
                if step % cfg.log_every_steps == 0:
                    bar.set_postfix(loss=f"{total / max(count, 1):.4f}")
        if bar is not None:
            bar.close()
        train_loss = torch.tensor([total, count], dtype=torch.float64)
        if dist_.world > 1:
            import torch.distributed as dist

            dist.all_reduce(train_loss)
        seconds = time.perf_counter() - t0  # the training pass alone: what samples/s reports
        if cfg.precise_bn_samples > 0:
            recompute_bn_stats(model, subset_batches(train_set, cfg.precise_bn_samples, cfg.batch_size, cfg.seed,
                                                     epoch), device=device, channels_last=cfg.channels_last)
        lr = optimiser.param_groups[0]["lr"]
        scheduler.step()
        val_loss, t_mm, r_deg = _evaluate(model, val_loader, spec, device, cfg.channels_last, dist_, cfg.loss)
        row = {"epoch": epoch + 1, "lr": lr, "train_loss": train_loss[0].item() / max(train_loss[1].item(), 1),
               "val_loss": val_loss, "val_trans_err_mm": t_mm, "val_rot_err_deg": r_deg,
               "epoch_seconds": round(seconds, 2),
               "train_samples_per_s": round(train_loss[1].item() / max(seconds, 1e-9), 2)}
        rows.append(row)
        improved = val_loss < best
        best = min(best, val_loss)
        epochs_run += 1
        if dist_.world > 1:  # per epoch, so a kill before last.pt is written leaves a matching pair
            save_checkpoint(_rng_path(out, dist_.rank, epoch + 1), _rng_state())
            _rng_path(out, dist_.rank, epoch - 1).unlink(missing_ok=True)
        if dist_.main:
            meta = weights_mod.training_metadata(kind, data_cfg, model, source_stats=stats,
                                                 epoch=epoch + 1, val=row, object_identity=source.object)
            if improved:
                save_checkpoint(out / "best.pt",
                                {"model": model.state_dict(), "epoch": epoch + 1, "val": row, "run": run_meta})
                weights_mod.save_weights(out / "best.safetensors", model, meta)
            save_checkpoint(last, {"model": model.state_dict(), "optimiser": optimiser.state_dict(),
                                   "scheduler": scheduler.state_dict(), "epoch": epoch + 1, "best_val_loss": best,
                                   "rows": rows, "rng": _rng_state(), "run": run_meta})
            _write_log(out / "log.csv", rows)
            if after_epoch is not None:
                after_epoch(rows)
            print(f"epoch {epoch + 1}: train {row['train_loss']:.5f}  val {val_loss:.5f}  "
                  f"({t_mm:.1f} mm, {r_deg:.2f} deg)  {row['train_samples_per_s']:.1f} samples/s", flush=True)
        if dist_.world > 1:
            import torch.distributed as dist

            dist.barrier()
    return RunResult(epochs_done=len(rows), best_val_loss=best, rows=rows, out=out)


def _load_checkpoint(path: Path) -> dict:
    """A run's ``last.pt`` (``rgbde.learn.checkpoint``: no pickle); a damaged, pickled or foreign one is an
    ``InputError`` that says how to go on (the run is not touched)."""
    import torch

    state = load_checkpoint(path)
    if not isinstance(state, dict) or not {"run", "model"} <= set(state):
        raise InputError(path, "is not an rgbde training checkpoint (no run or model state)")
    kinds = {"run": dict, "model": dict, "optimiser": dict, "scheduler": dict, "epoch": int,
             "best_val_loss": float, "rows": list, "rng": dict}
    bad = sorted(k for k, kind in kinds.items() if not isinstance(state.get(k), kind))
    if bad or not isinstance(state["rng"].get("torch"), torch.Tensor):
        raise InputError(path, f"is not a complete rgbde training checkpoint (entries {bad or ['rng']} missing or "
                               "of the wrong type); move it away to start the run over")
    return state


def _load_rng_state(path: Path) -> dict:
    """A rank's ``rng-rankR-epochE.pt`` (``rgbde.learn.checkpoint``)."""
    import torch

    state = load_checkpoint(path, what="RNG state file")
    if not isinstance(state, dict) or not isinstance(state.get("torch"), torch.Tensor):
        raise InputError(path, "is not an rgbde RNG state file (no torch generator state)")
    return state


def _check_data_object(found: dict, object_ref: str, where) -> None:
    from rgbde.assets import load_object

    obj = load_object(object_ref)
    if found != obj.identity():
        raise InputError(where, f"dataset shows object {found['name']!r} ({found['mesh_sha256'][:12]}), not "
                                f"--object {obj.name!r} ({obj.mesh_sha256[:12]})")


def _check_data_config(found: dict, expected, where) -> None:
    exp = registry.config_as_stored(expected)
    if found != exp:
        diff = sorted(k for k in set(found) | set(exp) if found.get(k) != exp.get(k))
        raise InputError(where, f"dataset was made with a different data config (fields {diff}); "
                                f"regenerate it or pick the matching --config")


if __name__ == "__main__":
    import sys

    sys.exit("python -m rgbde.learn.train is gone: run `rgbde train ...` (under torchrun: "
             "torchrun --nproc_per_node=P -m rgbde.cli.main train ...)")
