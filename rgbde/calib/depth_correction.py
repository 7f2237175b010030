"""Depth correction: a polynomial of the depth error against distance, fitted on
board corners (paper section 3.2).

For each view the board pose comes from the IR image by PnP (the Kinect's IR
and depth images share one camera); the depth the pose predicts at each corner
is compared with the depth map sampled there. The error ``measured - predicted``
is fitted as a polynomial (degree 2 by default) of the *measured* depth, the
only value known when the correction is applied:

    corrected = measured - error(measured)

Units: metres throughout; a depth of 0 means "no measurement" and stays 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbde.calib.pnp import board_pose
from rgbde.calib.targets import Observation
from rgbde.errors import InputError
from rgbde.geometry import CameraModel, mm_from_m, transform_points


@dataclass(frozen=True)
class DepthCorrection:
    """``error(z) = sum_k coeffs[k] z^k`` [m] of measured depth z [m]; ``apply`` removes it.

    ``z_range_m``: the measured depths the fit saw; outside it the polynomial is
    extrapolated (``apply`` clamps z to the range before evaluating the error,
    so a far pixel gets the error of the farthest fitted distance).

    Example:
        >>> corr = DepthCorrection((0.002, 0.006), 1, (0.5, 1.5))
        >>> float(corr.apply(np.array([1.0]))[0])
        0.992
    """

    coeffs: tuple
    degree: int
    z_range_m: tuple

    def error_m(self, z_m: np.ndarray) -> np.ndarray:
        """Depth error [m] at measured depth ``z_m`` (clamped to ``z_range_m``)."""
        z = np.clip(np.asarray(z_m, dtype=np.float64), *self.z_range_m)
        return np.polynomial.polynomial.polyval(z, np.asarray(self.coeffs))

    def apply(self, depth_m: np.ndarray) -> np.ndarray:
        """Corrected copy of a depth map (..., H, W) [m]; zeros (no data) stay zero;
        the input is not modified; float32 in, float32 out."""
        depth = np.asarray(depth_m)
        valid = np.isfinite(depth) & (depth > 0)
        out = np.array(depth, dtype=np.float64, copy=True)
        out[valid] = out[valid] - self.error_m(out[valid])
        return out.astype(depth.dtype if depth.dtype.kind == "f" else np.float64)

    def to_dict(self) -> dict:
        return {"model": "polynomial error(measured depth) [m]; corrected = measured - error",
                "degree": self.degree, "coeffs_ascending_m": [float(c) for c in self.coeffs],
                "z_range_m": [float(z) for z in self.z_range_m]}

    @classmethod
    def from_dict(cls, d: dict, *, where: str = "depth correction") -> "DepthCorrection":
        try:
            coeffs = tuple(float(c) for c in d["coeffs_ascending_m"])
            return cls(coeffs, int(d.get("degree", len(coeffs) - 1)), tuple(float(z) for z in d["z_range_m"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(where, f"not a depth correction ({exc})") from None


@dataclass(frozen=True)
class CornerDepths:
    """Depth samples at board corners: predicted by the board pose and measured."""

    z_pred_m: np.ndarray  # (N,)
    z_meas_m: np.ndarray  # (N,)
    view: np.ndarray  # (N,) view index

    @property
    def error_m(self) -> np.ndarray:
        return self.z_meas_m - self.z_pred_m

    def subset(self, mask) -> "CornerDepths":
        return CornerDepths(self.z_pred_m[mask], self.z_meas_m[mask], self.view[mask])

    @staticmethod
    def concat(parts: list["CornerDepths"]) -> "CornerDepths":
        if not parts:
            return CornerDepths(np.zeros(0), np.zeros(0), np.zeros(0, int))
        return CornerDepths(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("z_pred_m", "z_meas_m", "view")))


def sample_depth(depth_m: np.ndarray, pixels: np.ndarray, *, window: int = 0) -> np.ndarray:
    """Depth (N,) [m] at sub-pixel positions (N, 2); NaN where data is missing.

    ``window=0``: bilinear interpolation of the four neighbours (NaN if any is
    missing); ``window=k``: median of the valid pixels in the (2k+1)^2
    neighbourhood of the nearest pixel.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    h, w = d.shape
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(px), np.nan)
    if window > 0:
        for n, (u, v) in enumerate(px):
            iu, iv = int(round(u)), int(round(v))
            patch = d[max(0, iv - window):iv + window + 1, max(0, iu - window):iu + window + 1]
            vals = patch[np.isfinite(patch) & (patch > 0)]
            if vals.size:
                out[n] = np.median(vals)
        return out
    valid = np.isfinite(d) & (d > 0)
    for n, (u, v) in enumerate(px):
        if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
            continue
        u0, v0 = min(int(np.floor(u)), w - 2), min(int(np.floor(v)), h - 2)
        a, b = u - u0, v - v0
        wts = np.array([[(1 - a) * (1 - b), a * (1 - b)], [(1 - a) * b, a * b]])
        q = d[v0:v0 + 2, u0:u0 + 2]
        used = wts > 1e-12
        if np.all(valid[v0:v0 + 2, u0:u0 + 2][used]):
            out[n] = float(np.sum(np.where(used, q, 0.0) * wts))
    return out


