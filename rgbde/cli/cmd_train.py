"""``rgbde train``: train the event or RGB-D net (resumable; works under torchrun)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rgbde.cli import arg_types


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", choices=["event", "frame"], help="which network")
    p.add_argument("--config", default="paper",
                   help="paper, cpu, or a JSON file {\"base\": \"cpu\", \"epochs\": 4, ...} (unknown keys are errors)")
    p.add_argument("--data", type=Path, action="append",
                   help="dataset folder from `rgbde dataset`; repeat to train on several (same data config, "
                        "e.g. fresh rounds of fine-tuning data)")
    p.add_argument("--val", type=Path, help="validation dataset folder (default: hold out part of --data)")
    p.add_argument("--on-the-fly", type=arg_types.count, metavar="N",
                   help="no dataset on disk: generate N training samples inside the DataLoader workers")
    p.add_argument("--object", default=None, metavar="REF",
                   help="with --on-the-fly: the object the samples show (embedded name or a folder with an "
                        "object.json; default: the duck); with --data: checked against the data's object")
    p.add_argument("--out", type=arg_types.output_folder, required=True,
                   help="run folder (log.csv, loss.png, last.pt, best.pt, best.safetensors); "
                        "an existing run there is continued")
    p.add_argument("--init", type=Path, metavar="WEIGHTS",
                   help="warm start (fine-tune) from a weights file of this kind and input size; "
                        "keeps its normalisation")
    p.add_argument("--epochs", type=arg_types.count, help="override the config's epoch count")
    p.add_argument("--workers", type=arg_types.int_at_least(0), help="override the config's DataLoader workers")
    p.add_argument("--threads", type=arg_types.count, help="override the config's torch threads per process")
    p.add_argument("--precision", choices=["fp32", "bf16"],
                   help="override the config's training precision (bf16: autocast, fastest on CPUs with AMX)")
    p.add_argument("--stop-after", type=arg_types.count, metavar="E",
                   help="stop after E epochs of this call (resumable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh instead of continuing the run in OUT (that run stays until the new one "
                        "is complete)")


def register(sub) -> None:
    p = sub.add_parser("train", help="train the event or RGB-D network",
                       description="Train with the paper's schedule (Adam, MSE, lr steps) or the cpu config. "
                                   "Validation every epoch, best checkpoint, exact resume after a kill, CSV log, "
                                   "loss-curve PNG. Multi-process: torchrun --nproc_per_node=P -m rgbde.cli.main "
                                   "train with the same arguments.")
    add_arguments(p)
    p.set_defaults(func=run)

    q = sub.add_parser("precise-bn", help="recompute a weights file's batch-norm statistics on training data",
                       description="Replace every batch-norm layer's running mean/variance by its average over "
                                   "training samples of DATA (the training split: the held-out part is left out) "
                                   "and write the result as a new weights file (rgbde/learn/precise_bn.py says "
                                   "why). The trainer does this after every epoch.")
    q.add_argument("kind", choices=["event", "frame"], help="which network")
    q.add_argument("--weights", type=Path, required=True, help="weights file (.safetensors)")
    q.add_argument("--data", type=Path, required=True, help="dataset folder from `rgbde dataset` (same input size)")
    q.add_argument("--samples", type=arg_types.count, default=2048,
                   help="training samples to average over (default 2048)")
    q.add_argument("--seed", type=arg_types.seed, default=0, help="which samples (default 0)")
    q.add_argument("--out", type=arg_types.output_file, required=True, help="output weights file")
    arg_types.add_overwrite(q, "OUT")
    q.set_defaults(func=run_precise_bn)

    t = sub.add_parser("test-time", help="set how a weights file's net runs at test time (view averaging)",
                       description="Write a copy of a weights file whose metadata asks for test-time MODE: "
                                   "'mirror' averages the net's delta with its delta for the left-right flipped "
                                   "input, 'flip4' over the left-right, upside-down and both flips too, "
                                   "'d4' over all eight symmetries of the square crop (flips and quarter "
                                   "turns; rgbde/learn/test_time.py); 'none' runs the bare net. Validation, the "
                                   "trackers and export follow the file. The tensors are unchanged.")
    t.add_argument("kind", choices=["event", "frame"], help="which network")
    t.add_argument("--weights", type=Path, required=True, help="weights file (.safetensors)")
    t.add_argument("--mode", choices=["none", "mirror", "flip4", "d4"], required=True,
                   help="test-time mode (passes of the net per input: 1, 2, 4, 8)")
    t.add_argument("--out", type=arg_types.output_file, required=True,
                   help="output weights file (may be --weights itself, with --overwrite)")
    arg_types.add_overwrite(t, "OUT")
    t.set_defaults(func=run_test_time)


def run(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan
    from rgbde.learn.train import train, train_config

    overrides = {}
    if args.epochs is not None:
        overrides["epochs"] = args.epochs
    if args.workers is not None:
        overrides["num_workers"] = args.workers
    if args.threads is not None:
        overrides["threads"] = args.threads
    if args.precision is not None:
        overrides["precision"] = args.precision
    if args.init is not None:
        if not args.init.is_file():
            from rgbde.errors import InputError

            raise InputError(args.init, "no such weights file (--init)")
        overrides["init_weights"] = str(args.init.resolve())
    cfg = train_config(args.config, **overrides)
    inputs = {"--data": args.data, "--val": args.val, "--init": args.init, "--config": args.config,
              "--object": args.object}
    with OutputPlan(inputs=inputs, overwrite=args.overwrite) as plan:
        # An existing run is continued in place; --overwrite trains afresh beside it and swaps at the end.
        out = plan.folder(args.out) if args.overwrite else plan.in_place(args.out)
        result = train(args.kind, cfg, out=out, data=args.data, val_data=args.val, on_the_fly=args.on_the_fly,
                       progress=not args.no_progress, stop_after_epochs=args.stop_after, object_ref=args.object,
                       after_epoch=loss_png_writer(args.kind, cfg, out))
    print(f"{result.epochs_done} epochs; best validation loss {result.best_val_loss:.5f}; run in {args.out}")
    return 0


def loss_png_writer(kind: str, cfg, out: Path):
    """The ``after_epoch`` of ``rgbde train``: ``OUT/loss.png`` redrawn from the log rows after every epoch."""
    from rgbde.viz.plots import loss_curve_plot

    def write(rows: list[dict]) -> None:
        loss_curve_plot(rows, Path(out) / "loss.png", title=f"{kind} net, {cfg.data_scale} config", loss=cfg.loss)

    return write


def run_precise_bn(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan

    with OutputPlan(inputs={"--weights": args.weights, "--data": args.data}, overwrite=args.overwrite) as plan:
        seen = _precise_bn(args, plan.file(args.out, "--out"))
    print(f"wrote {args.out}: batch-norm statistics of {seen} training samples of {args.data}")
    return 0


def _precise_bn(args, out: Path) -> int:
    """Write the weights with recomputed batch-norm statistics to ``out``; returns the samples seen."""
    import numpy as np

    from rgbde.errors import InputError
    from rgbde.learn import registry
    from rgbde.learn.precise_bn import recompute_bn_stats, subset_batches
    from rgbde.learn.shards import open_dataset
    from rgbde.learn.train_config import TrainConfig
    from rgbde.learn.train_data import ArrayDataset, split_indices
    from rgbde.learn.weights import load_weights, save_weights

    model, meta = load_weights(args.weights, kind=args.kind, test_time=False)
    source = open_dataset(args.data, kind=args.kind)
    size = int(source.config.get("input_size", -1))
    if size != int(meta["input_size"]):
        raise InputError(args.data, f"holds {size}x{size} samples; the weights take {meta['input_size']}x"
                                    f"{meta['input_size']}")
    spec = registry.kind_spec(args.kind)
    train_idx, _ = split_indices(len(source), TrainConfig.val_fraction, spec.samples_per_background)
    dataset = ArrayDataset(source, np.asarray(train_idx), spec.input_keys)
    seen = recompute_bn_stats(model, subset_batches(dataset, args.samples, 64, args.seed, 0))
    meta = dict(meta)
    meta["precise_bn"] = {"samples": seen, "data": args.data.name, "seed": args.seed}
    save_weights(out, model.eval(), meta)
    return seen


def run_test_time(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan
    from rgbde.learn.weights import load_weights, save_weights

    with OutputPlan(inputs={"--weights": args.weights}, overwrite=args.overwrite) as plan:
        out = plan.file(args.out, "--out", allow_input=True)  # the weights are read whole before writing
        model, meta = load_weights(args.weights, kind=args.kind, test_time=False)
        meta = dict(meta)
        if args.mode == "none":
            meta.pop("test_time", None)
        else:
            meta["test_time"] = args.mode
        save_weights(out, model, meta)
    print(f"wrote {args.out}: test-time mode {args.mode}")
    return 0
