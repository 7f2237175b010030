"""Calibration targets and their detection, one result per image: the names of five modules.

Each job has its own module; this one re-exports their names so that
``from rgbde.calib.targets import X`` keeps working:

- ``rgbde.calib.boards``: ``Chessboard``, ``CharucoBoard``, ``CircleGrid``, ``parse_board``, ``target_from_dict``
  (and the board frame's convention);
- ``rgbde.calib.images``: ``expand_images``, ``read_image``, ``to_gray8``;
- ``rgbde.calib.detection``: ``detect``, ``detect_files``, ``Detection``, ``Observation``, ``usable``
  (every image gets a ``Detection``, detected or rejected with a reason);
- ``rgbde.calib.corners``: ``refine_corners``, ``saddle_refine``, ``as_points``;
- ``rgbde.calib.blur``: ``edge_blur_px``, ``edge_blur_px_charuco``.
"""

from __future__ import annotations

from rgbde.calib.blur import edge_blur_px, edge_blur_px_charuco
from rgbde.calib.boards import TARGET_KINDS, CharucoBoard, Chessboard, CircleGrid, Target, parse_board, target_from_dict
from rgbde.calib.corners import as_points, nearest_spacing, refine_circle_centres, refine_corners, saddle_refine
from rgbde.calib.detection import REJECT_REASONS, DetectOptions, Detection, Observation, detect, detect_files, usable
from rgbde.calib.images import JPEG_MAGIC, check_complete_jpeg, expand_images, read_image, to_gray8

__all__ = [
    "JPEG_MAGIC",
    "REJECT_REASONS",
    "TARGET_KINDS",
    "CharucoBoard",
    "Chessboard",
    "CircleGrid",
    "DetectOptions",
    "Detection",
    "Observation",
    "Target",
    "as_points",
    "check_complete_jpeg",
    "detect",
    "detect_files",
    "edge_blur_px",
    "edge_blur_px_charuco",
    "expand_images",
    "nearest_spacing",
    "parse_board",
    "read_image",
    "refine_circle_centres",
    "refine_corners",
    "saddle_refine",
    "target_from_dict",
    "to_gray8",
    "usable",
]
