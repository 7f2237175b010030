"""``rgbde dataset``: training samples for the event or RGB-D net, as shard files."""

from __future__ import annotations

import argparse

from rgbde.cli import arg_types
from rgbde.errors import InputError


def parse_shard(text: str) -> tuple[list[int] | None, int]:
    """``"K/M"`` -> ([K], M); ``"all/M"`` -> (None, M)."""
    try:
        k, m = text.split("/")
        num = int(m)
        if num < 1:
            raise ValueError
        if k == "all":
            return None, num
        shard = int(k)
        if not 0 <= shard < num:
            raise ValueError
        return [shard], num
    except ValueError:
        raise InputError("--shard", f"expected K/M with 0 <= K < M (or all/M), got {text!r}") from None


def crop_override(kind: str, text: str | None, object_ref: str | None) -> dict:
    """``--crop-width`` as a data-config override: ``{}``, or ``{"box_width_m": metres}``."""
    if text is None:
        return {}
    if kind != "event":
        raise InputError("--crop-width", f"sets the event crop box; {kind} samples crop the object's diameter")
    if text == "object":
        from rgbde.assets import load_object

        return {"box_width_m": float(load_object(object_ref).diameter_m)}
    try:
        width = float(text)
    except ValueError:
        width = float("nan")
    if not 0.01 <= width <= 5.0:
        raise InputError("--crop-width", f"expected a width in metres (0.01-5) or 'object', got {text!r}")
    return {"box_width_m": width}


def register(sub) -> None:
    p = sub.add_parser(
        "dataset", help="generate training samples (event spike tensors or RGB-D pairs) into shard files",
        description="Write shard K of M of a dataset of N samples. The same seed and shard always give the "
                    "same bytes; files are written atomically and shards that already exist and validate are "
                    "skipped, so a killed run resumes and shards can run in parallel under any scheduler "
                    "(xargs -P, an array job).")
    p.add_argument("kind", choices=["event", "frame"], help="which network the samples train")
    p.add_argument("--n", type=arg_types.count, required=True, help="total number of samples of the dataset")
    p.add_argument("--seed", type=arg_types.seed, default=0, help="dataset seed")
    p.add_argument("--shard", default="all/1", help="K/M: write shard K of M (0-based); all/M: every shard")
    p.add_argument("--config", default="paper",
                   help="data scale preset: paper or cpu (input size)")  # not choices: tests add presets
    p.add_argument("--object", default=None, metavar="REF",
                   help="the object the samples show: an embedded name or a folder with an object.json "
                        "(`rgbde object init MESH --diameter D`); default: the duck")
    p.add_argument("--crop-width", default=None, metavar="M|object",
                   help="event samples: the side of the crop box [m] (default: the paper's 0.207 m, for objects up "
                        "to about 0.2 m), or 'object' for the object's diameter; training takes it from the data")
    p.add_argument("--out", type=arg_types.output_folder, required=True, help="dataset folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the shards of another dataset (another kind, seed, --n, config or object) in OUT "
                        "instead of refusing them")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan
    from rgbde.learn import registry, shards

    presets = registry.DATA_PRESETS[args.kind]
    if args.config not in presets:
        raise InputError("--config", f"unknown data scale {args.config!r}; expected one of {sorted(presets)}")
    which, num = parse_shard(args.shard)
    cfg = registry.data_config(args.kind, args.config, **crop_override(args.kind, args.crop_width, args.object))
    with OutputPlan(inputs={"--object": args.object}) as plan:
        for k in range(num) if which is None else which:  # one writer per shard; shards run in parallel
            plan.direct(args.out / shards.shard_name(args.kind, k, num), "--out")
        paths = shards.write_dataset(args.out, args.kind, cfg, n=args.n, seed=args.seed, shards=which,
                                     num_shards=num, progress=not args.no_progress, object_ref=args.object,
                                     overwrite=args.overwrite)
    for path in paths:
        print(path)
    return 0
