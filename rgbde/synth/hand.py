"""A 3D hand holding the tracked object: palm, five fingers, and an arm leaving the frame.

Real users hold their object: the hand hides part of it in colour, depth and
the event camera, and moves rigidly with it. The hand here is built from
smooth primitives (an ellipsoid palm, capsule phalanges, a cylinder arm),
coloured with a skin tone drawn per sequence, and placed by a *grasp* drawn
per sequence:

- the palm sits against the object at a distance set by the object's radius,
  on a side of the object seen edge-on from the camera at the first frame
  (``side_elevation_deg``: negative puts the palm slightly toward the camera),
  its normal pointing at the object's centre;
- the fingers run from the palm toward the camera and curl around the object
  (three phalanges each, bent about the palm's x axis), so they cross the
  object's visible face as a real grip does;
- palm and fingers are fixed in the object frame (``Grasp.T_obj_hand``): the
  hand moves rigidly with the object;
- the arm is a cylinder from the wrist to an elbow point fixed in the colour
  camera frame per sequence, far enough (``arm_length_m``) to leave the image,
  so the wrist turns while the arm follows it as a real forearm does.

Frames: the hand frame has x across the palm (finger spread), y from wrist to
fingertips, z the palm normal toward the object. Lengths in metres.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from rgbde.geometry import make_pose, matrix_from_rotvec
from rgbde.geometry.conventions import rad_from_deg
from rgbde.render.mesh import Mesh, make_mesh

#: Adult hand dimensions [m] (palm width and length, finger radius), typical of
#: anthropometric tables (palm breadth ~85 mm, palm length ~100 mm, finger
#: breadth ~18 mm).
PALM_HALF_EXTENTS_M = (0.043, 0.050, 0.014)
FINGER_RADIUS_M = 0.0085
#: Phalanx lengths [m] of index..little fingers (proximal, middle, distal).
FINGER_PHALANGES_M = ((0.045, 0.026, 0.020), (0.049, 0.030, 0.022), (0.046, 0.028, 0.021), (0.036, 0.021, 0.019))
THUMB_PHALANGES_M = (0.040, 0.032)
ARM_RADIUS_M = 0.032

#: Skin tones (linear-ish RGB in [0, 1]) from light to dark; a sequence's tone is
#: a random mix of two neighbours plus a small jitter.
SKIN_TONES = np.array([
    [0.94, 0.78, 0.68], [0.87, 0.68, 0.55], [0.76, 0.56, 0.42], [0.60, 0.42, 0.30], [0.42, 0.28, 0.19],
    [0.30, 0.20, 0.14],
])


@dataclass(frozen=True)
class Grasp:
    """How the hand holds the object in one sequence.

    Attributes:
        T_obj_hand: (4, 4) the hand frame in the object frame [m].
        elbow_rgb_m: (3,) the arm's far end in the colour camera frame [m].
        skin_rgb: (3,) skin albedo in [0, 1]; sleeve_rgb: (3,) the sleeve's.
        curl_deg: (3,) bend of the three finger joints [deg].
    """

    T_obj_hand: np.ndarray
    elbow_rgb_m: np.ndarray
    skin_rgb: np.ndarray
    sleeve_rgb: np.ndarray
    curl_deg: tuple[float, float, float]

    def to_dict(self) -> dict:
        return {"T_obj_hand": self.T_obj_hand.tolist(), "elbow_rgb_m": self.elbow_rgb_m.tolist(),
                "skin_rgb": self.skin_rgb.tolist(), "sleeve_rgb": self.sleeve_rgb.tolist(),
                "curl_deg": list(self.curl_deg)}


def _capsule(p0: np.ndarray, p1: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a capsule from ``p0`` to ``p1`` (hand frame)."""
    import trimesh

    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    cap = trimesh.creation.capsule(height=length, radius=radius, count=[10, 10])  # along z, centred
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    return cap.vertices @ R.T + 0.5 * (p0 + p1), np.asarray(cap.faces)


