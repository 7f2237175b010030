"""Intrinsic calibration (Zhang's method through OpenCV) with held-out errors
and model selection.

Models (``rgbde.geometry.camera``): ``"k1k2"``, ``"5"`` (OpenCV's default)
and ``"rational"`` (k1..k6, p1, p2: the paper's 6 radial + 2 tangential);
``"auto"`` fits all three and keeps the one with the lowest held-out
(cross-validated) reprojection error, preferring the simpler model unless the
richer one is clearly better, and never a model that overfits.

A model overfits when its held-out error is worse than a simpler model's, when
its coefficients have absurd sizes (with 11-13 views OpenCV's rational fit
gives k values in the tens or hundreds), or when its radial distortion folds
back (stops growing with radius) inside the field of view.

Held-out error: the views are split into folds (leave-one-out up to 15 views,
10 folds above); each fold is held out in turn, the camera is fitted on the
others, the held-out views' board poses are found by PnP with that camera, and
their residuals are pooled into one RMS [px].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from rgbde.calib.pnp import board_pose, residuals_px, rms_px
from rgbde.calib.targets import Observation
from rgbde.errors import InputError
from rgbde.geometry import CameraModel, pose_from_rotvec_translation

MODELS = ("k1k2", "5", "rational")

#: Parameters of each model, in the order of ``param_names`` and OpenCV's std devs.
PARAM_NAMES = {
    "k1k2": ("fx", "fy", "cx", "cy", "k1", "k2"),
    "5": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"),
    "rational": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
}
_OPENCV_STD_INDEX = {"fx": 0, "fy": 1, "cx": 2, "cy": 3, "k1": 4, "k2": 5, "p1": 6, "p2": 7,
                     "k3": 8, "k4": 9, "k5": 10, "k6": 11}

#: |radial coefficient| above which a fit is called absurd (real lenses, even the
#: Azure Kinect's rational fits, stay below about 5).
ABSURD_RADIAL = 10.0
#: |tangential coefficient| above which a fit is called absurd.
ABSURD_TANGENTIAL = 0.05
#: A richer model must lower the held-out RMS by this fraction to be preferred.
AUTO_MIN_GAIN = 0.01
MIN_VIEWS = 4


@dataclass(frozen=True)
class ModelFit:
    """One distortion model fitted to all views, with its held-out errors."""

    model: str
    camera: CameraModel
    rms_px: float
    per_view_rms_px: np.ndarray  # (V,)
    std_devs: dict  # parameter name -> standard deviation (px for fx..cy, unitless for k, p)
    T_cam_board: np.ndarray  # (V, 4, 4)
    residuals: list  # V arrays (N_v, 2) [px]
    heldout_rms_px: float
    heldout_per_view_rms_px: np.ndarray  # (V,) each view's RMS when it was held out
    overfit: list = field(default_factory=list)  # reasons this fit overfits (empty: fine)


@dataclass(frozen=True)
class IntrinsicsResult:
    """Calibration of one camera: the chosen fit plus every candidate's numbers."""

    camera: CameraModel
    model: str
    view_names: list
    fit: ModelFit
    candidates: dict  # model -> ModelFit (all that were fitted)
    selection: str  # why this model (for people)
    warnings: list
    folds: int

    @property
    def rms_px(self) -> float:
        return self.fit.rms_px

    @property
    def heldout_rms_px(self) -> float:
        return self.fit.heldout_rms_px

    @property
    def per_view_rms_px(self) -> np.ndarray:
        return self.fit.per_view_rms_px

    def to_dict(self) -> dict:
        """JSON-ready dict in SI units (pixels for image quantities)."""
        cam = self.camera
        d = {
            "model": self.model,
            "width": cam.width,
            "height": cam.height,
            "fx": cam.fx,
            "fy": cam.fy,
            "cx": cam.cx,
            "cy": cam.cy,
            "dist": [float(c) for c in cam.opencv_distortion()],
            "dist_order": "OpenCV: k1, k2, p1, p2[, k3[, k4, k5, k6]]",
            "rms_px": self.rms_px,
            "heldout_rms_px": self.heldout_rms_px,
            "heldout_folds": self.folds,
            "per_view_rms_px": [float(x) for x in self.per_view_rms_px],
            "heldout_per_view_rms_px": [float(x) for x in self.fit.heldout_per_view_rms_px],
            "views": [str(v) for v in self.view_names],
            "std_devs": {k: float(v) for k, v in self.fit.std_devs.items()},
            "warnings": list(self.warnings),
            "selection": self.selection,
            "candidates": {
                m: {"rms_px": f.rms_px, "heldout_rms_px": f.heldout_rms_px,
                    "fx": f.camera.fx, "fy": f.camera.fy, "cx": f.camera.cx, "cy": f.camera.cy,
                    "dist": [float(c) for c in f.camera.opencv_distortion()], "overfit": list(f.overfit)}
                for m, f in self.candidates.items()
            },
            "camera": cam.to_dict(),
        }
        return d


