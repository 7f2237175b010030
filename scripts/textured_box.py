"""Write a textured box mesh (OBJ + MTL + PNG): the `brick` of docs/objects.md, a stand-in for a user's scan.

Usage: python scripts/textured_box.py OUT_FOLDER
then:  rgbde object init OUT_FOLDER/brick.obj --diameter 0.15 --name brick
"""

import argparse
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image


def textured_box(folder: Path, offset=(0.0, 0.0, 0.0), cell_px: int = 32) -> Path:
    """A 3 x 2 x 1 (file units) box, subdivided twice, with an 8 x 8 grid of random colours (seed 0).

    ``offset`` (file units) moves the box off its file's origin after texturing (the tests use it);
    each colour cell is ``cell_px`` pixels square.
    """
    box = trimesh.creation.box(extents=(3.0, 2.0, 1.0)).subdivide().subdivide()
    v = box.vertices
    uv = np.stack([(v[:, 0] / 3 + 0.5) * 0.7 + (v[:, 2] + 0.5) * 0.3, v[:, 1] / 2 + 0.5], axis=1)
    texture = (np.random.default_rng(0).random((8, 8, 3)) * 255).astype(np.uint8).repeat(cell_px, 0).repeat(cell_px, 1)
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(texture))
    box.apply_translation(offset)
    folder.mkdir(parents=True, exist_ok=True)
    box.export(folder / "brick.obj")
    return folder / "brick.obj"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_folder", type=Path, help="folder for brick.obj, its MTL and PNG (made if missing)")
    print(textured_box(parser.parse_args().out_folder))
