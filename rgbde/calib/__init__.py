"""Calibration of the RGB-D-E rig (paper section 3): intrinsics, rig extrinsics,
depth correction, temporal sync, the Kinect factory calibration, and a synthetic
rig with known truth.

Modules, one job each: ``boards`` (chessboard, ChArUco), ``images`` (reading
calibration photos), ``detection`` (one result per image), ``corners`` (sub-pixel
refinement), ``blur`` (edge blur); ``targets`` re-exports those five; ``pnp``
(board poses, residuals), ``intrinsics`` (models, held-out errors, selection),
``extrinsics`` (PnP + bundle adjustment), ``kinect_factory`` (Azure Kinect
``calibration.json``), ``depth_correction``, ``sync``, ``synthetic``,
``overlay`` (the Fig. 3 check image), ``io`` (JSON / OpenCV YAML),
``rig_config`` (the rig YAML), ``pipeline`` (files -> results), ``report`` (PNGs).
Conventions: ``docs/conventions.md``; usage: ``docs/calibration.md``.
"""

from rgbde.calib.depth_correction import DepthCorrection, calibrate_depth, fit_depth_correction
from rgbde.calib.extrinsics import RigResult, calibrate_rig, transfer_errors, transfer_rms_per_view
from rgbde.calib.intrinsics import MODELS, IntrinsicsResult, calibrate_intrinsics, split_heldout_rms
from rgbde.calib.kinect_factory import KinectFactoryCalibration, load_kinect_calibration
from rgbde.calib.pnp import board_pose, residuals_px, rms_px
from rgbde.calib.sync import estimate_offset, pair_frames, paper_offset, synchronise
from rgbde.calib.targets import (
    CharucoBoard,
    Chessboard,
    DetectOptions,
    Detection,
    Observation,
    detect,
    detect_files,
    parse_board,
    usable,
)

__all__ = [
    "MODELS",
    "CharucoBoard",
    "Chessboard",
    "DepthCorrection",
    "DetectOptions",
    "Detection",
    "IntrinsicsResult",
    "KinectFactoryCalibration",
    "Observation",
    "RigResult",
    "board_pose",
    "calibrate_depth",
    "calibrate_intrinsics",
    "calibrate_rig",
    "detect",
    "detect_files",
    "estimate_offset",
    "fit_depth_correction",
    "load_kinect_calibration",
    "pair_frames",
    "paper_offset",
    "parse_board",
    "residuals_px",
    "rms_px",
    "split_heldout_rms",
    "synchronise",
    "transfer_errors",
    "transfer_rms_per_view",
    "usable",
]
