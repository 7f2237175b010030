"""Test-time view averaging: a net's delta averaged over flipped (and turned) copies of its input.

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

The quarter turns about the crop centre (and their mirrors) are valid views
too: with ``fx = fy`` a quarter turn of the image is the scene turned 90 deg
about the optical axis (``rgbde.learn.augment.DIHEDRAL``, label map
``dihedral_label_map``); the four flips are the diagonal members of that group.

Modes (``TEST_TIME_VIEWS``): ``none``; ``mirror`` (identity and left-right,
2 passes); ``flip4`` (identity, left-right, upside-down and both, 4 passes);
``d4`` (all eight symmetries of the square, 8 passes). On the event net flip4
removes about 3 % of the translation and 6 % of the rotation error for four
times the cost (measured tables: docs/history/training_rounds.md).

A weights file asks for a mode in its metadata (``"test_time"``; set by
``rgbde test-time``); ``load_weights`` then returns the wrapped net, so
validation, the trackers (PyTorch and ONNX) and ``rgbde export`` all use it.
Training tools load the bare net (``test_time=False``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from rgbde.learn.augment import DIHEDRAL, apply_dihedral, dihedral_label_map

#: The members of ``DIHEDRAL`` (transpose, flip W, flip H) that are single flips or none.
IDENTITY, FLIP_W, FLIP_H, FLIP_BOTH = (False, False, False), (False, True, False), (False, False, True), \
    (False, True, True)

#: Mode -> its views, as elements of ``rgbde.learn.augment.DIHEDRAL`` (the first is the input itself).
TEST_TIME_VIEWS = {
    "none": (IDENTITY,),
    "mirror": (IDENTITY, FLIP_W),
    "flip4": (IDENTITY, FLIP_W, FLIP_H, FLIP_BOTH),
    "d4": DIHEDRAL,
}
TEST_TIME_MODES = tuple(TEST_TIME_VIEWS)


def view_signs(dims: tuple) -> np.ndarray:
    """(6,) label signs of the view that flips the tensor axes ``dims`` (3: width, 2: height; the diagonal maps).

    Left-right ``(-tx, ty, tz, rx, -ry, -rz)``, upside down ``(tx, -ty, tz, -rx, ry, -rz)``.
    """
    return np.diag(dihedral_label_map((False, 3 in dims, 2 in dims))).copy()


class FlipAveraged(nn.Module):
    """``net`` averaged over the image ``views`` (``DIHEDRAL`` elements); inputs (N, C, S, S), output (N, 6).

    View ``k`` shows the scene moved by ``L_k`` (label map), so its delta is
    mapped back by ``L_k^T`` (orthogonal) before the mean.
    """

    def __init__(self, net: nn.Module, views: tuple):
        super().__init__()
        self.net = net
        self.views = tuple(tuple(bool(b) for b in v) for v in views)
        # Row vectors: y_back = y @ L_k (= L_k^T y).
        self.register_buffer("maps", torch.from_numpy(np.stack([dihedral_label_map(v) for v in self.views])),
                             persistent=False)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        n, k = inputs[0].shape[0], len(self.views)
        batched = [torch.cat([apply_dihedral(x, v) if any(v) else x for v in self.views], 0) for x in inputs]
        y = self.net(*batched).reshape(k, n, -1)
        return torch.matmul(y, self.maps.to(y.dtype)).mean(0)


def with_test_time(net: nn.Module, mode: str | None) -> nn.Module:
    """``net`` wrapped for test-time ``mode`` (None or "none": unchanged)."""
    if mode in (None, "none"):
        return net
    if mode not in TEST_TIME_VIEWS:
        raise ValueError(f"unknown test-time mode {mode!r}; expected one of {', '.join(TEST_TIME_MODES)}")
    return FlipAveraged(net, TEST_TIME_VIEWS[mode]).train(net.training)
