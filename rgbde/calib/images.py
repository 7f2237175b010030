"""Calibration images: glob patterns to files, reading (a truncated JPEG refused by name), 8-bit grey.

An image that cannot be read raises ``InputError`` naming the file.
"""

from __future__ import annotations

import glob
import os

import numpy as np

from rgbde.errors import InputError


def expand_images(pattern: str | os.PathLike | list) -> list[str]:
    """A glob pattern (or a list of patterns/paths) -> sorted list of paths.

    A pattern that matches nothing raises ``InputError`` naming the pattern.
    """
    patterns = [pattern] if isinstance(pattern, (str, os.PathLike)) else list(pattern)
    out: list[str] = []
    for p in patterns:
        p = str(p)
        matches = sorted(glob.glob(os.path.expanduser(p)))
        if not matches:
            raise InputError(p, "matches no file")
        out.extend(m for m in matches if not os.path.isdir(m))
    return out


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image as stored (8/16-bit, grey or BGR); ``InputError`` naming an unreadable file."""
    import cv2

    path = str(path)
    if not os.path.isfile(path):
        raise InputError(path, "no such file")
    check_complete_jpeg(path)
    image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InputError(path, "cannot be read as an image (empty, truncated or not an image file)")
    return image


#: How every JPEG file starts (the SOI marker and the first marker's 0xFF).
JPEG_MAGIC = b"\xff\xd8\xff"


def check_complete_jpeg(path: str | os.PathLike) -> None:
    """``InputError`` naming a JPEG file that is truncated or damaged; other files pass.

    OpenCV decodes a truncated JPEG without an error (libjpeg only prints
    "Premature end of JPEG file" and fills the rest grey), and the board then
    seems to be of the wrong size; Pillow's decoder reports the truncation.
    """
    with open(path, "rb") as f:
        if f.read(len(JPEG_MAGIC)) != JPEG_MAGIC:
            return
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.load()
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as exc:
        raise InputError(path, f"is a truncated or damaged JPEG file ({exc}); copy or capture it again") from None


def to_gray8(image: np.ndarray) -> np.ndarray:
    """Any image (grey/BGR/BGRA, uint8/uint16/float) -> uint8 grey for detection.

    16-bit and float images (e.g. the Kinect's IR) are scaled so that the 99.5th
    percentile of the non-zero pixels maps to 255.
    """
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code) if img.shape[2] in (3, 4) else img[..., 0]
    if img.dtype == np.uint8:
        return np.ascontiguousarray(img)
    f = img.astype(np.float64)
    nz = f[f > 0]
    top = float(np.percentile(nz, 99.5)) if nz.size else 1.0
    return np.clip(f * (255.0 / max(top, 1e-12)), 0, 255).astype(np.uint8)


__all__ = [
    "JPEG_MAGIC",
    "check_complete_jpeg",
    "expand_images",
    "read_image",
    "to_gray8",
]