# ------------------------------------------------------------------ fitting


def _flags(model: str) -> int:
    import cv2

    if model == "k1k2":
        return cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
    if model == "5":
        return 0
    if model == "rational":
        return cv2.CALIB_RATIONAL_MODEL
    raise InputError("--model", f"unknown distortion model {model!r}; expected one of {list(MODELS) + ['auto']}")


def _camera_from_opencv(model: str, K: np.ndarray, dist: np.ndarray, size: tuple[int, int]) -> CameraModel:
    d = np.zeros(8)
    dist = np.asarray(dist, dtype=np.float64).ravel()
    d[: min(8, dist.size)] = dist[:8]
    coeffs = {"k1k2": d[:2], "5": d[:5], "rational": d[:8]}[model]
    return CameraModel(size[0], size[1], K[0, 0], K[1, 1], K[0, 2], K[1, 2], model, tuple(coeffs))


def fit_camera(observations: list[Observation], model: str, image_size: tuple[int, int]):
    """Fit one model to all views with ``cv2.calibrateCameraExtended``.

    Returns ``(camera, rms_px, per_view_rms_px (V,), std_devs dict, T_cam_board (V, 4, 4))``.
    """
    import cv2

    flags = _flags(model)
    if len(observations) < 1:
        raise InputError("views", "no view to calibrate from")
    obj = [np.ascontiguousarray(o.object_points, dtype=np.float32) for o in observations]
    img = [np.ascontiguousarray(o.image_points, dtype=np.float32) for o in observations]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, K, dist, rvecs, tvecs, std_in, _std_ex, per_view = cv2.calibrateCameraExtended(
            obj, img, tuple(int(s) for s in image_size), None, None, flags=flags, criteria=crit)
    except cv2.error as exc:
        raise InputError("views", f"OpenCV could not calibrate from these {len(observations)} views: "
                                  f"{str(exc).strip().splitlines()[-1]}") from None
    camera = _camera_from_opencv(model, K, dist, image_size)
    std_in = np.asarray(std_in, dtype=np.float64).ravel()
    std = {name: float(std_in[_OPENCV_STD_INDEX[name]]) for name in PARAM_NAMES[model]}
    poses = np.stack([pose_from_rotvec_translation(np.ravel(r), np.ravel(t)) for r, t in zip(rvecs, tvecs)])
    return camera, float(rms), np.asarray(per_view, dtype=np.float64).ravel(), std, poses


def fold_indices(n_views: int, folds: int | None = None) -> list[np.ndarray]:
    """Views held out together: leave-one-out up to 15 views, else 10 interleaved folds."""
    k = (n_views if n_views <= 15 else 10) if folds is None else int(folds)
    if not 2 <= k <= n_views:
        raise InputError("folds", f"need 2 to {n_views} folds for {n_views} views, got {k}")
    return [np.arange(i, n_views, k) for i in range(k)]


def heldout_residuals(observations: list[Observation], model: str, image_size: tuple[int, int],
                      test: np.ndarray, train: np.ndarray) -> list[np.ndarray]:
    """Residuals (N_v, 2) [px] of the ``test`` views, with the camera fitted on ``train``
    and each test view's board pose by PnP."""
    camera = fit_camera([observations[i] for i in train], model, image_size)[0]
    out = []
    for i in test:
        T = board_pose(camera, observations[i])
        out.append(residuals_px(camera, T, observations[i]))
    return out


def split_heldout_rms(observations: list[Observation], model: str, image_size: tuple[int, int],
                      train: list[int], test: list[int]) -> float:
    """Pooled RMS [px] of the ``test`` views with the camera fitted on ``train`` (one split)."""
    return rms_px(heldout_residuals(observations, model, image_size, np.asarray(test), np.asarray(train)))