def _finger_points(base: np.ndarray, lengths, curl_deg) -> list[np.ndarray]:
    """Joint positions of a finger starting at ``base`` along +y, bent toward +z at each joint."""
    points, direction, angle = [base], np.array([0.0, 1.0, 0.0]), 0.0
    for length, bend in zip(lengths, curl_deg):
        angle += float(rad_from_deg(bend))
        direction = np.array([0.0, math.cos(angle), math.sin(angle)])
        points.append(points[-1] + length * direction)
    return points


def hand_mesh(skin_rgb, curl_deg=(35.0, 45.0, 30.0)) -> Mesh:
    """Palm and fingers in the hand frame (origin at the palm's centre), vertex-coloured.

    The geometry is cached per curl (rounded to whole degrees): training data
    draws a hand per sample and only the colour changes cheaply.
    """
    vertices, faces, normals = _hand_geometry(tuple(int(round(c)) for c in curl_deg))
    colors = np.broadcast_to(np.asarray(skin_rgb, np.float32), vertices.shape).copy()
    return make_mesh(vertices, faces, normals=normals, colors=colors)


@functools.lru_cache(maxsize=256)
def _hand_geometry(curl_deg: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import trimesh

    from rgbde.render.mesh import smooth_normals

    parts = []
    palm = trimesh.creation.icosphere(subdivisions=3)
    parts.append((palm.vertices * np.array(PALM_HALF_EXTENTS_M), np.asarray(palm.faces)))
    hx, hy, _ = PALM_HALF_EXTENTS_M
    for k, lengths in enumerate(FINGER_PHALANGES_M):
        x = hx * (-0.75 + 0.5 * k)
        joints = _finger_points(np.array([x, hy * 0.85, 0.0]), lengths, curl_deg)
        parts += [_capsule(a, b, FINGER_RADIUS_M * (1.0 - 0.06 * k)) for a, b in zip(joints[:-1], joints[1:])]
    thumb_base = np.array([hx * 0.95, -hy * 0.2, 0.004])
    thumb_dir1 = np.array([0.55, 0.55, 0.62])
    thumb_dir2 = np.array([0.05, 0.6, 0.8])
    t1 = thumb_base + THUMB_PHALANGES_M[0] * thumb_dir1 / np.linalg.norm(thumb_dir1)
    t2 = t1 + THUMB_PHALANGES_M[1] * thumb_dir2 / np.linalg.norm(thumb_dir2)
    parts += [_capsule(thumb_base, t1, FINGER_RADIUS_M * 1.1), _capsule(t1, t2, FINGER_RADIUS_M)]
    vertices, faces, offset = [], [], 0
    for v, f in parts:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    v, f = np.concatenate(vertices), np.concatenate(faces)
    out = (v, f, smooth_normals(v, f))
    for a in out:
        a.setflags(write=False)
    return out


@functools.lru_cache(maxsize=4)
def _unit_cylinder(rgb: tuple) -> Mesh:
    """A closed cylinder of radius 1 along z in [0, 1], coloured ``rgb``."""
    import trimesh

    cyl = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=24)
    v = np.asarray(cyl.vertices) + np.array([0.0, 0.0, 0.5])
    return make_mesh(v, np.asarray(cyl.faces), colors=np.broadcast_to(np.asarray(rgb, np.float32), v.shape).copy())


