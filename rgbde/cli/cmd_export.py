"""``rgbde export``: a weights file to ONNX, checked against PyTorch with onnxruntime."""

from __future__ import annotations

import argparse
from pathlib import Path

from rgbde.cli import arg_types


def register(sub) -> None:
    p = sub.add_parser("export", help="export network weights to ONNX (checked against PyTorch)",
                       description="Export a weights file (default: the shipped weights of KIND) to ONNX with a "
                                   "dynamic batch axis, run it with onnxruntime on random inputs and compare with "
                                   "PyTorch.")
    p.add_argument("kind", choices=["event", "frame"], help="which network")
    p.add_argument("--weights", type=Path, help="weights file (default: rgbde/weights/<kind>.safetensors)")
    p.add_argument("--out", type=arg_types.output_file, required=True, help="output .onnx file")
    arg_types.add_overwrite(p, "OUT")
    p.add_argument("--atol", type=arg_types.nonnegative_float, default=1e-3, help="largest accepted output difference")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan
    from rgbde.learn.weights import export_onnx, load_weights, shipped_path

    path = args.weights or shipped_path(args.kind)
    with OutputPlan(inputs={"--weights": path}, overwrite=args.overwrite) as plan:
        tmp = plan.file(args.out, "--out")
        load_weights(path, kind=args.kind)  # a clear error for the wrong kind before exporting
        # Into the temporary: OUT is replaced only once onnxruntime agrees with PyTorch.
        r = export_onnx(path, tmp, atol=args.atol)
    print(f"wrote {args.out} (max |onnxruntime - PyTorch| = {r['max_abs_diff']:.2e})")
    return 0
