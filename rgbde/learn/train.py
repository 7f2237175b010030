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
state. ``train`` reads as the run's outline (set up, resume or start, then
per epoch: train, validate, save); the run folder's files are read and
written by ``rgbde.learn.run_files``.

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

import dataclasses
import math
import os
import time
import warnings
from dataclasses import dataclass
from typing import Callable
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.learn import registry, run_files
from rgbde.learn.augment import dihedral_batch, dihedral_choices, mirror_batch, mirror_flags
from rgbde.learn.checkpoint import save_checkpoint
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
# The run folder's readers, by their old names.
from rgbde.learn.run_files import load_last_checkpoint as _load_checkpoint, load_rng_state as _load_rng_state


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


def _check_data_object(found: dict, object_ref: str, where) -> None:
    """An ``InputError`` naming ``where`` unless the data's object identity ``found`` is ``object_ref``'s."""
    from rgbde.assets import load_object

    obj = load_object(object_ref)
    if found != obj.identity():
        raise InputError(where, f"dataset shows object {found['name']!r} ({found['mesh_sha256'][:12]}), not "
                                f"--object {obj.name!r} ({obj.mesh_sha256[:12]})")


def _check_data_config(found: dict, expected, where) -> None:
    """An ``InputError`` naming ``where`` (and the differing fields) unless the stored data config ``found``
    is ``expected``."""
    exp = registry.config_as_stored(expected)
    if found != exp:
        diff = sorted(k for k in set(found) | set(exp) if found.get(k) != exp.get(k))
        raise InputError(where, f"dataset was made with a different data config (fields {diff}); "
                                f"regenerate it or pick the matching --config")


# ---------------------------------------------------------------- the run


@dataclass
class RunResult:
    """What ``train`` returns: epochs in the log (this call's and earlier ones'), the best validation
    loss, the log rows (``run_files.LOG_FIELDS``) and the run folder."""

    epochs_done: int
    best_val_loss: float
    rows: list[dict]
    out: Path


@dataclass
class _Run:
    """What every step of one training run works with, built once by ``_set_up``.

    ``model`` is the bare network (what the files hold); ``net`` is what the training
    pass calls: ``model`` itself, or its ``DistributedDataParallel`` wrapper once
    ``train`` has made one (after a resume, so every rank starts from the same weights).
    """

    kind: str
    cfg: TrainConfig
    spec: registry.KindSpec
    dist_: Dist
    out: Path
    device: object  # torch.device
    data_cfg: object  # the kind's data config (rgbde.learn.registry)
    source: object  # the training samples (rgbde.learn.shards or OnTheFlySource)
    stats: dict | None  # the source's statistics, the weights' normalisation metadata
    train_set: ArrayDataset
    val_loader: object  # torch DataLoader over this rank's validation samples
    mp_context: str | None  # DataLoader workers' start method
    model: object
    optimiser: object
    scheduler: object
    run_meta: dict  # run.json
    net: object = None


