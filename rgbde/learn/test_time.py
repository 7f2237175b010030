"""Test-time flip averaging: a net's delta averaged over flipped copies of its input.

Flipping a sample's images left-right (about the crop centre) shows the mirror
image of the scene, ``M_x = diag(-1, 1, 1)`` in camera axes; flipping them
upside down shows ``M_y = diag(1, -1, 1)``; both is the scene turned 180 deg
about the optical axis. Each is another valid sample whose label is the
original's times a sign vector: translation ``A t`` and rotation vector
``det(A) A r`` (a pseudo-vector) for the diagonal ``A`` (``rgbde.learn.augment``
derives the left-right case; exact for crops on the principal point or in the
trackers' view frame, and approximate to the crop offset's angle, ~5 deg, for
the event samples). A net's errors on a sample and on its flipped copies are
only partly correlated, so the average of the predictions mapped back,
``mean_k s_k * f(flip_k(x))``, is an ensemble at the price of one pass per view
(batched together). The averaged predictor is exactly equivariant to the flips,
which the bare net only approximates.

Modes (``TEST_TIME_VIEWS``): ``none``; ``mirror`` (identity and left-right,
2 passes); ``flip4`` (identity, left-right, upside-down and both, 4 passes).
Measured on 500 fresh event samples (seed 123), event round 10: bare 9.84 mm /
10.95 deg, mirror 9.53 / 10.40, flip4 9.38 / 10.14; docs/training.md has the
table over three seeds.

A weights file asks for a mode in its metadata (``"test_time"``; set by
``rgbde test-time``); ``load_weights`` then returns the wrapped net, so
validation, the trackers (PyTorch and ONNX) and ``rgbde export`` all use it.
Training tools load the bare net (``test_time=False``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from rgbde.learn.augment import MIRROR_LABEL_SIGNS

#: Label signs of the scene seen through a flip of the image's width (W) or height (H) axis.
FLIP_LABEL_SIGNS = {
    3: MIRROR_LABEL_SIGNS,                                             # W: M_x, (-tx, ty, tz, rx, -ry, -rz)
    2: np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0], dtype=np.float32),  # H: M_y, (tx, -ty, tz, -rx, ry, -rz)
}

#: Mode -> the image axes flipped in each view (() is the input itself).
TEST_TIME_VIEWS = {
    "none": ((),),
    "mirror": ((), (3,)),
    "flip4": ((), (3,), (2,), (2, 3)),
}
TEST_TIME_MODES = tuple(TEST_TIME_VIEWS)


def view_signs(dims: tuple) -> np.ndarray:
    """(6,) label signs of the view that flips the image axes ``dims`` (products of the single flips)."""
    signs = np.ones(6, dtype=np.float32)
    for d in dims:
        signs = signs * FLIP_LABEL_SIGNS[d]
    return signs


class FlipAveraged(nn.Module):
    """``net`` with test-time averaging over the flips ``views``; the same inputs (N, C, H, W) and output (N, 6)."""

    def __init__(self, net: nn.Module, views: tuple):
        super().__init__()
        self.net = net
        self.views = tuple(tuple(v) for v in views)
        self.register_buffer("signs", torch.from_numpy(np.stack([view_signs(v) for v in self.views])),
                             persistent=False)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        n, k = inputs[0].shape[0], len(self.views)
        batched = [torch.cat([torch.flip(x, dims=list(v)) if v else x for v in self.views], 0) for x in inputs]
        y = self.net(*batched).reshape(k, n, -1) * self.signs.to(inputs[0].dtype)[:, None, :]
        return y.mean(0)


def with_test_time(net: nn.Module, mode: str | None) -> nn.Module:
    """``net`` wrapped for test-time ``mode`` (None or "none": unchanged)."""
    if mode in (None, "none"):
        return net
    if mode not in TEST_TIME_VIEWS:
        raise ValueError(f"unknown test-time mode {mode!r}; expected one of {', '.join(TEST_TIME_MODES)}")
    return FlipAveraged(net, TEST_TIME_VIEWS[mode]).train(net.training)
