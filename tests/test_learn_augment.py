"""The mirror augmentation's label transform is the exact delta of the mirrored scene."""

import numpy as np
import pytest
import torch

from rgbde.geometry import apply_delta, make_pose
from rgbde.geometry.rotations import matrix_from_rotvec
from rgbde.learn.augment import MIRROR_LABEL_SIGNS, mirror_batch, mirror_flags

M = np.diag([-1.0, 1.0, 1.0])


def test_mirrored_label_is_the_delta_of_the_mirrored_scene():
    rng = np.random.default_rng(0)
    for _ in range(50):
        r = rng.normal(size=3) * 0.3
        t = rng.normal(size=3) * 0.01
        R0 = matrix_from_rotvec(rng.normal(size=3))
        T0 = make_pose(R0, [0.0, 0.0, 0.6])
        T1 = apply_delta(T0, t, r)
        # The mirrored scene: every camera-frame point X -> M X, so poses T -> M T M (on the rotation).
        mirror = np.eye(4)
        mirror[:3, :3] = M
        T0m, T1m = mirror @ T0 @ mirror, mirror @ T1 @ mirror
        label = np.concatenate([t, r]) * MIRROR_LABEL_SIGNS
        np.testing.assert_allclose(apply_delta(T0m, label[:3], label[3:]), T1m, atol=1e-12)


def test_mirror_batch_flips_only_flagged_samples_and_is_deterministic():
    x = torch.arange(2 * 3 * 2 * 4, dtype=torch.float32).reshape(2, 3, 2, 4)
    label = torch.ones(2, 6)
    (xm,), lm = mirror_batch([x], label, np.array([True, False]))
    torch.testing.assert_close(xm[0], torch.flip(x[0], dims=[-1]))
    torch.testing.assert_close(xm[1], x[1])
    torch.testing.assert_close(lm[0], torch.from_numpy(MIRROR_LABEL_SIGNS))
    torch.testing.assert_close(lm[1], label[1])
    assert torch.equal(x[0, 0, 0], torch.arange(4, dtype=torch.float32))  # inputs untouched
    a, b = mirror_flags(64, 0.5, 3, 1, 7), mirror_flags(64, 0.5, 3, 1, 7)
    assert np.array_equal(a, b) and 10 < a.sum() < 54
    assert not np.array_equal(a, mirror_flags(64, 0.5, 3, 1, 8))
    assert not mirror_flags(64, 0.0, 3, 1, 7).any()


# ---------------------------------------------------------------- the square's symmetries (D4)

from rgbde.learn.augment import (DIHEDRAL, apply_dihedral, dihedral_batch, dihedral_choices,  # noqa: E402
                                 dihedral_label_map, dihedral_matrix)


def test_dihedral_elements_are_the_eight_distinct_symmetries_with_mirror_among_them():
    maps = [dihedral_label_map(e) for e in DIHEDRAL]
    assert len({m.tobytes() for m in maps}) == 8
    np.testing.assert_array_equal(maps[0], np.eye(6))
    assert sorted(round(np.linalg.det(dihedral_matrix(e))) for e in DIHEDRAL) == [-1] * 4 + [1] * 4
    np.testing.assert_array_equal(dihedral_label_map((False, True, False)), np.diag(MIRROR_LABEL_SIGNS))


def test_dihedral_label_is_the_delta_of_the_transformed_scene():
    rng = np.random.default_rng(1)
    for element in DIHEDRAL:
        M = dihedral_matrix(element)
        for _ in range(10):
            t, r = rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.3
            T0 = make_pose(matrix_from_rotvec(rng.normal(size=3)), [0.0, 0.0, 0.6])
            T1 = apply_delta(T0, t, r)
            # Camera-frame points X -> M X: a pose (R, t) becomes (M R M^T, M t) for the model x -> M x.
            moved = [make_pose(M @ T[:3, :3] @ M.T, M @ T[:3, 3]) for T in (T0, T1)]
            label = dihedral_label_map(element) @ np.concatenate([t, r])
            np.testing.assert_allclose(apply_delta(moved[0], label[:3], label[3:]), moved[1], atol=1e-12)


def test_dihedral_image_op_moves_each_pixel_where_the_scene_motion_projects_it():
    """A point's pixel in the transformed image is the projection of ``M X`` (fx = fy, centred principal point)."""
    S, f = 9, 300.0
    c = (S - 1) / 2.0
    rng = np.random.default_rng(2)
    for element in DIHEDRAL:
        M = dihedral_matrix(element)
        for _ in range(5):
            u, v = rng.integers(0, S, size=2)
            X = np.array([(u - c) / f, (v - c) / f, 1.0]) * 0.7  # back-projected at 0.7 m
            image = torch.zeros(1, 2, S, S)
            image[0, :, v, u] = 1.0
            out = apply_dihedral(image, element)
            Xm = M @ X
            um, vm = f * Xm[0] / Xm[2] + c, f * Xm[1] / Xm[2] + c
            row, col = np.unravel_index(int(out[0, 0].argmax()), (S, S))
            assert (col, row) == (round(um), round(vm)), element
            assert out.sum() == 2.0


def test_dihedral_batch_maps_each_sample_by_its_own_element_and_is_deterministic():
    x = torch.randn(8, 3, 5, 5)
    label = torch.randn(8, 6)
    choices = np.arange(8)
    (xd,), ld = dihedral_batch([x], label, choices)
    for i, e in enumerate(DIHEDRAL):
        torch.testing.assert_close(xd[i], apply_dihedral(x[i], e))
        torch.testing.assert_close(ld[i], torch.from_numpy(dihedral_label_map(e)) @ label[i])
    torch.testing.assert_close(xd[0], x[0])
    a, b = dihedral_choices(256, 3, 1, 7), dihedral_choices(256, 3, 1, 7)
    assert np.array_equal(a, b) and set(a.tolist()) == set(range(8))
    assert not np.array_equal(a, dihedral_choices(256, 3, 1, 8))
    with pytest.raises(ValueError, match="square"):
        dihedral_batch([torch.zeros(2, 1, 4, 6)], torch.zeros(2, 6), np.array([1, 1]))
