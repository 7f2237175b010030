"""The classical peer: Open3D point-to-plane ICP of the visible model against the depth.

Each step renders the object at the previous estimate (depth + mask) to get
the model points visible from the camera, back-projects the measured depth in
a box around the previous pose, and aligns the two with Open3D's
point-to-plane ICP; the correction is applied on the left (``T_new = dT
T_prev``). Without enough depth (occlusion, holes, object leaving the view)
the tracker keeps its pose and raises ``lost``.
"""

from __future__ import annotations

import numpy as np

from rgbde.geometry import CameraModel, box_crop, compose, invert, transform_points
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


class IcpTracker:
    """Point-to-plane ICP tracker (Open3D) on the RGB-D frame.

    Args:
        mesh: the object's ``rgbde.render.Mesh``.
        diameter_m: object width [m]; sets the search box around the previous pose.
        rgb_camera: the camera the depth is registered to.
        max_correspondence_m: ICP's inlier distance [m].
        iterations: ICP iterations per frame.
        voxel_m: down-sampling of both clouds [m] (speed).
        min_points, min_fitness: below these the step is 'lost' and the pose kept.
    """

    name = "icp"

    def __init__(self, mesh, diameter_m: float, rgb_camera: CameraModel, *, renderer=None,
                 max_correspondence_m: float = 0.02, iterations: int = 30, voxel_m: float = 0.004,
                 min_points: int = 50, min_fitness: float = 0.3):
        from rgbde.render import Renderer

        self.mesh = mesh
        self.diameter_m = float(diameter_m)
        self.camera = rgb_camera
        self.renderer = renderer or Renderer()
        self.max_corr = max_correspondence_m
        self.iterations = iterations
        self.voxel = voxel_m
        self.min_points = min_points
        self.min_fitness = min_fitness
        self.T = np.eye(4)
        self.lost = False

    def reset(self, T_rgb_obj: np.ndarray) -> None:
        self.T = np.array(T_rgb_obj, dtype=np.float64)
        self.lost = False

    def _clouds(self, depth: np.ndarray):
        """Visible model points (in the object frame) and measured points (camera frame) near the estimate."""
        win = box_crop(self.camera, self.T, 1.5 * self.diameter_m)
        u0 = int(np.clip(np.floor(win.left), 0, self.camera.width))
        v0 = int(np.clip(np.floor(win.top), 0, self.camera.height))
        u1 = int(np.clip(np.ceil(win.left + win.side), 0, self.camera.width))
        v1 = int(np.clip(np.ceil(win.top + win.side), 0, self.camera.height))
        if u1 - u0 < 2 or v1 - v0 < 2:
            return None, None
        crop_cam = self.camera.pinhole()
        rendered = self.renderer.render(self.mesh, self.T, crop_cam, ambient_ratio=1.0)
        model_cam = backproject(rendered.depth, crop_cam, rendered.mask, (u0, v0, u1, v1))
        scene = backproject(depth, self.camera, None, (u0, v0, u1, v1))
        # Keep measurements within the object's depth range (drops the background).
        z0 = self.T[2, 3]
        scene = scene[np.abs(scene[:, 2] - z0) < self.diameter_m] if len(scene) else scene
        return model_cam, scene

    def step(self, observation: Observation) -> np.ndarray:
        import open3d as o3d

        if observation.depth is None or not object_in_view(self.camera, self.T):
            self.lost = True
            return self.T.copy()
        model, scene = self._clouds(observation.depth)
        if model is None or len(model) < self.min_points or len(scene) < self.min_points:
            self.lost = True
            return self.T.copy()
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model)).voxel_down_sample(self.voxel)
        dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene)).voxel_down_sample(self.voxel)
        dst.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * self.voxel, max_nn=30))
        result = o3d.pipelines.registration.registration_icp(
            src, dst, self.max_corr, np.eye(4),
            o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=self.iterations),
        )
        if result.fitness < self.min_fitness:
            self.lost = True
            return self.T.copy()
        self.lost = False
        self.T = compose(np.asarray(result.transformation), self.T)
        return self.T.copy()


def model_points_in_camera(mesh, T_cam_obj: np.ndarray) -> np.ndarray:
    """All mesh vertices (V, 3) in the camera frame (for tests and overlays)."""
    return transform_points(T_cam_obj, np.asarray(mesh.vertices, dtype=np.float64))


__all__ = ["IcpTracker", "backproject", "model_points_in_camera", "invert"]