def fit_model(observations: list[Observation], model: str, image_size: tuple[int, int],
              *, folds: int | None = None) -> ModelFit:
    """Fit ``model`` to all views and cross-validate it; flags signs of overfitting."""
    camera, rms, per_view, std, poses = fit_camera(observations, model, image_size)
    residuals = [residuals_px(camera, T, o) for T, o in zip(poses, observations)]
    n = len(observations)
    held: list[np.ndarray | None] = [None] * n
    for test in fold_indices(n, folds):
        train = np.setdiff1d(np.arange(n), test)
        for i, r in zip(test, heldout_residuals(observations, model, image_size, test, train)):
            held[i] = r
    heldout_rms = rms_px(held)
    heldout_per_view = np.array([rms_px(r) for r in held])
    overfit = coefficient_problems(camera, observations, poses)
    return ModelFit(model, camera, rms, np.array([rms_px(r) for r in residuals]), std, poses, residuals,
                    heldout_rms, heldout_per_view, overfit)


# ------------------------------------------------------------- overfitting


def coefficient_problems(camera: CameraModel, observations: list[Observation] | None = None,
                         poses: np.ndarray | None = None) -> list[str]:
    """Reasons the distortion coefficients are implausible (empty when they look fine):
    absurd sizes, or a radial distortion that folds back inside the field of view."""
    problems = []
    d = camera._full_coeffs()  # k1, k2, p1, p2, k3, k4, k5, k6
    radial = {"k1": d[0], "k2": d[1], "k3": d[4], "k4": d[5], "k5": d[6], "k6": d[7]}
    big = {k: v for k, v in radial.items() if abs(v) > ABSURD_RADIAL}
    if big:
        problems.append("coefficients of absurd size (" + ", ".join(f"{k}={v:.3g}" for k, v in big.items())
                        + f"; |k| > {ABSURD_RADIAL:g})")
    tang = {k: v for k, v in (("p1", d[2]), ("p2", d[3])) if abs(v) > ABSURD_TANGENTIAL}
    if tang:
        problems.append("tangential coefficients of absurd size (" + ", ".join(f"{k}={v:.3g}" for k, v in tang.items()) + ")")
    r_max = field_radius(camera, observations, poses)
    fold = radial_fold_radius(camera, r_max)
    if fold is not None:
        problems.append(f"radial distortion folds back at normalised radius {fold:.3f} inside the field of view "
                        f"(which reaches {r_max:.3f})")
    return problems


