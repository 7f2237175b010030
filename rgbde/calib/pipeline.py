"""From image files to calibration results: the steps the command line runs.

Each function reads files, detects the target (one ``Detection`` per image,
rejections listed), calibrates, and returns a result with a JSON-ready dict.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbde.calib.extrinsics import RigResult, calibrate_rig
from rgbde.calib.circle_bias import calibrate_intrinsics_target
from rgbde.calib.intrinsics import MIN_VIEWS, IntrinsicsResult
from rgbde.calib.targets import DetectOptions, Target, detect_files, expand_images, usable
from rgbde.errors import InputError
from rgbde.geometry import deg_from_rad, rotation_angle


@dataclass(frozen=True)
class IntrinsicsRun:
    target: Target
    detections: list
    result: IntrinsicsResult
    observations: list

    def to_dict(self) -> dict:
        d = self.result.to_dict()
        d["board"] = self.target.to_dict()
        d["images"] = [det.to_dict() for det in self.detections]
        d["rejected"] = [det.describe() for det in self.detections if not det.ok]
        return d


def calibrate_intrinsics_files(images, target: Target, *, model: str = "auto", folds: int | None = None,
                               options: DetectOptions = DetectOptions(), min_views: int = MIN_VIEWS) -> IntrinsicsRun:
    """Detect ``target`` in the images matched by ``images`` (glob or list) and calibrate."""
    paths = expand_images(images)
    detections = detect_files(paths, target, options=options)
    obs = usable(detections, target, min_views=min_views)
    result, obs = calibrate_intrinsics_target(obs, target, model=model, folds=folds)
    return IntrinsicsRun(target, detections, result, obs)


def view_key(path: str, *, pair_by: str, index: int):
    """The key that matches one view across cameras: the last number in the file name
    (``left07.png`` and ``right07.png`` -> 7), or the position in the sorted list."""
    if pair_by == "index":
        return index
    nums = re.findall(r"\d+", Path(path).stem)
    if not nums:
        raise InputError(path, "file name has no number to pair views by; use pair_by: index")
    return int(nums[-1])


@dataclass(frozen=True)
class RigRun:
    """A rig calibration: per-camera intrinsics runs and the joint adjustment."""

    target: Target
    intrinsics: dict  # name -> IntrinsicsRun
    observations: dict  # name -> {view: Observation}
    rig: RigResult

    def camera_entry(self, name: str) -> dict:
        cam = self.rig.cameras[name]
        intr = self.intrinsics[name].result
        return {
            "model": cam.distortion, "width": cam.width, "height": cam.height,
            "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
            "dist": [float(c) for c in cam.opencv_distortion()],
            "rms_px": self.rig.rms_px(name),
            "heldout_rms_px": intr.heldout_rms_px,
            "per_view_rms_px": {str(v): r for v, r in self.rig.per_view_rms_px(name).items()},
            "T_cam_ref": self.rig.T_cam_ref[name].tolist(),
            "baseline_to_reference_m": self.rig.baseline_m(name, self.rig.reference),
            "rotation_to_reference_deg": self.rig.rotation_deg(name, self.rig.reference),
            "intrinsics_only": {k: v for k, v in intr.to_dict().items() if k not in ("candidates", "camera")},
            "warnings": list(intr.warnings),
            "camera": cam.to_dict(),
        }

    def pair_entry(self, a: str, b: str) -> dict:
        """``T_a_b`` as R, t [m], baseline and rotation."""
        T = self.rig.T(a, b)
        return {"R": T[:3, :3].tolist(), "t": T[:3, 3].tolist(), "baseline_m": float(np.linalg.norm(T[:3, 3])),
                "rotation_deg": float(deg_from_rad(rotation_angle(T[:3, :3]))), f"T_{a}_{b}": T.tolist()}

    def to_dict(self) -> dict:
        names = list(self.rig.cameras)
        d = {"reference": self.rig.reference, "board": self.target.to_dict(),
             "cameras": {n: self.camera_entry(n) for n in names},
             "pnp_only": {n: self.rig.T_cam_ref_pnp[n].tolist() for n in names},
             "summary": self.rig.summary(),
             "pairs": {f"{a}_{b}": self.pair_entry(a, b) for i, a in enumerate(names) for b in names[:i]},
             "excluded_views": list(self.rig.excluded),
             "warnings": list(self.rig.warnings),
             "adjustment": self.rig.cost_history}
        # the RGB-D-E rig's names, when the cameras are called so
        for a, b in (("rgb", "depth"), ("event", "depth"), ("event", "rgb")):
            if a in names and b in names:
                d[f"T_{a}_{b}"] = self.rig.T(a, b).tolist()
        return d


def calibrate_rig_files(cameras: dict, target: Target, *, reference: str, models: dict | None = None,
                        pair_by: str = "number", refine_intrinsics: bool = True,
                        options: DetectOptions = DetectOptions(), min_views: int = MIN_VIEWS) -> RigRun:
    """``cameras``: {name: glob(s)}. Intrinsics per camera first (all its usable views),
    then the joint adjustment on the views matched across cameras by ``pair_by``."""
    models = models or {}
    runs, observations = {}, {}
    all_paths = {name: expand_images(images) for name, images in cameras.items()}
    if pair_by == "index" and len({len(p) for p in all_paths.values()}) > 1:
        counts = {n: len(p) for n, p in all_paths.items()}
        raise InputError("images", f"pair_by index needs as many images per camera, got {counts}; "
                                   "name files with matching numbers and use pair_by: number")
    for name, paths in all_paths.items():
        keys = [view_key(p, pair_by=pair_by, index=i) for i, p in enumerate(paths)]
        dup = {k for k in keys if keys.count(k) > 1}
        if dup:
            k = sorted(dup)[0]
            clash = [p for p, kk in zip(paths, keys) if kk == k]
            raise InputError(clash[1], f"pairs with {Path(clash[0]).name} (both view {k}); name files uniquely or use pair_by: index")
        detections = detect_files(paths, target, options=options)
        obs_list = usable(detections, target, min_views=min_views, what=f"{name} images")
        result, obs_list = calibrate_intrinsics_target(obs_list, target, model=models.get(name, "auto"))
        by_path = {o.name: o for o in obs_list}  # circle grids: the centres without their perspective bias
        observations[name] = {k: by_path[p] for p, k in zip(paths, keys) if p in by_path}
        runs[name] = IntrinsicsRun(target, detections, result, obs_list)
    cams = {n: runs[n].result.camera for n in cameras}
    rig = calibrate_rig(observations, cams, reference=reference, target=target, refine_intrinsics=refine_intrinsics,
                        min_views=min_views)
    return RigRun(target, runs, observations, rig)


def stereo_dict(run: RigRun, first: str, second: str) -> dict:
    """The stereo file: both cameras, and ``R``, ``t`` [m] of the second relative to the first."""
    d = run.to_dict()
    pair = run.pair_entry(second, first)
    d.update({"first": first, "second": second, "R": pair["R"], "t": pair["t"], "baseline_m": pair["baseline_m"],
              "rotation_deg": pair["rotation_deg"],
              "rms_px": {n: run.rig.rms_px(n) for n in (first, second)},
              "convention": f"p_{second} = R p_{first} + t (as cv2.stereoCalibrate's R, T), t in metres"})
    return d


__all__ = ["IntrinsicsRun", "RigRun", "calibrate_intrinsics_files", "calibrate_rig_files", "stereo_dict", "view_key"]
