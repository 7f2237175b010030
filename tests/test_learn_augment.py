"""The mirror augmentation's label transform is the exact delta of the mirrored scene."""

import numpy as np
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
