"""``rgbde validate``: errors of trained weights on fresh samples, beside the zero-delta predictor."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rgbde.cli import arg_types


def register(sub) -> None:
    p = sub.add_parser("validate", help="check trained weights on fresh samples against the zero-delta predictor",
                       description="Generate N fresh samples with the given seed (and the data config stored in "
                                   "the weights) and print the mean translation error [mm] and rotation error "
                                   "[deg] of the predicted pose deltas, and those of predicting no motion.")
    p.add_argument("kind", choices=["event", "frame"], help="which network")
    p.add_argument("--samples", type=arg_types.count, default=500, help="number of fresh samples")
    p.add_argument("--seed", type=arg_types.seed, default=123, help="seed of the fresh samples")
    p.add_argument("--weights", type=Path, help="weights file (default: the shipped rgbde/weights/<kind>.safetensors)")
    p.add_argument("--plot", type=arg_types.output_file, metavar="PNG",
                   help="also plot predicted vs true delta per axis")
    p.add_argument("--breakdown", action="store_true",
                   help="also the errors per quartile of the true motion and of how each sample was made "
                        "(event samples: distance, contrast threshold, ambient ratio, renders); with --plot also "
                        "PNG_breakdown.png beside it")
    p.add_argument("--object", default=None, metavar="REF",
                   help="the object the weights were trained for: an embedded name or a folder with an object.json "
                        "(`rgbde object init`); default: the duck")
    p.add_argument("--realism", choices=["stored", "clean", "real"], default="stored",
                   help="stored (default): the samples of the weights' own data config; real: with the real-world "
                        "effects of hand-held recordings on top (a 3D hand, a passer-by, flicker, sensor artifacts; "
                        "docs/training.md); clean: with those effects off")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    arg_types.add_overwrite(p, "the plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan
    from rgbde.learn.validate import breakdown_plot_path, validate

    with OutputPlan(inputs={"--weights": args.weights, "--object": args.object}, overwrite=args.overwrite) as plan:
        plot = None if args.plot is None else plan.file(args.plot, "--plot")
        if plot is not None and args.breakdown:  # drawn beside the plot
            plan.file(breakdown_plot_path(args.plot), "--plot (its _breakdown.png)",
                      temporary=breakdown_plot_path(plot))
        r = validate(args.kind, samples=args.samples, seed=args.seed, weights=args.weights,
                     progress=not (args.no_progress or args.json), return_deltas=plot is not None,
                     breakdown=args.breakdown, object_ref=args.object, realism=args.realism)
        if plot is not None:
            from rgbde.viz.plots import validation_plots

            validation_plots(r, plot, breakdown_path=breakdown_plot_path(plot) if args.breakdown else None)
            r.pop("deltas")
    if args.json:
        print(json.dumps(r, sort_keys=True))
    else:
        print(f"{r['kind']} net on {r['samples']} fresh samples of {r['object']} (seed {r['seed']}), "
              f"weights {r['weights']}"
              + (f" (test time: {r['test_time']})" if r["test_time"] != "none" else ""))
        print(f"  network:    {r['trans_err_mm']:7.2f} mm  {r['rot_err_deg']:6.2f} deg")
        print(f"  zero delta: {r['zero_trans_err_mm']:7.2f} mm  {r['zero_rot_err_deg']:6.2f} deg")
        print(f"  reduction:  {100 * r['trans_reduction']:6.1f} %   {100 * r['rot_reduction']:6.1f} %")
        print("  per axis (RMS error / RMS of the true delta; mm or deg):")
        print("    " + "  ".join(f"{a} {v['rmse']:.2f}/{v['zero_rmse']:.2f}" for a, v in r["per_axis"].items()))
        for factor, rows in r.get("breakdown", {}).items():
            print(f"  by {factor} (network / zero delta):")
            for b in rows:
                print(f"    [{b['lo']:8.3g}, {b['hi']:8.3g}]  n {b['n']:4d}  {b['trans_err_mm']:6.2f} / "
                      f"{b['zero_trans_err_mm']:6.2f} mm  {b['rot_err_deg']:6.2f} / {b['zero_rot_err_deg']:6.2f} deg")
        if args.plot is not None:
            print(f"  plot: {args.plot}" + (f" and {breakdown_plot_path(args.plot)}" if args.breakdown else ""))
    return 0
