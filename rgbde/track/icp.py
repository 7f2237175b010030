"""The classical peer: Open3D point-to-plane ICP of the visible model against the depth.

``refine_pose_icp`` is one ICP correction: it renders the object at the
estimate (depth + mask) to get the model points visible from the camera,
back-projects the measured depth in a box around the estimate, and aligns the
two with Open3D's point-to-plane ICP; the correction is applied on the left
(``T_new = dT T_init``). ``IcpTracker`` runs it once per frame from the
previous pose; the ``*+icp`` trackers (``rgbde.track.refine``) run it after
the learned tracker's step and keep it only when ``Acceptance`` says the fit
got better. Without enough depth (occlusion, holes, object leaving the view)
the pose is kept and the step is not accepted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbde.geometry import (
    CameraModel,
    box_crop,
    compose,
    invert,
    rotation_error_deg,
    transform_points,
    translation_error_m,
)
from rgbde.track.base import Observation, object_in_view


def backproject(depth: np.ndarray, camera: CameraModel, mask: np.ndarray | None = None,
                window: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """3D points (P, 3) [m] of the valid depth pixels (inside ``mask`` / ``window`` = (u0, v0, u1, v1))."""
    d = np.asarray(depth, dtype=np.float64)
    u0, v0, u1, v1 = (0, 0, d.shape[1], d.shape[0]) if window is None else window
    sub = d[v0:v1, u0:u1]
    valid = sub > 0
    if mask is not None:
        valid &= mask[v0:v1, u0:u1]
    v, u = np.nonzero(valid)
    px = np.stack([u + u0, v + v0], axis=1).astype(np.float64)
    return camera.pinhole().unproject(px, sub[v, u])


@dataclass(frozen=True)
class IcpSettings:
    """How one ICP correction runs.

    Attributes:
        max_correspondence_m: ICP's correspondence distance [m].
        iterations: ICP iterations.
        voxel_m: down-sampling of both clouds [m] (speed).
        min_points: fewer model or measured points than this: no correction.
        min_fitness: a final ICP fitness (share of model points with a
            correspondence) below this: no correction.
        box_factor: the measured depth is taken in a square box of
            ``box_factor * diameter`` around the estimate, and within one
            diameter of its depth.
    """

    max_correspondence_m: float = 0.02
    iterations: int = 30
    voxel_m: float = 0.004
    min_points: int = 50
    min_fitness: float = 0.3
    box_factor: float = 1.5


@dataclass(frozen=True)
class Acceptance:
    """When an ICP correction replaces the pose it started from (``refine_pose_icp(..., accept=...)``).

    The fit of a pose is measured on the model points visible at the starting
    pose against the measured points: a model point is an *inlier* when its
    nearest measured point lies within ``inlier_m``; the *inlier ratio* is the
    share of inliers, the *residual* the median point-to-plane distance of the
    inliers (the measured surface's normals). The correction is kept when it
    moves the object centre by at most ``max_translation_m`` and turns it by
    at most ``max_rotation_deg``, the inlier ratio drops by at most
    ``max_ratio_drop`` and the residual rises by at most
    ``max_residual_rise_m``.

    The defaults (docs/tracking.md, "ICP after the nets"): a correction of at
    most 2 cm / 15 deg leaves a pose within the learned trackers' typical
    1-2 mm / 1-2 deg of the truth inside the failure thresholds (3 cm /
    20 deg) even when the correction is wrong; a 5 mm inlier distance is the
    4 mm voxel's spacing plus the depth noise; a correct 4 deg correction on
    clean depth still drops the inlier ratio by 0.3 points (silhouette points
    change sides), an occluder pulling ICP away by 9: a 2-point allowance.
    """

    max_translation_m: float = 0.02
    max_rotation_deg: float = 15.0
    inlier_m: float = 0.005
    max_ratio_drop: float = 0.02
    max_residual_rise_m: float = 0.0


@dataclass(frozen=True)
class IcpStats:
    """What one ``refine_pose_icp`` call saw.

    ``reason``: ``"accepted"``, or why not: ``"no depth"``, ``"out of view"``,
    ``"few points"``, ``"low fitness"``, ``"too large"``, ``"worse fit"``.
    Fit fields (``None`` when not measured): inlier ratios in [0, 1] and
    median point-to-plane residuals [m] before/after; ``correction_m`` /
    ``correction_deg``: how far ICP moved the object centre and turned it.
    """

    reason: str
    model_points: int = 0
    scene_points: int = 0
    fitness: float | None = None
    correction_m: float | None = None
    correction_deg: float | None = None
    ratio_before: float | None = None
    ratio_after: float | None = None
    residual_before_m: float | None = None
    residual_after_m: float | None = None


def visible_clouds(depth: np.ndarray, camera: CameraModel, mesh, T_cam_obj: np.ndarray, diameter_m: float,
                   renderer, box_factor: float = 1.5):
    """Model points visible at ``T_cam_obj`` and measured points near it, both (P, 3) in the camera frame [m].

    ``(None, None)`` when the box around the estimate has no pixels in the image.
    """
    win = box_crop(camera, T_cam_obj, box_factor * diameter_m)
    u0 = int(np.clip(np.floor(win.left), 0, camera.width))
    v0 = int(np.clip(np.floor(win.top), 0, camera.height))
    u1 = int(np.clip(np.ceil(win.left + win.side), 0, camera.width))
    v1 = int(np.clip(np.ceil(win.top + win.side), 0, camera.height))
    if u1 - u0 < 2 or v1 - v0 < 2:
        return None, None
    pinhole = camera.pinhole()
    rendered = renderer.render(mesh, T_cam_obj, pinhole, ambient_ratio=1.0)
    model_cam = backproject(rendered.depth, pinhole, rendered.mask, (u0, v0, u1, v1))
    scene = backproject(depth, camera, None, (u0, v0, u1, v1))
    # Keep measurements within the object's depth range (drops the background).
    z0 = T_cam_obj[2, 3]
    scene = scene[np.abs(scene[:, 2] - z0) < diameter_m] if len(scene) else scene
    return model_cam, scene


def fit_quality(src, dst, dT: np.ndarray, inlier_m: float) -> tuple[float, float]:
    """``(inlier ratio, median point-to-plane residual [m])`` of Open3D clouds ``src`` moved by ``dT``.

    ``dst`` must carry normals. The residual is ``inf`` without inliers.
    """
    import open3d as o3d

    ev = o3d.pipelines.registration.evaluate_registration(src, dst, inlier_m, dT)
    corr = np.asarray(ev.correspondence_set)
    n_src = len(src.points)
    if len(corr) == 0 or n_src == 0:
        return 0.0, float("inf")
    p = transform_points(dT, np.asarray(src.points)[corr[:, 0]])
    q = np.asarray(dst.points)[corr[:, 1]]
    n = np.asarray(dst.normals)[corr[:, 1]]
    return len(corr) / n_src, float(np.median(np.abs(np.sum((p - q) * n, axis=1))))


def refine_pose_icp(depth: np.ndarray | None, camera: CameraModel, mesh, T_init: np.ndarray, *, diameter_m: float,
                    renderer, settings: IcpSettings = IcpSettings(),
                    accept: Acceptance | None = None) -> tuple[np.ndarray, bool, IcpStats]:
    """One point-to-plane ICP correction of ``T_init`` (4, 4) against the measured ``depth`` (H, W) [m].

    Args:
        depth: registered to ``camera``, 0 = missing (``None``: no depth).
        camera: the camera the depth is registered to.
        mesh: the object's ``rgbde.render.Mesh`` (its points visible at ``T_init`` are aligned).
        T_init: the starting pose ``T_cam_obj`` [m].
        diameter_m: object width [m]; sets the box of measured depth around ``T_init``.
        renderer: a ``rgbde.render.Renderer``.
        accept: ``None``: keep any correction ICP converges to (``settings.min_fitness``);
            otherwise keep it only as ``Acceptance`` says.

    Returns:
        ``(T_cam_obj, accepted, stats)``: the corrected pose when accepted,
        else a copy of ``T_init``.
    """
    import open3d as o3d

    T_init = np.array(T_init, dtype=np.float64)
    if depth is None:
        return T_init, False, IcpStats("no depth")
    if not object_in_view(camera, T_init):
        return T_init, False, IcpStats("out of view")
    model, scene = visible_clouds(depth, camera, mesh, T_init, diameter_m, renderer, settings.box_factor)
    if model is None or len(model) < settings.min_points or len(scene) < settings.min_points:
        return T_init, False, IcpStats("few points", 0 if model is None else len(model),
                                       0 if scene is None else len(scene))
    voxel = settings.voxel_m
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model)).voxel_down_sample(voxel)
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene)).voxel_down_sample(voxel)
    dst.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel, max_nn=30))
    result = o3d.pipelines.registration.registration_icp(
        src, dst, settings.max_correspondence_m, np.eye(4),
        o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=settings.iterations),
    )
    dT = np.asarray(result.transformation)
    T_new = compose(dT, T_init)
    counts = {"model_points": len(model), "scene_points": len(scene), "fitness": float(result.fitness),
              "correction_m": float(translation_error_m(T_new, T_init)),
              "correction_deg": float(rotation_error_deg(T_new, T_init))}
    if result.fitness < settings.min_fitness:
        return T_init, False, IcpStats("low fitness", **counts)
    if accept is None:
        return T_new, True, IcpStats("accepted", **counts)
    ratio_0, res_0 = fit_quality(src, dst, np.eye(4), accept.inlier_m)
    ratio_1, res_1 = fit_quality(src, dst, dT, accept.inlier_m)
    counts.update(ratio_before=ratio_0, ratio_after=ratio_1, residual_before_m=res_0, residual_after_m=res_1)
    if counts["correction_m"] > accept.max_translation_m or counts["correction_deg"] > accept.max_rotation_deg:
        return T_init, False, IcpStats("too large", **counts)
    if ratio_1 < ratio_0 - accept.max_ratio_drop or res_1 > res_0 + accept.max_residual_rise_m:
        return T_init, False, IcpStats("worse fit", **counts)
    return T_new, True, IcpStats("accepted", **counts)


class IcpFitter:
    """``refine_pose_icp`` bound to one object, camera, renderer and settings: ``fit(depth, T_init, accept)``.

    Args:
        mesh: the object's ``rgbde.render.Mesh``.
        diameter_m: object width [m]; sets the search box around the starting pose.
        camera: the camera the depth is registered to.
        renderer: a ``rgbde.render.Renderer`` (default: a new one).
        settings: ICP's parameters (``IcpSettings``).
    """

    def __init__(self, mesh, diameter_m: float, camera: CameraModel, *, renderer=None,
                 settings: IcpSettings = IcpSettings()):
        from rgbde.render import Renderer

        self.mesh = mesh
        self.diameter_m = float(diameter_m)
        self.camera = camera
        self.renderer = renderer or Renderer()
        self.settings = settings

    def __call__(self, depth: np.ndarray | None, T_init: np.ndarray,
                 accept: Acceptance | None = None) -> tuple[np.ndarray, bool, IcpStats]:
        """``refine_pose_icp(depth, ..., T_init, accept=accept)`` with the bound object and settings."""
        return refine_pose_icp(depth, self.camera, self.mesh, T_init, diameter_m=self.diameter_m,
                               renderer=self.renderer, settings=self.settings, accept=accept)


class IcpTracker:
    """Point-to-plane ICP tracker (Open3D) on the RGB-D frame: ``refine_pose_icp`` from the previous pose.

    Args:
        mesh, diameter_m, rgb_camera, renderer: as for ``IcpFitter``.
        settings: ICP's parameters (``IcpSettings``); a step whose ICP does not
            converge (too few points, fitness below ``min_fitness``) keeps the
            pose and is ``lost``.
    """

    name = "icp"

    def __init__(self, mesh, diameter_m: float, rgb_camera: CameraModel, *, renderer=None,
                 settings: IcpSettings = IcpSettings()):
        self.fit = IcpFitter(mesh, diameter_m, rgb_camera, renderer=renderer, settings=settings)
        self.T_rgb_obj = np.eye(4)
        self.lost = False

    def reset(self, T_rgb_obj: np.ndarray) -> None:
        self.T_rgb_obj = np.array(T_rgb_obj, dtype=np.float64)
        self.lost = False

    def step(self, observation: Observation) -> np.ndarray:
        T, accepted, _ = self.fit(observation.depth, self.T_rgb_obj)
        self.lost = not accepted
        self.T_rgb_obj = T
        return T.copy()


def model_points_in_camera(mesh, T_cam_obj: np.ndarray) -> np.ndarray:
    """All mesh vertices (V, 3) in the camera frame (for tests and overlays)."""
    return transform_points(T_cam_obj, np.asarray(mesh.vertices, dtype=np.float64))


__all__ = ["Acceptance", "IcpFitter", "IcpSettings", "IcpStats", "IcpTracker", "backproject", "fit_quality",
           "model_points_in_camera", "refine_pose_icp", "visible_clouds", "invert"]
