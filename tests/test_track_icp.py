"""ICP tracker: converges from a small perturbation; survives bad input."""

import numpy as np
import pytest

from rgbde.assets import default_object
from rgbde.events import EVENT_DTYPE
from rgbde.geometry import apply_delta, make_pose, matrix_from_rotvec, rotation_error_deg, translation_error_m
from rgbde.geometry import CameraModel
from rgbde.render import Background, Renderer
from rgbde.track.base import Observation
from rgbde.track.icp import IcpTracker


@pytest.fixture(scope="module")
def scene():
    cam = CameraModel(640, 360, 306.0, 306.0, 319.5, 179.5)  # Kinect colour at half resolution
    obj = default_object()
    renderer = Renderer()
    T_gt = make_pose(matrix_from_rotvec([2.8, 0.9, 0.1]), [0.03, -0.02, 0.6])
    bg = Background(np.full((8, 8, 3), 128, np.uint8), 1.0)
    frame = renderer.render(obj.mesh, T_gt, cam, background=bg)
    return cam, obj, renderer, T_gt, frame


def obs(frame, depth=None):
    return Observation(frame.rgb, frame.depth if depth is None else depth, np.zeros(0, EVENT_DTYPE), 0, 33_333)


def test_icp_converges_from_a_small_perturbation(scene):
    cam, obj, renderer, T_gt, frame = scene
    tracker = IcpTracker(obj.mesh, obj.diameter_m, cam, renderer=renderer)
    start = apply_delta(T_gt, np.array([0.008, -0.006, 0.01]), np.deg2rad(6.0) * np.array([0.6, 0.0, 0.8]))
    tracker.reset(start)
    for _ in range(3):
        est = tracker.step(obs(frame))
    assert not tracker.lost
    assert translation_error_m(est, T_gt) < 0.002
    assert rotation_error_deg(est, T_gt) < 1.5
    assert translation_error_m(start, T_gt) > 0.012  # it really moved


def test_icp_survives_no_depth_and_leaving_the_view(scene):
    cam, obj, renderer, T_gt, frame = scene
    tracker = IcpTracker(obj.mesh, obj.diameter_m, cam, renderer=renderer)
    tracker.reset(T_gt)
    est = tracker.step(obs(frame, np.zeros_like(frame.depth)))
    assert tracker.lost and np.allclose(est, T_gt)
    gone = make_pose(np.eye(3), [2.0, 0.0, 0.6])  # far outside the image
    tracker.reset(gone)
    est = tracker.step(obs(frame))
    assert tracker.lost and np.allclose(est, gone)
