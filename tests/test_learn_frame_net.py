"""The two-stream RGB-D network: size, output, normalisation buffers, a tiny overfit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rgbde.errors import InputError
from rgbde.learn.frame_net import FrameNet, compute_normalisation, feature_side, parameter_count


@pytest.mark.parametrize("size, count", [(184, 20_651_674), (128, 8_363_674), (96, 4_523_674)])
def test_parameter_count(size, count):
    # 184 px: 20.65 M, the figure measured for Garon et al.'s network (docstring of frame_net).
    assert parameter_count(FrameNet(size)) == count


def test_feature_side():
    assert [feature_side(s) for s in (184, 128, 96, 64)] == [5, 3, 2, 1]
    with pytest.raises(InputError):
        FrameNet(30)


def test_output_shape_range_and_bad_input():
    torch.manual_seed(0)
    net = FrameNet(64).eval()
    a, b = torch.randn(3, 4, 64, 64) * 10, torch.randn(3, 4, 64, 64) * 10
    with torch.no_grad():
        y = net(a, b)
    assert y.shape == (3, 6) and torch.all(y.abs() <= 1.0)
    with pytest.raises(InputError):
        net(torch.zeros(1, 4, 96, 96), torch.zeros(1, 4, 96, 96))
    with pytest.raises(InputError):
        net(torch.zeros(1, 3, 64, 64), torch.zeros(1, 3, 64, 64))


def test_normalisation_buffers_are_applied_and_saved():
    rng = np.random.default_rng(0)
    a = rng.normal([[0.2], [0.4], [0.6], [0.5]], [[0.1], [0.2], [0.3], [0.4]], size=(64, 4, 100)).reshape(64, 4, 10, 10)
    b = rng.normal(1.0, 2.0, size=(64, 4, 10, 10))
    mean_a, std_a, mean_b, std_b = compute_normalisation(a, b)
    np.testing.assert_allclose(mean_a, [0.2, 0.4, 0.6, 0.5], atol=0.03)
    np.testing.assert_allclose(std_a, [0.1, 0.2, 0.3, 0.4], rtol=0.05)
    np.testing.assert_allclose(mean_b, 1.0, atol=0.1)
    np.testing.assert_allclose(std_b, 2.0, rtol=0.05)

    torch.manual_seed(1)
    net = FrameNet(64).eval()
    plain = FrameNet(64).eval()
    plain.load_state_dict(net.state_dict())
    net.fit_normalisation({"a": a, "b": b})
    state = net.state_dict()
    for name in ("mean_a", "std_a", "mean_b", "std_b"):
        assert name in state
    np.testing.assert_allclose(net.normalisation()["std_b"], std_b)
    x_a, x_b = torch.randn(2, 4, 64, 64), torch.randn(2, 4, 64, 64)
    sa, ma = torch.tensor(std_a).view(1, 4, 1, 1), torch.tensor(mean_a).view(1, 4, 1, 1)
    sb, mb = torch.tensor(std_b).view(1, 4, 1, 1), torch.tensor(mean_b).view(1, 4, 1, 1)
    with torch.no_grad():
        torch.testing.assert_close(net(x_a, x_b), plain((x_a - ma) / sa, (x_b - mb) / sb), atol=1e-5, rtol=1e-4)
    with pytest.raises(InputError):
        net.set_normalisation(mean_a, -std_a, mean_b, std_b)


def test_tiny_overfit():
    torch.manual_seed(0)
    net = FrameNet(48, dropout=0.0)
    a, b = torch.rand(16, 4, 48, 48), torch.rand(16, 4, 48, 48)
    y = torch.rand(16, 6) * 1.6 - 0.8
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(50):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(net(a, b), y)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.4 * losses[0]  # 16 random samples: about 0.47 -> 0.13 in 50 steps