def corner_depths(depth_m: np.ndarray, camera: CameraModel, obs: Observation, *, view: int = 0,
                  T_cam_board: np.ndarray | None = None, window: int = 0) -> CornerDepths:
    """Predicted and measured depth at the corners of one view.

    ``T_cam_board`` defaults to the PnP pose of ``obs`` in ``camera``; corners
    without a depth measurement are left out (and counted by the caller).
    """
    d = np.asarray(depth_m)
    if d.shape != (camera.height, camera.width):
        raise InputError(obs.name, f"depth map is {d.shape[1]}x{d.shape[0]}, the camera is {camera.width}x{camera.height}")
    T = board_pose(camera, obs) if T_cam_board is None else np.asarray(T_cam_board)
    p = transform_points(T, obs.object_points)
    z_pred = p[:, 2]
    z_meas = sample_depth(d, camera.project(p), window=window)
    ok = np.isfinite(z_meas)
    return CornerDepths(z_pred[ok], z_meas[ok], np.full(int(ok.sum()), view))


def fit_depth_correction(samples: CornerDepths, *, degree: int = 2, outlier_mad: float = 5.0) -> DepthCorrection:
    """Least-squares polynomial of the error against measured depth, with two
    rounds of rejecting samples more than ``outlier_mad`` robust sigmas off."""
    if not 0 <= degree <= 5:
        raise InputError("--degree", f"polynomial degree must be 0..5, got {degree}")
    if len(samples.z_meas_m) < degree + 2:
        raise InputError("depth", f"{len(samples.z_meas_m)} corner depths are too few for a degree-{degree} fit")
    z, e = samples.z_meas_m, samples.error_m
    keep = np.ones(len(z), bool)
    for _ in range(3):
        c = np.polynomial.polynomial.polyfit(z[keep], e[keep], degree)
        r = e - np.polynomial.polynomial.polyval(z, c)
        sigma = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep]))) + 1e-9
        keep = np.abs(r) <= outlier_mad * sigma
    c = np.polynomial.polynomial.polyfit(z[keep], e[keep], degree)
    return DepthCorrection(tuple(float(x) for x in c), int(degree), (float(z[keep].min()), float(z[keep].max())))


def error_stats(samples: CornerDepths, correction: DepthCorrection | None = None) -> dict:
    """Mean absolute and mean (signed) error [m] before and, with ``correction``, after."""
    e = samples.error_m
    out = {"n": int(len(e)), "mae_before_m": float(np.mean(np.abs(e))) if len(e) else float("nan"),
           "mean_before_m": float(np.mean(e)) if len(e) else float("nan")}
    if correction is not None:
        after = correction.apply(samples.z_meas_m) - samples.z_pred_m
        out["mae_after_m"] = float(np.mean(np.abs(after))) if len(e) else float("nan")
        out["mean_after_m"] = float(np.mean(after)) if len(e) else float("nan")
    return out


@dataclass(frozen=True)
class DepthCalibration:
    """A fitted correction, the samples it came from and its numbers (train and held-out)."""

    correction: DepthCorrection
    train: CornerDepths
    test: CornerDepths
    train_stats: dict
    test_stats: dict
    view_names: list

    def to_dict(self) -> dict:
        mm = {k: (float(mm_from_m(v)) if k.endswith("_m") else v) for k, v in self.test_stats.items()}
        return {"correction": self.correction.to_dict(), "train": self.train_stats, "heldout": self.test_stats,
                "heldout_mae_before_mm": mm.get("mae_before_m"), "heldout_mae_after_mm": mm.get("mae_after_m"),
                "views": list(self.view_names)}


def calibrate_depth(depth_maps: list[np.ndarray], camera: CameraModel, observations: list[Observation], *,
                    degree: int = 2, heldout_every: int = 4, window: int = 0) -> DepthCalibration:
    """Fit a depth correction from IR board views and their depth maps.

    Every ``heldout_every``-th view (1st, 5th, ...) is held out as the test set
    (0 = no test set); the correction is fitted on the others.
    """
    if len(depth_maps) != len(observations):
        raise InputError("depth", f"{len(depth_maps)} depth maps for {len(observations)} board views")
    parts = []
    for i, (d, o) in enumerate(zip(depth_maps, observations)):
        s = corner_depths(d, camera, o, view=i, window=window)
        if len(s.z_meas_m) == 0:
            raise InputError(o.name, "no board corner has a depth measurement in its depth map")
        parts.append(s)
    samples = CornerDepths.concat(parts)
    test_mask = (samples.view % heldout_every == 0) if heldout_every and len(observations) >= 2 else np.zeros(len(samples.view), bool)
    train, test = samples.subset(~test_mask), samples.subset(test_mask)
    correction = fit_depth_correction(train, degree=degree)
    return DepthCalibration(correction, train, test, error_stats(train, correction), error_stats(test, correction),
                            [o.name for o in observations])


__all__ = [
    "CornerDepths",
    "DepthCalibration",
    "DepthCorrection",
    "calibrate_depth",
    "corner_depths",
    "error_stats",
    "fit_depth_correction",
    "sample_depth",
]
