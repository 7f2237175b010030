"""Depth-to-colour registration: synthetic scenes with known truth, and the real Kinect frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.geometry import CameraModel, make_pose, matrix_from_rotvec
from rgbde.recordings import DepthRegistration, register_depth, registration_for
from rgbde.recordings.registration import MAX_FOOTPRINT_PX

MKV = Path(__file__).parent / "data" / "kinect" / "pyk4a_recording.mkv"
W, H, F = 80, 60, 70.0
PIN = CameraModel(W, H, F, F, 39.5, 29.5)


def translated(tx: float = 0.0, ty: float = 0.0, tz: float = 0.0) -> np.ndarray:
    """T_rgb_depth of a colour camera at (-tx, -ty, -tz) in depth-camera coordinates (same orientation)."""
    return make_pose(np.eye(3), np.array([tx, ty, tz]))


def test_identity_rig_returns_the_depth_map():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 3.0, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.1] = 0.0
    out = register_depth(depth, PIN, PIN, np.eye(4))
    np.testing.assert_allclose(out, depth, rtol=1e-6)  # each pixel lands on itself, holes stay holes
    assert out.dtype == np.float32


def test_plane_seen_from_a_translated_camera():
    """A plane at z = 1 m, colour camera 5 cm to the right: depth 1 m everywhere it sees, shifted by f b / z px."""
    depth = np.full((H, W), 1.0, np.float32)
    out = register_depth(depth, PIN, PIN, translated(tx=-0.05))
    shift = F * 0.05 / 1.0  # 3.5 px: the colour camera sees the plane moved left
    assert np.all(out[:, : W - 4] == pytest.approx(1.0, abs=1e-6))
    assert np.all(out[:, W - 3:] == 0.0)  # beyond the depth camera's view: holes
    # forward motion: every colour pixel sees the plane, nearer by 10 cm
    out = register_depth(depth, PIN, PIN, translated(tz=-0.1))
    assert out[5:-5, 5:-5] == pytest.approx(np.full((H - 10, W - 10), 0.9), abs=1e-6)
    assert shift == pytest.approx(3.5)


def test_near_surfaces_win_and_disocclusions_are_holes():
    """A square at 0.5 m in front of a wall at 2 m; the colour camera 10 cm to the right."""
    depth = np.full((H, W), 2.0, np.float32)
    depth[20:40, 30:50] = 0.5
    out = register_depth(depth, PIN, PIN, translated(tx=-0.1))
    near_shift, far_shift = F * 0.1 / 0.5, F * 0.1 / 2.0  # 14 px and 3.5 px to the left
    # the square, shifted by 14 px, is whole: it hides the wall behind it
    assert np.all(out[21:39, 30 - 13:50 - 15] == pytest.approx(0.5, abs=1e-6))
    # the wall the depth camera could not see (behind the square's right edge) is a hole
    strip = out[22:38, int(50 - near_shift) + 1:int(50 - far_shift) - 1]
    assert strip.size and np.all(strip == 0.0)
    # elsewhere the wall
    assert np.all(out[5:15, 5:70] == pytest.approx(2.0, abs=1e-6))
    assert set(np.unique(out)) <= {0.0, np.float32(0.5), np.float32(2.0)}


def test_no_cracks_with_distortion_rotation_and_a_slanted_surface():
    depth_cam = CameraModel(W, H, F, F * 1.01, 40.2, 30.1, "k1k2", (0.12, -0.05))
    rgb_cam = CameraModel(100, 70, 85.0, 85.0, 49.5, 34.5, "5", (-0.08, 0.02, 0.001, -0.001, 0.0))
    T = make_pose(matrix_from_rotvec(np.array([0.01, -0.03, 0.02])), np.array([-0.032, -0.002, 0.004]))
    xy = depth_cam.undistort_points(depth_cam.pixel_grid())
    # plane z = 1 + 0.8 x (slanted 39 deg): solve z = 1 + 0.8 * (x_n z)
    depth = (1.0 / (1.0 - 0.8 * xy[..., 0])).astype(np.float32)
    out = DepthRegistration(depth_cam, rgb_cam, T)(depth)
    inner = out[12:-12, 15:-15]
    assert np.all(inner > 0), "a continuous surface must register without holes"
    # every registered value lies on the plane, seen from the colour camera
    pts = rgb_cam.unproject(rgb_cam.pixel_grid()[12:-12, 15:-15], inner)
    p_depth = (pts - T[:3, 3]) @ T[:3, :3]  # back into the depth camera
    residual = p_depth[..., 2] - (1.0 + 0.8 * p_depth[..., 0])
    assert np.abs(residual).max() < 0.02  # footprint quantisation: a fraction of a pixel on a 39 deg slope


def test_input_not_modified_and_bad_shapes_rejected():
    depth = np.full((H, W), 1.0, np.float32)
    depth[0, 0] = np.nan
    before = depth.copy()
    reg = DepthRegistration(PIN, PIN, np.eye(4))
    out = reg(depth)
    np.testing.assert_array_equal(depth, before)  # NaN included
    assert out[0, 0] == 0.0
    with pytest.raises(InputError, match="expected shape"):
        reg(np.zeros((10, 10), np.float32))
    with pytest.raises(InputError, match="T_rgb_depth"):
        DepthRegistration(PIN, PIN, np.eye(3))


# --------------------------------------------------------------------------- the real frame


@pytest.fixture(scope="module")
def real():
    pytest.importorskip("av")
    from rgbde.recordings import KinectRecording

    rec = KinectRecording(MKV)
    cap = next(rec.captures(("color", "depth")))
    reg = registration_for(rec.depth_camera, rec.rgb_camera, rec.T_rgb_depth)
    return cap.color.image, reg(cap.depth.image)


#: Colour pixel (u, v) -> registered depth [m], checked by hand on the colour image
#: (a white mug with a drawing, 27-30 cm from the camera, on a table before a wall).
FROZEN = {
    (300, 450): 0.27545,  # mug body, left of the drawing
    (450, 600): 0.26604,  # mug body, bottom right
    (485, 500): 0.29227,  # mug body near the handle
    (575, 470): 0.30139,  # the handle's outer arc
    (520, 560): 0.27624,  # the handle's lower end (its dark stripe)
    (590, 470): 1.55270,  # the wall just right of the handle
    (250, 500): 0.73769,  # the wall left of the mug
    (640, 200): 2.08996,  # the window
    (400, 420): 0.0,  # the glossy middle of the mug: the Kinect measured nothing
    (100, 300): 0.0,  # outside the depth camera's view
}


def test_registered_depth_on_the_mug(real):
    _, depth = real
    assert depth.shape == (720, 1280) and depth.dtype == np.float32
    for (u, v), z in FROZEN.items():
        assert float(depth[v, u]) == pytest.approx(z, abs=1e-3), (u, v)


def test_mug_silhouette_in_depth_matches_the_colour_image(real):
    """The mug's left edge, found in the colour image by hand (brightness drops from the wall's
    ~420 to the mug's ~320, sum of R, G, B), and the first near (< 0.4 m) registered depth agree."""
    _, depth = real
    colour_edge = {400: 302, 420: 300, 450: 294, 550: 276}
    for v, u_colour in colour_edge.items():
        row = depth[v, 200:340]
        u_depth = 200 + int(np.argmax((row > 0) & (row < 0.4)))
        assert abs(u_depth - u_colour) <= 2, (v, u_depth, u_colour)
    near = (depth > 0) & (depth < 0.4)
    assert near[390:640, 300:470].mean() > 0.4  # the mug's body is near where measured
    assert not near[100:300, 700:1000].any()  # the window is not


