"""Training losses: values, and that the norm loss's minimiser lowers the reported mean errors."""

import numpy as np
import pytest
import torch

from rgbde.learn.losses import NORM_EPS, per_sample_loss
from rgbde.learn.metrics import delta_errors


def test_mse_is_the_papers_mean_squared_error():
    p, y = torch.randn(10, 6), torch.randn(10, 6)
    torch.testing.assert_close(per_sample_loss("mse", p, y).mean(), torch.nn.functional.mse_loss(p, y))


def test_norm_is_the_mean_of_the_two_error_norms():
    p = torch.tensor([[0.3, 0.4, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0, 2.0, 2.0]])
    got = per_sample_loss("norm", p, torch.zeros(2, 6))
    eps = NORM_EPS
    expected = torch.tensor([0.5 * (np.hypot(0.5, eps) + eps) - eps, 0.5 * (eps + np.hypot(3.0, eps)) - eps],
                            dtype=torch.float32)
    torch.testing.assert_close(got, expected)
    assert float(per_sample_loss("norm", torch.ones(1, 6), torch.ones(1, 6))) == 0.0
    with pytest.raises(ValueError, match="unknown loss"):
        per_sample_loss("l1", p, p)


def _best_constant(loss, labels, steps=3000):
    c = torch.zeros(1, 6, requires_grad=True)
    opt = torch.optim.Adam([c], lr=0.01)
    for _ in range(steps):
        opt.zero_grad()
        per_sample_loss(loss, c.expand_as(labels), labels).mean().backward()
        opt.step()
    return c.detach().numpy()[0]


def test_the_norm_loss_minimiser_has_lower_mean_errors_than_the_mse_minimiser():
    """Skewed label clouds: the geometric median (norm) beats the mean (MSE) on mean Euclidean error."""
    rng = np.random.default_rng(0)
    labels = np.concatenate([rng.normal(0.0, 0.05, (80, 6)), rng.normal(0.8, 0.05, (20, 6))]).astype(np.float32)
    y = torch.from_numpy(labels)
    errors = {}
    for loss in ("mse", "norm"):
        c = _best_constant(loss, y)
        t, r = delta_errors(np.broadcast_to(c, labels.shape), labels, 0.04, np.radians(35.0))
        errors[loss] = (t.mean(), r.mean())
    np.testing.assert_allclose(_best_constant("mse", y), labels.mean(0), atol=2e-3)
    assert errors["norm"][0] < 0.8 * errors["mse"][0] and errors["norm"][1] < 0.8 * errors["mse"][1]