def field_radius(camera: CameraModel, observations=None, poses=None) -> float:
    """Largest normalised (undistorted) radius the calibration must cover: the
    observed corners' (through their board poses) or the image corners' by the pinhole model."""
    w, h = camera.width, camera.height
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    xy = (corners - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
    r = float(np.max(np.linalg.norm(xy, axis=1)))
    if observations is not None and poses is not None:
        for T, o in zip(poses, observations):
            p = o.object_points @ T[:3, :3].T + T[:3, 3]
            r = max(r, float(np.max(np.linalg.norm(p[:, :2] / p[:, 2:3], axis=1))))
    return r


def radial_fold_radius(camera: CameraModel, r_max: float) -> float | None:
    """First normalised radius in (0, r_max] where r * radial(r) stops increasing, or None."""
    d = camera._full_coeffs()
    k1, k2, k3, k4, k5, k6 = d[0], d[1], d[4], d[5], d[6], d[7]
    r = np.linspace(0.0, r_max, 2001)
    r2 = r * r
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    rd = r * radial
    bad = np.flatnonzero((np.diff(rd) <= 0) | ~np.isfinite(rd[1:]))
    return None if bad.size == 0 else float(r[bad[0] + 1])


# -------------------------------------------------------------- calibration


def calibrate_intrinsics(observations: list[Observation], *, model: str = "auto", folds: int | None = None,
                         min_views: int = MIN_VIEWS) -> IntrinsicsResult:
    """Calibrate one camera from board observations (one per image, all the same size).

    ``model``: ``"k1k2"``, ``"5"``, ``"rational"`` or ``"auto"``. For an explicit
    model the next simpler one is fitted too, so that an overfit can be told.
    Raises ``InputError`` for too few views or mixed image sizes.
    """
    if model != "auto":
        _flags(model)  # validates the name
    if len(observations) < min_views:
        raise InputError("views", f"{len(observations)} usable views; intrinsic calibration with held-out "
                                  f"errors needs at least {min_views}")
    sizes = {o.image_size for o in observations}
    if len(sizes) > 1:
        first = observations[0]
        other = next(o for o in observations if o.image_size != first.image_size)
        raise InputError(other.name, f"image size {other.image_size[0]}x{other.image_size[1]} differs from "
                                     f"{first.name}'s {first.image_size[0]}x{first.image_size[1]}")
    image_size = observations[0].image_size
    names = [o.name for o in observations]
    n_folds = len(fold_indices(len(observations), folds))

    if model == "auto":
        to_fit = list(MODELS)
    else:
        i = MODELS.index(model)
        to_fit = list(MODELS[max(0, i - 1): i + 1])
    fits = _mark_heldout_overfit({m: fit_model(observations, m, image_size, folds=folds) for m in to_fit})

    if model == "auto":
        chosen, selection = _select(fits, len(observations))
    else:
        chosen = model
        selection = f"model {model!r} as asked"
    fit = fits[chosen]
    warnings = [f"{chosen}: {p}" for p in fit.overfit]
    if fit.overfit:
        warnings[-1] += f" — with {len(observations)} views the {chosen} model overfits; try --model auto or more views"
    warnings += _quality_warnings(fit, names)
    return IntrinsicsResult(fit.camera, chosen, names, fit, fits, selection, warnings, n_folds)


def _mark_heldout_overfit(fits: dict) -> dict:
    """The fits, with 'held-out error worse than a simpler model's' added to their overfit reasons."""
    order = [m for m in MODELS if m in fits]
    out = {}
    for i, m in enumerate(order):
        reasons = list(fits[m].overfit)
        for simpler in order[:i]:
            if fits[m].heldout_rms_px > fits[simpler].heldout_rms_px:
                reasons.append(f"held-out RMS {fits[m].heldout_rms_px:.4f} px is worse than "
                               f"{fits[simpler].heldout_rms_px:.4f} px of the simpler {simpler!r} model")
                break
        out[m] = dataclasses.replace(fits[m], overfit=reasons)
    return out


def _select(fits: dict, n_views: int) -> tuple[str, str]:
    """The simplest acceptable model whose held-out RMS is within AUTO_MIN_GAIN of the best."""
    ok = [m for m in MODELS if m in fits and not fits[m].overfit]
    note = ""
    if not ok:
        ok = ["k1k2"]
        note = " (every model shows signs of overfitting: the simplest is kept; add views)"
    best = min(ok, key=lambda m: fits[m].heldout_rms_px)
    limit = fits[best].heldout_rms_px * (1 + AUTO_MIN_GAIN)
    chosen = next(m for m in MODELS if m in ok and fits[m].heldout_rms_px <= limit)
    lines = [f"auto: chose {chosen!r} by held-out (cross-validated) reprojection error over {n_views} views{note}:"]
    for m in MODELS:
        f = fits[m]
        if m == chosen:
            tag = "chosen"
        elif f.overfit:
            tag = "overfits: " + "; ".join(f.overfit)
        elif MODELS.index(m) < MODELS.index(chosen):
            tag = f"{chosen!r} lowers the held-out error by {1 - fits[chosen].heldout_rms_px / f.heldout_rms_px:.1%}"
        elif f.heldout_rms_px <= limit:
            tag = f"not {AUTO_MIN_GAIN:.0%} better than {chosen!r}: the simpler model wins"
        else:
            tag = "higher held-out error"
        lines.append(f"  {m:>8}: train RMS {f.rms_px:.4f} px, held-out RMS {f.heldout_rms_px:.4f} px — {tag}")
    return chosen, "\n".join(lines)


def _quality_warnings(fit: ModelFit, names: list[str]) -> list[str]:
    out = []
    cam, std = fit.camera, fit.std_devs
    for f in ("fx", "fy"):
        if std.get(f, 0.0) > 0.01 * getattr(cam, f):
            out.append(f"{f} is poorly constrained (std {std[f]:.1f} px, > 1%): add views tilted by 30-45 deg")
    for c, size in (("cx", cam.width), ("cy", cam.height)):
        if std.get(c, 0.0) > 0.02 * size:
            out.append(f"{c} is poorly constrained (std {std[c]:.1f} px): add views near the image corners")
    med = float(np.median(fit.per_view_rms_px))
    for name, r in zip(names, fit.per_view_rms_px):
        if r > 3 * med and r > 0.5:
            out.append(f"{name}: view RMS {r:.3f} px is {r / med:.1f}x the median: check its corners")
    return out


__all__ = [
    "MODELS",
    "PARAM_NAMES",
    "IntrinsicsResult",
    "ModelFit",
    "calibrate_intrinsics",
    "coefficient_problems",
    "fit_camera",
    "fit_model",
    "fold_indices",
    "heldout_residuals",
    "radial_fold_radius",
    "split_heldout_rms",
]