def draw_grasp(rng: np.random.Generator, T_rgb_obj0: np.ndarray, object_radius_m: float, *,
               side_elevation_deg: tuple[float, float] = (-60.0, -10.0),
               arm_length_m: float = 0.7) -> Grasp:
    """A random grasp of an object first seen at ``T_rgb_obj0`` (4, 4), radius ``object_radius_m``.

    The palm goes on a random side of the object (azimuth about the viewing
    ray uniform, elevation toward the camera in ``side_elevation_deg``), its
    fingers toward the camera; the arm runs from the wrist away from the
    fingers and down, ``arm_length_m`` long, and its far end stays fixed.
    """
    centre = T_rgb_obj0[:3, 3]
    view = centre / np.linalg.norm(centre)  # from the camera to the object
    helper = np.array([0.0, 1.0, 0.0]) if abs(view[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(helper, view)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(view, e1)
    az = rng.uniform(-math.pi, math.pi)
    el = float(rad_from_deg(rng.uniform(*side_elevation_deg)))
    side = math.cos(el) * (math.cos(az) * e1 + math.sin(az) * e2) + math.sin(el) * view  # centre -> palm
    z_hand = -side  # palm normal toward the object
    toward_camera = -view - (-view @ z_hand) * z_hand
    y_hand = toward_camera / np.linalg.norm(toward_camera)
    y_hand = matrix_from_rotvec(z_hand * float(rad_from_deg(rng.uniform(-25.0, 25.0)))) @ y_hand
    x_hand = np.cross(y_hand, z_hand)
    # The palm's surface touches the object's bounding sphere; the fingers start at the palm's far edge.
    standoff = 0.85 * object_radius_m + PALM_HALF_EXTENTS_M[2]
    palm_centre = centre + side * standoff - y_hand * PALM_HALF_EXTENTS_M[1] * 0.6
    T_rgb_hand = make_pose(np.stack([x_hand, y_hand, z_hand], axis=1), palm_centre)
    T_obj_hand = np.linalg.inv(T_rgb_obj0) @ T_rgb_hand
    wrist = palm_centre - y_hand * PALM_HALF_EXTENTS_M[1]
    down = np.array([0.0, 1.0, 0.15])  # image down and a little away: where the body is
    arm_dir = -y_hand + 1.2 * down / np.linalg.norm(down)
    arm_dir /= np.linalg.norm(arm_dir)
    mix = rng.uniform(0.0, 1.0)
    i = int(rng.integers(len(SKIN_TONES) - 1))
    skin = (1 - mix) * SKIN_TONES[i] + mix * SKIN_TONES[i + 1]
    skin = np.clip(skin * rng.uniform(0.92, 1.08), 0.0, 1.0)
    sleeve = rng.uniform(0.05, 0.9, size=3)
    curl = (float(rng.uniform(25.0, 45.0)), float(rng.uniform(35.0, 55.0)), float(rng.uniform(20.0, 40.0)))
    return Grasp(T_obj_hand, wrist + arm_length_m * arm_dir, skin, sleeve, curl)


class Hand:
    """The meshes of one grasp and their poses in any camera of the rig."""

    def __init__(self, grasp: Grasp):
        self.grasp = grasp
        self.hand = hand_mesh(grasp.skin_rgb, grasp.curl_deg)
        self.skin_arm = _unit_cylinder(tuple(float(c) for c in grasp.skin_rgb))
        self.sleeve = _unit_cylinder(tuple(float(c) for c in grasp.sleeve_rgb))

    def extras(self, T_rgb_obj: np.ndarray, T_cam_rgb: np.ndarray | None = None) -> list[tuple[Mesh, np.ndarray]]:
        """``[(mesh, T_cam_mesh), ...]`` of hand and arm with the object at ``T_rgb_obj``, in camera ``cam``.

        ``T_cam_rgb`` maps the colour camera frame into the camera rendered
        (identity for the colour camera, ``T_event_rgb`` for the event camera).
        """
        T_cam_rgb = np.eye(4) if T_cam_rgb is None else T_cam_rgb
        T_rgb_hand = T_rgb_obj @ self.grasp.T_obj_hand
        y_hand = T_rgb_hand[:3, 1]
        wrist = T_rgb_hand[:3, 3] - y_hand * PALM_HALF_EXTENTS_M[1] * 0.9
        axis = self.grasp.elbow_rgb_m - wrist
        length = float(np.linalg.norm(axis))
        z = axis / length
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z], axis=1)
        skin_len = min(0.12, 0.4 * length)  # bare wrist, then the sleeve
        T_skin = make_pose(R @ np.diag([ARM_RADIUS_M * 0.85, ARM_RADIUS_M * 0.85, skin_len]), wrist)
        T_sleeve = make_pose(R @ np.diag([ARM_RADIUS_M * 1.3, ARM_RADIUS_M * 1.3, length - skin_len]),
                             wrist + skin_len * z)
        return [(self.hand, T_cam_rgb @ T_rgb_hand), (self.skin_arm, T_cam_rgb @ T_skin),
                (self.sleeve, T_cam_rgb @ T_sleeve)]