# --------------------------------------------------------------------------- the kernel against the first implementation


def _scene_with_edges(cam: CameraModel, seed: int) -> np.ndarray:
    """Noisy slanted wall with boxes in front, holes, NaN and inf: every branch of the corner rule."""
    rng = np.random.default_rng(seed)
    xy = cam.undistort_points(cam.pixel_grid())
    depth = 1.0 / (1.0 - 0.5 * xy[..., 0]) + rng.normal(0.0, 0.01, (cam.height, cam.width))
    for _ in range(6):  # boxes 0.3-1.2 m in front, some of them beside each other (edges within 3 %)
        r, c = rng.integers(0, cam.height - 8), rng.integers(0, cam.width - 8)
        depth[r:r + rng.integers(3, 15), c:c + rng.integers(3, 15)] = rng.uniform(0.3, 1.2)
    depth[rng.random(depth.shape) < 0.05] = 0.0
    depth[rng.random(depth.shape) < 0.01] = np.nan
    depth[rng.random(depth.shape) < 0.005] = np.inf
    return depth.astype(np.float32)


CASES = {  # (depth camera, colour camera, T_rgb_depth)
    "distorted": (CameraModel(W, H, F, F * 1.01, 40.2, 30.1, "k1k2", (0.12, -0.05)),
                  CameraModel(100, 70, 85.0, 85.0, 49.5, 34.5, "5", (-0.08, 0.02, 0.001, -0.001, 0.0)),
                  make_pose(matrix_from_rotvec(np.array([0.01, -0.03, 0.02])), np.array([-0.032, -0.002, 0.004]))),
    "rational": (CameraModel(W, H, F, F, 39.5, 29.5, "rational", (0.5, -0.02, 1e-4, -1e-4, -0.003, 0.9, 0.09, -0.01)),
                 CameraModel(W, H, F, F, 39.5, 29.5, "rational", (0.33, -2.5, -2e-4, -1e-4, 1.45, 0.2, -2.3, 1.4)),
                 make_pose(matrix_from_rotvec(np.array([0.086, 0.0, 0.001])), np.array([-0.032, -0.002, 0.004]))),
    "pinhole": (PIN, PIN, translated(tx=-0.1, tz=0.02)),
    # a colour camera 12x finer than the depth camera: footprints clipped at MAX_FOOTPRINT_PX
    "clipped": (CameraModel(12, 9, 10.5, 10.5, 5.5, 4.0), CameraModel(140, 100, 126.0, 126.0, 69.5, 49.5),
                translated(tx=-0.01)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_kernel_equals_the_first_implementation(case):
    from registration_reference import register_depth_reference

    depth_cam, rgb_cam, T = CASES[case]
    reg = DepthRegistration(depth_cam, rgb_cam, T)
    for seed in range(3):
        depth = _scene_with_edges(depth_cam, seed)
        for d in (depth, depth.astype(np.float64)):
            np.testing.assert_array_equal(reg(d), register_depth_reference(reg, d))
    assert reg(np.zeros((depth_cam.height, depth_cam.width))).max() == 0.0


def test_kernel_equals_the_first_implementation_on_the_real_frame(real):
    """The shipped recording: the same registered depth to the bit (the kernel does the same
    arithmetic in the same order; one-surface corners are projected once for all their pixels)."""
    from registration_reference import register_depth_reference

    pytest.importorskip("av")
    from rgbde.recordings import KinectRecording

    rec = KinectRecording(MKV)
    depth = next(rec.captures(("depth",))).depth.image
    reg = registration_for(rec.depth_camera, rec.rgb_camera, rec.T_rgb_depth)
    np.testing.assert_array_equal(real[1], register_depth_reference(reg, depth))


def test_clipped_footprints_are_at_most_max_footprint_wide():
    depth_cam, rgb_cam, T = CASES["clipped"]
    out = DepthRegistration(depth_cam, rgb_cam, T)(np.full((9, 12), 1.0, np.float32))
    filled = out[50] > 0
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], filled.astype(int), [0]]))))[::2]
    # 12 px wide footprints (11 of the 12 in view), each clipped to MAX_FOOTPRINT_PX, gaps between them
    assert runs.size == 11 and np.all(runs == MAX_FOOTPRINT_PX)


def test_threads_sharing_one_registration_get_their_own_results():
    """The kernel's work arrays are per thread: concurrent calls (nogil) do not mix their frames."""
    from concurrent.futures import ThreadPoolExecutor

    depth_cam, rgb_cam, T = CASES["distorted"]
    reg = DepthRegistration(depth_cam, rgb_cam, T)
    frames = [_scene_with_edges(depth_cam, seed) for seed in range(8)]
    expected = [reg(d) for d in frames]
    with ThreadPoolExecutor(4) as pool:
        for _ in range(5):
            for got, want in zip(pool.map(reg, frames), expected, strict=True):
                np.testing.assert_array_equal(got, want)
