"""Camera model against OpenCV: projection, distortion, undistortion, crops."""

import cv2
import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.geometry import CameraModel, CropWindow, box_crop, crop_resize, make_pose

COEFFS = {
    "none": (),
    "k1k2": (-0.28, 0.09),
    "5": (-0.25, 0.08, 0.0012, -0.0008, -0.01),
    # A strong rational model, like a fitted Azure Kinect colour camera.
    "rational": (0.45, -2.6, 0.0009, -0.0004, 1.5, 0.33, -2.45, 1.43),
}


def make_camera(model):
    return CameraModel(1280, 720, 612.3, 611.9, 638.1, 366.7, model, COEFFS[model])


def random_points(rng, n=500):
    # Inside a frustum that stays within the image for all four models.
    xy = rng.uniform(-0.6, 0.6, size=(n, 2))
    z = rng.uniform(0.3, 3.0, size=(n, 1))
    return np.concatenate([xy * z, z], axis=1)


@pytest.mark.parametrize("model", sorted(COEFFS))
def test_project_matches_opencv(model):
    cam = make_camera(model)
    pts = random_points(np.random.default_rng(0))
    expected, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.opencv_distortion())
    np.testing.assert_allclose(cam.project(pts), expected.reshape(-1, 2), atol=1e-9)


@pytest.mark.parametrize("model", sorted(COEFFS))
def test_undistort_matches_opencv_and_round_trips(model):
    cam = make_camera(model)
    pts = random_points(np.random.default_rng(1))
    px = cam.project(pts)
    xy = cam.undistort_points(px)
    np.testing.assert_allclose(xy, pts[:, :2] / pts[:, 2:], atol=1e-10)
    # OpenCV's iterative undistortion, run to convergence, agrees.
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    ref = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.opencv_distortion(), criteria=crit).reshape(-1, 2)
    np.testing.assert_allclose(xy, ref, atol=1e-7)
    np.testing.assert_allclose(cam.unproject(px, pts[:, 2]), pts, atol=1e-9)


def test_behind_camera_is_nan():
    cam = make_camera("5")
    px = cam.project(np.array([[0.1, 0.0, -1.0], [0.0, 0.0, 0.0]]))
    assert np.isnan(px).all()


def test_unknown_distortion_model_is_clear():
    with pytest.raises(InputError, match="unknown distortion model 'fisheye'"):
        CameraModel(10, 10, 1, 1, 5, 5, "fisheye", ())
    with pytest.raises(InputError, match="takes 5 coefficients, got 2"):
        CameraModel(10, 10, 1, 1, 5, 5, "5", (0.1, 0.2))


def test_from_opencv_picks_smallest_model_and_dict_round_trip():
    K = make_camera("none").K
    assert CameraModel.from_opencv(K, np.zeros(5), 1280, 720).distortion == "none"
    assert CameraModel.from_opencv(K, [0.1, 0.01, 0, 0], 1280, 720).distortion == "k1k2"
    assert CameraModel.from_opencv(K, [0.1, 0.01, 0.001, 0, 0], 1280, 720).distortion == "5"
    cam = CameraModel.from_opencv(K, COEFFS["rational"], 1280, 720)
    assert cam.distortion == "rational"
    assert CameraModel.from_dict(cam.to_dict()) == cam
    with pytest.raises(InputError, match="camera.json: camera description lacks key 'fx'"):
        CameraModel.from_dict({"width": 1, "height": 1}, where="camera.json")


def test_scaled_camera_matches_resized_image_coordinates():
    cam = make_camera("none")
    half = cam.scaled(0.5)
    pts = random_points(np.random.default_rng(2), 20)
    # Pixel centres: u_half = (u + 0.5) / 2 - 0.5
    np.testing.assert_allclose(half.project(pts), (cam.project(pts) + 0.5) / 2 - 0.5, atol=1e-9)


def test_box_crop_centre_and_side():
    cam = make_camera("none")
    T = make_pose(np.eye(3), [0.05, -0.02, 0.6])
    win = box_crop(cam, T, 0.2)
    u, v = cam.project(T[:3, 3])
    assert win.centre == pytest.approx((u, v))
    assert win.side == pytest.approx(0.2 * cam.fx / 0.6)
    # The crop camera sees the object origin at the centre of its image.
    crop_cam = win.camera(cam, 184)
    np.testing.assert_allclose(crop_cam.project(T[:3, 3]), [91.5, 91.5], atol=1e-9)
    with pytest.raises(InputError, match="in front of the camera"):
        box_crop(cam, make_pose(np.eye(3), [0, 0, -1.0]), 0.2)


def test_crop_resize_agrees_with_crop_camera():
    """Sampling through crop_resize sees the point that the crop camera projects."""
    cam = CameraModel(200, 150, 180.0, 180.0, 99.5, 74.5)
    img = np.zeros((150, 200), np.float32)
    u, v = np.meshgrid(np.arange(200), np.arange(150))
    img[:] = u + 1000 * v  # a linear ramp: bilinear sampling reproduces positions exactly
    win = CropWindow(left=37.25, top=20.5, side=80.0)
    out = crop_resize(img, win, 64)
    crop_cam = win.camera(cam, 64)
    # Output pixel (u', v') looks at input position left + (u' + .5) * side / out.
    up, vp = np.meshgrid(np.arange(64), np.arange(64))
    a = win.side / 64
    expected = (win.left + (up + 0.5) * a) + 1000 * (win.top + (vp + 0.5) * a)
    np.testing.assert_allclose(out[2:-2, 2:-2], expected[2:-2, 2:-2], rtol=0, atol=0.1)
    # And that input position is where the full camera's ray through the crop pixel lands.
    ray = crop_cam.unproject(np.array([[10.0, 20.0]]), np.array([1.0]))
    uv_full = cam.project(ray)[0]
    assert uv_full == pytest.approx([win.left + 10.5 * a, win.top + 20.5 * a])


def test_crop_resize_does_not_mutate_and_nearest_for_depth():
    depth = np.random.default_rng(3).uniform(0.5, 1.0, (60, 80)).astype(np.float32)
    before = depth.copy()
    win = CropWindow(left=9.5, top=4.5, side=20.0)  # edges: pixels 10..29 and 5..24
    out = crop_resize(depth, win, 20, interpolation="nearest")
    np.testing.assert_array_equal(depth, before)
    np.testing.assert_array_equal(out, depth[5:25, 10:30])
    with pytest.raises(InputError):
        crop_resize(depth, win, 20, interpolation="cubic")
