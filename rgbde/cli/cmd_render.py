"""``rgbde render``: render an object (default: the duck) at a pose to PNG (colour + depth)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rgbde.cli import arg_types
from rgbde.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "render",
        help="render the object at a pose (RGB PNG + colour-mapped depth PNG)",
        description="Render the object (default: the embedded duck; --object) at a pose in the Kinect colour camera "
        "(or the DAVIS346) over an optional background photo. Writes OUT and OUT_depth.png.",
    )
    p.add_argument("--translation", nargs=3, type=float, default=[0.0, 0.0, 0.6], metavar=("X", "Y", "Z"),
                   help="object position in the camera frame [m] (x right, y down, z forward); default 0 0 0.6")
    p.add_argument("--rotvec-deg", nargs=3, type=float, default=[165.0, 45.0, 0.0], metavar=("RX", "RY", "RZ"),
                   help="object orientation as a rotation vector [deg]; default 165 45 0 (upright, three-quarter view)")
    p.add_argument("--camera", choices=["kinect", "davis"], default="kinect",
                   help="kinect: 1280x720 colour camera; davis: DAVIS346 (346x260)")
    p.add_argument("--background", default="coffee",
                   help="background photo name (see rgbde.assets.background_photos()) or 'none'")
    p.add_argument("--background-distance", type=arg_types.positive_float, default=1.2, help="background plane distance [m]")
    p.add_argument("--ambient", type=arg_types.fraction, default=0.4, help="ambient share of the light in [0, 1]")
    p.add_argument("--object", default=None, metavar="REF",
                   help="an embedded object name or a folder with an object.json (default: the duck)")
    p.add_argument("--out", type=arg_types.output_file, default=Path("render.png"), help="output PNG path")
    arg_types.add_overwrite(p, "OUT and OUT_depth.png")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rgbde.io.outputs import OutputPlan

    out = Path(args.out)
    depth_out = out.with_name(out.stem + "_depth.png")
    with OutputPlan(inputs={"--object": args.object}, overwrite=args.overwrite) as plan:
        size, pixels = _render(args, plan.file(out, "--out"), plan.file(depth_out, "--out (its _depth.png)"))
    print(f"wrote {out} and {depth_out} ({size}, object pixels: {pixels})")
    return 0


def _render(args, out: Path, depth_out: Path) -> tuple[str, int]:
    """Render to ``out`` and ``depth_out``; returns the image size ``"WxH"`` and the object's pixel count."""
    from rgbde.viz.images import depth_to_colour, write_png
    from rgbde.assets import background_photo, load_object
    from rgbde.geometry import pose_from_rotvec_translation, rad_from_deg
    from rgbde.render import Background, Renderer
    from rgbde.rig import default_event_camera, default_rgb_camera

    camera = default_rgb_camera() if args.camera == "kinect" else default_event_camera()
    T_cam_obj = pose_from_rotvec_translation(rad_from_deg(np.array(args.rotvec_deg)), np.array(args.translation))
    background = None
    if args.background.lower() != "none":
        try:
            photo = background_photo(args.background)
        except InputError as exc:
            raise InputError("--background", exc.problem) from None
        background = Background(photo, args.background_distance)
    obj = load_object(args.object)
    result = Renderer().render(obj.mesh, T_cam_obj, camera, ambient_ratio=args.ambient, background=background)
    write_png(out, result.rgb)
    write_png(depth_out, depth_to_colour(result.depth))
    return f"{camera.width}x{camera.height}", int(result.mask.sum())
