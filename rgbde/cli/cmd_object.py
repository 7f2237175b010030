"""``rgbde object``: make a mesh of the user's own object usable (``object.json``) and describe one."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rgbde.cli import arg_types


def register(sub) -> None:
    p = sub.add_parser("object", help="set up your own tracked object (object.json beside its mesh) or describe one",
                       description="Objects are referred to by an embedded name (duck) or by the folder of a "
                                   "mesh with an object.json. Every command that makes data, trains, validates, "
                                   "simulates or tracks takes --object REF.")
    ops = p.add_subparsers(dest="op", metavar="OP")
    ops.required = True
    q = ops.add_parser("init", help="write object.json beside a textured mesh, scaled to the object's real size",
                       description="Centre the mesh's bounding box on the object origin and scale it so that its "
                                   "largest vertex-to-vertex distance is DIAMETER metres (measure the real "
                                   "object); write the description beside the mesh (atomically). The mesh's "
                                   "material and texture files stay where they are.")
    q.add_argument("mesh", type=Path, help="the mesh file (OBJ with its .mtl and texture, PLY, GLB, ...)")
    q.add_argument("--diameter", type=arg_types.positive_float, required=True, metavar="M",
                   help="the object's largest extent, vertex to vertex [m] (the networks' crop width)")
    q.add_argument("--name", default=None, help="the object's name (default: the mesh file's stem)")
    q.add_argument("--source", default=None, help="where the mesh came from (recorded for people)")
    q.add_argument("--licence", default=None, help="the mesh's licence (recorded for people)")
    q.add_argument("--overwrite", "--force", dest="overwrite", action="store_true",
                   help="replace an existing object.json")
    q.set_defaults(func=run_init)
    r = ops.add_parser("show", help="print an object's identity, size and appearance",
                       description="Load an object (embedded name or folder) as every command does and print "
                                   "what data, weights and sequences record of it.")
    r.add_argument("ref", help="embedded name (duck) or a folder with an object.json")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=run_show)


def run_init(args: argparse.Namespace) -> int:
    from rgbde.assets import load_object, write_object_description
    from rgbde.io.outputs import OutputPlan

    with OutputPlan(inputs={"mesh": args.mesh}) as plan:
        plan.direct(args.mesh.parent / "object.json", "mesh (its object.json)")
        path = write_object_description(args.mesh, args.diameter, name=args.name, source=args.source,
                                        licence=args.licence, overwrite=args.overwrite)
    obj = load_object(path.parent)
    print(f"wrote {path}: {obj.name}, diameter {obj.diameter_m:.4f} m, extents "
          + " x ".join(f"{e:.4f}" for e in obj.extents_m) + f" m, {obj.mesh.num_triangles} triangles")
    from rgbde.assets.object_model import appearance

    if appearance(obj.mesh) == "none":
        print("warning: the mesh has neither a texture nor vertex colours; it renders uniformly grey, so the "
              "event net sees only its silhouette")
    print(f"use it with --object {path.parent}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from rgbde.assets import load_object

    info = _describe(load_object(args.ref))
    if args.json:
        print(json.dumps(info, sort_keys=True))
    else:
        for key, value in info.items():
            print(f"{key:>14}: {value}")
    return 0


def _describe(obj) -> dict:
    from rgbde.assets.object_model import appearance

    return {"name": obj.name, "ref": obj.ref, "diameter_m": obj.diameter_m,
            "extents_m": [float(e) for e in obj.extents_m], "triangles": obj.mesh.num_triangles,
            "appearance": appearance(obj.mesh), "mesh_sha256": obj.mesh_sha256}