def _set_up(kind: str, cfg: TrainConfig, *, out, data, val_data, on_the_fly, dist_: Dist | None,
            object_ref) -> _Run:
    """Threads, device, samples, model, optimiser and schedule of a run, as a fresh run starts (no resume).

    The torch seed is ``seed * 1000`` while the model is made (identical initial weights on
    every rank), then ``seed * 1000 + 1 + rank`` (dropout draws differ per rank).
    """
    import torch
    from torch.utils.data import DataLoader

    spec = registry.kind_spec(kind)
    dist_ = dist_ or init_distributed()
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0"))) if torch.cuda.is_available() \
        else torch.device("cpu")
    data, data_cfg, source, stats, train_set, val_set = _training_data(
        kind, cfg, spec, dist_, data=data, val_data=val_data, on_the_fly=on_the_fly, object_ref=object_ref)
    # Workers that render (on the fly) must not inherit this process's OpenGL context: spawn them.
    mp_context = "spawn" if (on_the_fly and cfg.num_workers > 0) else None
    val_loader = DataLoader(val_set, batch_size=max(1, cfg.batch_size // dist_.world), shuffle=False,
                            num_workers=cfg.num_workers, multiprocessing_context=mp_context)
    torch.manual_seed(cfg.seed * 1000 + 0)  # identical initial weights on every rank
    model, stats = _initial_model(kind, cfg, spec, data_cfg, train_set, stats, device)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.StepLR(optimiser, step_size=cfg.lr_step_epochs, gamma=cfg.lr_gamma)
    torch.manual_seed(cfg.seed * 1000 + 1 + dist_.rank)  # dropout draws differ per rank
    run_meta = _run_meta(kind, cfg, data_cfg, data=data, val_data=val_data, on_the_fly=on_the_fly,
                         world=dist_.world, train_set=train_set, source=source)
    return _Run(kind, cfg, spec, dist_, Path(out), device, data_cfg, source, stats, train_set, val_loader,
                mp_context, model, optimiser, scheduler, run_meta)


def _run_meta(kind: str, cfg: TrainConfig, data_cfg, *, data, val_data, on_the_fly, world: int, train_set,
              source) -> dict:
    """The run's description (``run.json``, and ``"run"`` in every checkpoint): what a resume must match."""
    return {"kind": kind, "train_config": dataclasses.asdict(cfg),
            "data_config": registry.config_to_dict(data_cfg),
            "data": None if data is None else [str(Path(d).resolve()) for d in data],
            "val_data": None if val_data is None else str(Path(val_data).resolve()),
            "on_the_fly": on_the_fly, "world_size": world, "train_samples": int(len(train_set)),
            "datasets": None if data is None else list(source.parts), "object": source.object}


def _initial_model(kind: str, cfg: TrainConfig, spec, data_cfg, train_set, stats, device):
    """The network a run starts from, on ``device``: ``(model, stats)``.

    A new network (``registry.make_network``) has its input normalisation fitted to
    ``cfg.normalisation_samples`` training samples (an own permutation stream); on the
    fly, ``stats`` (None) becomes the largest voxel of that subset. Fine-tuning
    (``cfg.init_weights``) keeps the weights' own normalisation buffers: refitting them
    would change what every trained filter sees. Then ``cfg.dropout`` and
    ``cfg.channels_last`` apply.
    """
    import torch

    from rgbde.learn import weights as weights_mod

    if cfg.init_weights:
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
    return model, stats


def _resume_or_start(run: _Run) -> tuple[int, float, list[dict]]:
    """``(start epoch, best validation loss, log rows)`` of the run: a fresh run writes ``run.json`` (main
    process) and starts at ``(0, inf, [])``; a run found in ``run.out`` is checked to be this one
    (``run_files.check_resumable``) and continued: model, optimiser, schedule and RNG state as it left them."""
    from rgbde.learn.shards import default_object_identity

    last = run.out / "last.pt"
    if not last.exists():
        if run.dist_.main:
            run_files.write_run_meta(run.out, run.run_meta)
        return 0, math.inf, []
    state = _load_checkpoint(last)
    run_files.check_resumable(run.out, state["run"], run.run_meta, default_object_identity)
    run.model.load_state_dict(state["model"])
    run.optimiser.load_state_dict(state["optimiser"])
    run.scheduler.load_state_dict(state["scheduler"])
    rng_path = run_files.rng_path(run.out, run.dist_.rank, state["epoch"])
    if run.dist_.world > 1 and not rng_path.is_file():
        raise InputError(rng_path, "missing: this rank's RNG state at the checkpoint's epoch")
    run_files.set_rng_state(_load_rng_state(rng_path) if run.dist_.world > 1 else state["rng"])
    return state["epoch"], state["best_val_loss"], state["rows"]


def _data_parallel(model, dist_: Dist):
    """``model`` wrapped in ``DistributedDataParallel`` in a multi-process run, else ``model`` itself."""
    if dist_.world <= 1:
        return model
    from torch.nn.parallel import DistributedDataParallel

    return DistributedDataParallel(model)


def _warn_if_bf16_is_emulated(run: _Run) -> None:
    """A ``RuntimeWarning`` (main process, at ``train``'s caller) for bf16 on a CPU without native bfloat16."""
    if run.cfg.precision == "bf16" and run.device.type == "cpu" and run.dist_.main \
            and cpu_has_native_bf16() is False:
        warnings.warn("precision bf16 on a CPU without native bfloat16 (no avx512_bf16 or amx_bf16 flag): "
                      "autocast emulates it and trains about six times slower than fp32 (measured on an AMD "
                      "EPYC); pass --precision fp32", RuntimeWarning, stacklevel=3)


def _augment(inputs: list, label, cfg: TrainConfig, epoch: int, step: int, rank: int):
    """``(inputs, label)`` of one training batch through the run's augmentation (``cfg.mirror_prob``,
    ``cfg.dihedral``), drawn from ``(seed, epoch, step, rank)`` alone."""
    if cfg.mirror_prob > 0:
        flags = mirror_flags(label.shape[0], cfg.mirror_prob, cfg.seed, epoch, step, rank)
        inputs, label = mirror_batch(inputs, label, flags)
    if cfg.dihedral:
        inputs, label = dihedral_batch(inputs, label, dihedral_choices(label.shape[0], cfg.seed, epoch, step, rank))
    return inputs, label


def _train_step(run: _Run, inputs: list, label) -> float:
    """One optimiser step on one (augmented) batch; returns the batch's mean training loss.

    The forward pass runs under bfloat16 autocast when ``cfg.precision`` is ``"bf16"``;
    the loss is computed in float32.
    """
    import torch

    cfg = run.cfg
    inputs = [_to(x, run.device, cfg.channels_last) for x in inputs]
    label = label.to(run.device)
    run.optimiser.zero_grad(set_to_none=True)
    with torch.autocast(run.device.type, dtype=torch.bfloat16, enabled=cfg.precision == "bf16"):
        prediction = run.net(*inputs)
    loss = per_sample_loss(cfg.loss, prediction.float(), label).mean()
    loss.backward()
    run.optimiser.step()
    return float(loss.detach())


def _progress_bar(run: _Run, epoch: int, n_batches: int, progress: bool):
    """A tqdm bar over the epoch's batches on the main process when ``progress``, else None."""
    if not (progress and run.dist_.main):
        return None
    from tqdm import tqdm

    return tqdm(total=n_batches, desc=f"{run.kind} epoch {epoch + 1}/{run.cfg.epochs}", unit="batch",
                mininterval=5.0)


def _train_epoch(run: _Run, epoch: int, *, progress: bool):
    """The training pass of epoch ``epoch``: ``(tensor [loss sum, sample count] over all ranks, seconds)``.

    The batches are ``rank_batches(seed, epoch)``: the epoch's order depends on nothing else.
    The seconds time this pass alone (what samples/s reports).
    """
    import torch
    from torch.utils.data import DataLoader

    cfg, dist_ = run.cfg, run.dist_
    t0 = time.perf_counter()
    run.net.train()
    batches = rank_batches(len(run.train_set), cfg.seed, epoch, cfg.batch_size, dist_.rank, dist_.world)
    loader = DataLoader(run.train_set, batch_sampler=[b.tolist() for b in batches], num_workers=cfg.num_workers,
                        multiprocessing_context=run.mp_context)
    total, count = 0.0, 0
    bar = _progress_bar(run, epoch, len(batches), progress)
    for step, batch in enumerate(loader):
        *inputs, label = batch
        inputs, label = _augment(inputs, label, cfg, epoch, step, dist_.rank)
        total += _train_step(run, inputs, label) * label.shape[0]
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
    return train_loss, time.perf_counter() - t0


def _to(x, device, channels_last):
    """Tensor ``x`` on ``device``; a 4-d one in channels-last memory order when ``channels_last``."""
    import torch

    x = x.to(device, non_blocking=True)
    if channels_last and x.dim() == 4:
        x = x.contiguous(memory_format=torch.channels_last)
    return x



def _evaluate(model, loader, spec, device, channels_last, dist_: Dist, loss: str = "mse"):
    """The validation pass of ``model`` (eval mode, float32, no gradients) over ``loader``: ``(mean loss,
    mean translation error [mm], mean rotation error [deg])`` over the samples of every rank."""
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


def _run_epoch(run: _Run, epoch: int, *, progress: bool) -> dict:
    """Epoch ``epoch`` (0-based): the training pass, precise batch norm (``cfg.precise_bn_samples``), the
    schedule's step and the validation pass; returns the epoch's log row (``run_files.LOG_FIELDS``)."""
    cfg = run.cfg
    train_loss, seconds = _train_epoch(run, epoch, progress=progress)
    if cfg.precise_bn_samples > 0:
        recompute_bn_stats(run.model, subset_batches(run.train_set, cfg.precise_bn_samples, cfg.batch_size, cfg.seed,
                                                     epoch), device=run.device, channels_last=cfg.channels_last)
    lr = run.optimiser.param_groups[0]["lr"]
    run.scheduler.step()
    val_loss, t_mm, r_deg = _evaluate(run.model, run.val_loader, run.spec, run.device, cfg.channels_last,
                                      run.dist_, cfg.loss)
    return {"epoch": epoch + 1, "lr": lr, "train_loss": train_loss[0].item() / max(train_loss[1].item(), 1),
            "val_loss": val_loss, "val_trans_err_mm": t_mm, "val_rot_err_deg": r_deg,
            "epoch_seconds": round(seconds, 2),
            "train_samples_per_s": round(train_loss[1].item() / max(seconds, 1e-9), 2)}


def _save_epoch(run: _Run, rows: list[dict], best: float, improved: bool,
                after_epoch: Callable[[list[dict]], None] | None) -> None:
    """The files at the end of the epoch of ``rows[-1]``: each rank's RNG state (multi-process), then on the
    main process ``best.pt`` and ``best.safetensors`` (when ``improved``), ``last.pt``, ``log.csv``,
    ``after_epoch(rows)`` and a line on stdout; then every rank waits for the others."""
    from rgbde.learn import weights as weights_mod

    row, dist_, out = rows[-1], run.dist_, run.out
    done = row["epoch"]
    if dist_.world > 1:  # per epoch, so a kill before last.pt is written leaves a matching pair
        run_files.save_rank_rng(out, dist_.rank, done)
    if dist_.main:
        model = run.model
        meta = weights_mod.training_metadata(run.kind, run.data_cfg, model, source_stats=run.stats,
                                             epoch=done, val=row, object_identity=run.source.object)
        if improved:
            save_checkpoint(out / "best.pt", {"model": model.state_dict(), "epoch": done, "val": row,
                                              "run": run.run_meta})
            weights_mod.save_weights(out / "best.safetensors", model, meta)
        save_checkpoint(out / "last.pt", {"model": model.state_dict(), "optimiser": run.optimiser.state_dict(),
                                          "scheduler": run.scheduler.state_dict(), "epoch": done,
                                          "best_val_loss": best, "rows": rows, "rng": run_files.rng_state(),
                                          "run": run.run_meta})
        run_files.write_log(out / "log.csv", rows)
        if after_epoch is not None:
            after_epoch(rows)
        print(f"epoch {done}: train {row['train_loss']:.5f}  val {row['val_loss']:.5f}  "
              f"({row['val_trans_err_mm']:.1f} mm, {row['val_rot_err_deg']:.2f} deg)  "
              f"{row['train_samples_per_s']:.1f} samples/s", flush=True)
    if dist_.world > 1:
        import torch.distributed as dist

        dist.barrier()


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
    run = _set_up(kind, cfg, out=out, data=data, val_data=val_data, on_the_fly=on_the_fly, dist_=dist_,
                  object_ref=object_ref)
    start_epoch, best, rows = _resume_or_start(run)
    run.net = _data_parallel(run.model, run.dist_)
    _warn_if_bf16_is_emulated(run)
    for epochs_run, epoch in enumerate(range(start_epoch, cfg.epochs)):
        if stop_after_epochs is not None and epochs_run >= stop_after_epochs:
            break
        rows.append(_run_epoch(run, epoch, progress=progress))
        improved = rows[-1]["val_loss"] < best
        best = min(best, rows[-1]["val_loss"])
        _save_epoch(run, rows, best, improved, after_epoch)
    return RunResult(epochs_done=len(rows), best_val_loss=best, rows=rows, out=run.out)


if __name__ == "__main__":
    import sys

    sys.exit("python -m rgbde.learn.train is gone: run `rgbde train ...` (under torchrun: "
             "torchrun --nproc_per_node=P -m rgbde.cli.main train ...)")
