"""SE(3), rotations and pose errors against scipy and by construction."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from rgbde.errors import InputError, ShapeError
from rgbde.geometry import (
    CV_GL_FLIP,
    compose,
    conjugate_cv_gl,
    flip_cv_gl,
    invert,
    make_pose,
    matrix_from_quat_wxyz,
    matrix_from_rotvec,
    matrix_from_rotvec_torch,
    pose_from_rotvec_translation,
    quat_wxyz_from_matrix,
    quat_wxyz_from_matrix_torch,
    rotation_angle,
    rotation_error_deg,
    rotvec_from_matrix,
    rotvec_from_matrix_torch,
    rotvec_translation_from_pose,
    transform_points,
    translation_error_m,
    us_from_s,
    s_from_us,
    validate_pose,
)


@pytest.fixture
def rotations():
    rng = np.random.default_rng(7)
    R = Rotation.random(200, random_state=rng)
    # Include the hard cases: identity, tiny angles, exactly pi.
    extra = Rotation.from_rotvec([[0, 0, 0], [1e-9, 0, 0], [np.pi, 0, 0], [0, np.pi / np.sqrt(2), np.pi / np.sqrt(2)]])
    return Rotation.concatenate([R, extra])


def test_numpy_conversions_match_scipy(rotations):
    R = rotations.as_matrix()
    np.testing.assert_allclose(matrix_from_rotvec(rotations.as_rotvec()), R, atol=1e-12)
    q = quat_wxyz_from_matrix(R)
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(matrix_from_quat_wxyz(q), R, atol=1e-12)
    np.testing.assert_allclose(matrix_from_rotvec(rotvec_from_matrix(R)), R, atol=1e-9)


def test_torch_conversions_match_scipy(rotations):
    R = rotations.as_matrix()
    Rt = torch.as_tensor(R)
    np.testing.assert_allclose(matrix_from_rotvec_torch(torch.as_tensor(rotations.as_rotvec())).numpy(), R, atol=1e-12)
    q = quat_wxyz_from_matrix_torch(Rt).numpy()
    np.testing.assert_allclose(matrix_from_quat_wxyz(q), R, atol=1e-12)
    rv = rotvec_from_matrix_torch(Rt).numpy()
    np.testing.assert_allclose(matrix_from_rotvec(rv), R, atol=1e-9)


def test_torch_rodrigues_has_finite_gradient_at_identity():
    v = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    matrix_from_rotvec_torch(v).sum().backward()
    assert torch.isfinite(v.grad).all()


def test_compose_invert_transform_chain():
    rng = np.random.default_rng(1)
    T_a_b = pose_from_rotvec_translation(rng.normal(size=3), rng.normal(size=3))
    T_b_c = pose_from_rotvec_translation(rng.normal(size=3), rng.normal(size=3))
    p_c = rng.normal(size=(10, 3))
    T_a_c = compose(T_a_b, T_b_c)
    np.testing.assert_allclose(transform_points(T_a_c, p_c), transform_points(T_a_b, transform_points(T_b_c, p_c)))
    np.testing.assert_allclose(compose(invert(T_a_b), T_a_b), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(invert(T_a_b), np.linalg.inv(T_a_b), atol=1e-12)
    # torch gives the same numbers
    Tt = torch.as_tensor(T_a_b)
    np.testing.assert_allclose(invert(Tt).numpy(), invert(T_a_b), atol=1e-12)
    np.testing.assert_allclose(
        transform_points(Tt, torch.as_tensor(p_c)).numpy(), transform_points(T_a_b, p_c), atol=1e-12
    )


def test_rotvec_translation_round_trip():
    rng = np.random.default_rng(2)
    rv = Rotation.random(20, random_state=rng).as_rotvec()
    t = rng.normal(size=(20, 3))
    rv2, t2 = rotvec_translation_from_pose(pose_from_rotvec_translation(rv, t))
    np.testing.assert_allclose(rv2, rv, atol=1e-10)
    np.testing.assert_array_equal(t2, t)


def test_axis_flip_is_an_involution_and_flips_y_z():
    T = make_pose(np.eye(3), [0.1, 0.2, 0.7])
    T_gl = flip_cv_gl(T)
    # A point in front of an OpenCV camera (z > 0) is at negative z in OpenGL eye axes.
    assert T_gl[:3, 3] == pytest.approx([0.1, -0.2, -0.7])
    np.testing.assert_array_equal(flip_cv_gl(T_gl), T)
    np.testing.assert_array_equal(conjugate_cv_gl(conjugate_cv_gl(T)), T)
    np.testing.assert_array_equal(CV_GL_FLIP @ CV_GL_FLIP, np.eye(4))
    assert torch.equal(flip_cv_gl(torch.as_tensor(T)), torch.as_tensor(T_gl))


def test_pose_errors_against_known_values():
    T_gt = pose_from_rotvec_translation([0.1, -0.3, 0.2], [0.0, 0.1, 0.6])
    delta = pose_from_rotvec_translation(np.deg2rad(12.5) * np.array([0, 0.6, 0.8]), [0.03, 0.0, -0.04])
    T_est = compose(delta, T_gt)
    # Rotating about the camera origin moves the translation too: take the exact difference.
    assert translation_error_m(T_est, T_gt) == pytest.approx(np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3]))
    assert rotation_error_deg(T_est, T_gt) == pytest.approx(12.5, abs=1e-9)
    # The paper's arccos formula gives the same value away from 0 and pi.
    R_est, R_gt = T_est[:3, :3], T_gt[:3, :3]
    paper = np.rad2deg(np.arccos((np.trace(R_est.T @ R_gt) - 1) / 2))
    assert rotation_error_deg(T_est, T_gt) == pytest.approx(paper, abs=1e-9)


def test_rotation_error_is_safe_and_accurate_at_extremes():
    R = np.eye(3)
    assert rotation_error_deg(R, R) == 0.0
    tiny = matrix_from_rotvec([1e-7, 0, 0])
    assert rotation_error_deg(tiny, R) == pytest.approx(np.rad2deg(1e-7), rel=1e-6)
    flip = matrix_from_rotvec([np.pi, 0, 0])
    assert rotation_error_deg(flip, R) == pytest.approx(180.0)
    # Rounding that pushes the trace past 3 does not give NaN.
    assert np.isfinite(rotation_angle(np.eye(3) * (1 + 1e-15)))


def test_validate_pose_errors_name_the_source():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, 0, 3] = np.nan
    with pytest.raises(InputError, match=r"poses.npy: poses contain NaN.*index \[1\]"):
        validate_pose(T, "poses.npy")
    with pytest.raises(InputError, match="shape"):
        validate_pose(np.eye(3), "poses.npy")
    T = np.eye(4)
    T[:3, :3] *= 2
    with pytest.raises(InputError, match="orthonormal"):
        validate_pose(T, "x")


def test_shape_errors_show_expected_and_actual():
    with pytest.raises(ShapeError, match=r"rotvec: expected shape \(\*, 3\), got \(4, 2\)"):
        matrix_from_rotvec(np.zeros((4, 2)))


def test_time_units():
    assert us_from_s(0.0333333).dtype == np.int64
    assert us_from_s(1.5) == 1_500_000
    assert s_from_us(np.int64(33_333)) == pytest.approx(0.033333)


def test_delta_round_trip_and_change_of_camera():
    from rgbde.geometry import apply_delta, delta_between, rotate_delta

    rng = np.random.default_rng(11)
    T_a_prev = pose_from_rotvec_translation(rng.normal(size=3), [0.02, -0.01, 0.6])
    T_a_next = pose_from_rotvec_translation(rng.normal(size=3), [0.05, 0.01, 0.62])
    t_d, r_d = delta_between(T_a_prev, T_a_next)
    np.testing.assert_allclose(apply_delta(T_a_prev, t_d, r_d), T_a_next, atol=1e-12)
    # The same motion seen from camera b (rigidly attached to a) gives the same poses.
    T_b_a = pose_from_rotvec_translation([0.0, 0.3, 0.1], [0.06, -0.04, 0.01])
    tb, rb = rotate_delta(T_b_a, t_d, r_d)
    np.testing.assert_allclose(
        apply_delta(compose(T_b_a, T_a_prev), tb, rb), compose(T_b_a, T_a_next), atol=1e-12
    )


def test_view_rotation_turns_the_optical_axis_onto_the_object_ray():
    from rgbde.geometry import view_rotation

    np.testing.assert_allclose(view_rotation(np.array([0.0, 0.0, 0.7])), np.eye(3), atol=1e-15)
    rng = np.random.default_rng(4)
    for _ in range(20):
        t = np.array([*rng.uniform(-0.4, 0.4, 2), rng.uniform(0.3, 1.0)])
        R = view_rotation(t)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ [0, 0, 1], t / np.linalg.norm(t), atol=1e-12)
        # The smallest such rotation: its axis is perpendicular to both the optical axis and the ray,
        # and its angle is the angle between them.
        rv = Rotation.from_matrix(R).as_rotvec()
        assert abs(rv[2]) < 1e-12 and abs(rv @ t) < 1e-12
        assert np.linalg.norm(rv) == pytest.approx(np.arccos(t[2] / np.linalg.norm(t)))
