"""Training losses on normalised pose deltas, per sample.

A label is ``(t / range_t, r / range_r)`` (``rgbde.learn.event_samples``), so
both halves are unitless and comparable.

- ``mse``: the mean of the six squared errors, the papers' loss. Its minimiser
  is the conditional mean of the label given the input.
- ``norm``: the mean of the two Euclidean error norms, translation and
  rotation (smoothed by ``eps`` so the gradient is defined at zero). The
  metrics ``rgbde validate`` reports are exactly these norms (times the
  ranges; the rotation angle is the norm of the rotation-vector difference to
  first order), and the minimiser of an expected norm is the conditional
  geometric median, so this loss optimises the reported mean errors directly
  where an input leaves the label uncertain (depth, out-of-plane rotation).
"""

from __future__ import annotations

#: Loss name -> what it is (for errors and docs).
LOSSES = {"mse": "mean squared error (papers)", "norm": "mean Euclidean error norm of translation and rotation"}

NORM_EPS = 1e-3


def per_sample_loss(name: str, prediction, label):
    """(N,) loss of each sample: ``prediction`` and ``label`` (N, 6) torch tensors, normalised units."""
    import torch

    err = prediction - label
    if name == "mse":
        return (err ** 2).mean(dim=1)
    if name == "norm":
        sq_t = (err[:, :3] ** 2).sum(dim=1)
        sq_r = (err[:, 3:] ** 2).sum(dim=1)
        eps2 = NORM_EPS ** 2
        return 0.5 * (torch.sqrt(sq_t + eps2) + torch.sqrt(sq_r + eps2)) - NORM_EPS
    raise ValueError(f"unknown loss {name!r}; expected one of {', '.join(LOSSES)}")
