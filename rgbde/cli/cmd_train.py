"""``rgbde train``: train the event or RGB-D net (resumable; works under torchrun)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", choices=["event", "frame"], help="which network")
    p.add_argument("--config", default="paper",
                   help="paper, cpu, or a JSON file {\"base\": \"cpu\", \"epochs\": 4, ...} (unknown keys are errors)")
    p.add_argument("--data", type=Path, help="dataset folder from `rgbde dataset`")
    p.add_argument("--val", type=Path, help="validation dataset folder (default: hold out part of --data)")
    p.add_argument("--on-the-fly", type=int, metavar="N",
                   help="no dataset on disk: generate N training samples inside the DataLoader workers")
    p.add_argument("--out", type=Path, required=True,
                   help="run folder (log.csv, loss.png, last.pt, best.pt, best.safetensors); "
                        "an existing run there is continued")
    p.add_argument("--init", type=Path, metavar="WEIGHTS",
                   help="warm start (fine-tune) from a weights file of this kind and input size; "
                        "keeps its normalisation")
    p.add_argument("--epochs", type=int, help="override the config's epoch count")
    p.add_argument("--workers", type=int, help="override the config's DataLoader workers")
    p.add_argument("--threads", type=int, help="override the config's torch threads per process")
    p.add_argument("--stop-after", type=int, metavar="E", help="stop after E epochs of this call (resumable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(sub) -> None:
    p = sub.add_parser("train", help="train the event or RGB-D network",
                       description="Train with the paper's schedule (Adam, MSE, lr steps) or the cpu config. "
                                   "Validation every epoch, best checkpoint, exact resume after a kill, CSV log, "
                                   "loss-curve PNG. Multi-process: torchrun --nproc_per_node=P -m rgbde.learn.train "
                                   "with the same arguments.")
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.learn.train import train, train_config

    overrides = {}
    if args.epochs is not None:
        overrides["epochs"] = args.epochs
    if args.workers is not None:
        overrides["num_workers"] = args.workers
    if args.threads is not None:
        overrides["threads"] = args.threads
    if args.init is not None:
        if not args.init.is_file():
            from rgbde.errors import InputError

            raise InputError(args.init, "no such weights file (--init)")
        overrides["init_weights"] = str(args.init.resolve())
    cfg = train_config(args.config, **overrides)
    result = train(args.kind, cfg, out=args.out, data=args.data, val_data=args.val, on_the_fly=args.on_the_fly,
                   progress=not args.no_progress, stop_after_epochs=args.stop_after)
    print(f"{result.epochs_done} epochs; best validation loss {result.best_val_loss:.5f}; run in {result.out}")
    return 0
