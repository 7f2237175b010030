"""The event network of the RGB-D-E paper (section 4.3, fig. 3a), on Garon et al.'s backbone.

Input: raw Event Spike Tensors (N, 9, S, S) (positive minus negative counts per
time bin); the network divides them by ``tensor_max`` (a buffer: the largest
voxel seen in training, as the paper normalises) first. Then:

- ``kernel-5``: a learnable 5-tap filter along the time bins, shared by all
  pixels (zero padding, so 9 channels stay 9), initialised as a normalised
  Gaussian; written as a 1x1 convolution with a banded 9x9 weight built from the
  5 taps, which exports to ONNX and runs channels-last;
- ``conv-3-64``: 3x3, 64 filters, stride 2, no padding; ELU; batch norm;
- four fire modules (SqueezeNet: 1x1 squeeze, then parallel 1x1 and 3x3
  expands concatenated; ELU after each), each with a skip link (its input
  concatenated to its output), 2x2 max pooling, batch norm and 30% dropout;
- ``FC-500``, ELU, batch norm, 30% dropout; ``FC-6``; tanh.

Widths follow the authors' released DeepTrack code, which is what reaches the
6.55 M parameters measured at 150 x 150: squeeze / expand-per-branch
(32, 32), (64, 64), (64, 128), (128, 128), so the blocks output 128, 256, 512
and 768 channels with their skips. The paper's figure labels them fire-32-64,
fire-64-128, fire-128-256, fire-128-512; read literally as squeeze-x /
expand-y-total, the last two would give 8.6 M parameters (the FC-500 on a
1024 x 4 x 4 map dominates), which does not match the measured count.

Output: (N, 6) in [-1, 1], the normalised delta ``(t_d / 0.04 m, rotvec_d / 35 deg)``
in the event camera frame.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

#: (squeeze, expand per branch) of the four fire modules.
FIRE_WIDTHS = ((32, 32), (64, 64), (64, 128), (128, 128))


def gaussian_taps(size: int = 5, sigma: float = 1.0) -> torch.Tensor:
    """(size,) normalised Gaussian centred on the middle tap."""
    x = torch.arange(size, dtype=torch.float64) - (size - 1) / 2.0
    g = torch.exp(-0.5 * (x / sigma) ** 2)
    return (g / g.sum()).float()


class TemporalKernel(nn.Module):
    """A learnable ``size``-tap filter over the time bins, shared by every pixel.

    ``out[:, b] = sum_k taps[k] * in[:, b + k - size // 2]`` (zeros beyond the ends).
    """

    def __init__(self, bins: int = 9, size: int = 5, sigma: float = 1.0):
        super().__init__()
        self.bins, self.size = int(bins), int(size)
        self.taps = nn.Parameter(gaussian_taps(size, sigma))
        # band[k, b_out, b_in] = 1 where b_in = b_out + k - size // 2
        band = torch.zeros(size, bins, bins)
        for k in range(size):
            for b in range(bins):
                j = b + k - size // 2
                if 0 <= j < bins:
                    band[k, b, j] = 1.0
        self.register_buffer("band", band, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        weight = torch.einsum("k,kij->ij", self.taps, self.band)[:, :, None, None]
        return F.conv2d(x, weight)


class Fire(nn.Module):
    """SqueezeNet fire module with ELU: squeeze 1x1, then 1x1 and 3x3 expands concatenated."""

    def __init__(self, in_channels: int, squeeze: int, expand: int):
        super().__init__()
        self.squeeze = nn.Conv2d(in_channels, squeeze, 1)
        self.expand1 = nn.Conv2d(squeeze, expand, 1)
        self.expand3 = nn.Conv2d(squeeze, expand, 3, padding=1)
        self.out_channels = 2 * expand

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = F.elu(self.squeeze(x))
        return F.elu(torch.cat([self.expand1(s), self.expand3(s)], 1))


class FireBlock(nn.Module):
    """Fire module with skip concatenation, 2x2 max pooling, batch norm and dropout."""

    def __init__(self, in_channels: int, squeeze: int, expand: int, dropout: float):
        super().__init__()
        self.fire = Fire(in_channels, squeeze, expand)
        self.out_channels = in_channels + self.fire.out_channels
        self.bn = nn.BatchNorm2d(self.out_channels)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.max_pool2d(torch.cat([self.fire(x), x], 1), 2)
        return self.drop(self.bn(x))


def feature_side(input_size: int, blocks: int = 4) -> int:
    """Spatial side of the last feature map: conv 3x3 stride 2 (no padding), then ``blocks`` 2x2 pools."""
    side = (int(input_size) - 3) // 2 + 1
    for _ in range(blocks):
        side //= 2
    return side


class EventNet(nn.Module):
    """Event spike tensor (N, bins, S, S) raw counts -> (N, 6) normalised pose delta.

    Args:
        input_size: the tensors' side S (150 in the paper; >= 48).
        bins: time bins (9).
        dropout: dropout probability (0.3).

    Buffers saved with the weights: ``tensor_max`` (the divisor of the raw counts).
    """

    input_keys = ("spikes",)

    def __init__(self, input_size: int = 150, bins: int = 9, dropout: float = 0.3):
        super().__init__()
        if feature_side(input_size) < 1:
            raise ValueError(f"input_size {input_size} is too small for the event net (need >= 48)")
        self.input_size, self.bins = int(input_size), int(bins)
        self.register_buffer("tensor_max", torch.tensor(1.0))
        self.temporal = TemporalKernel(bins, 5)
        self.conv = nn.Conv2d(bins, 64, 3, stride=2)
        self.bn0 = nn.BatchNorm2d(64)
        blocks, channels = [], 64
        for squeeze, expand in FIRE_WIDTHS:
            block = FireBlock(channels, squeeze, expand, dropout)
            blocks.append(block)
            channels = block.out_channels
        self.blocks = nn.Sequential(*blocks)
        side = feature_side(input_size)
        self.view_size = channels * side * side
        self.fc1 = nn.Linear(self.view_size, 500)
        self.fc_bn = nn.BatchNorm1d(500)
        self.fc_drop = nn.Dropout(dropout)
        self.fc2 = nn.Linear(500, 6)

    def fit_normalisation(self, batch: dict, stats: dict | None = None) -> None:
        """Set ``tensor_max`` from the dataset's largest |voxel| (``stats["spikes"]["max_abs"]``),
        else from ``batch["spikes"]``."""
        if stats is not None and "spikes" in stats:
            value = float(stats["spikes"]["max_abs"])
        else:
            value = float(torch.as_tensor(batch["spikes"]).abs().max())
        self.tensor_max.fill_(max(value, 1e-6))

    def normalisation(self) -> dict:
        """The input normalisation as plain numbers (for the weights' metadata)."""
        return {"tensor_max": float(self.tensor_max)}

    def forward(self, spikes: torch.Tensor) -> torch.Tensor:
        x = spikes / self.tensor_max
        x = self.temporal(x)
        x = self.bn0(F.elu(self.conv(x)))
        x = self.blocks(x)
        x = torch.flatten(x, 1)
        x = self.fc_drop(self.fc_bn(F.elu(self.fc1(x))))
        return torch.tanh(self.fc2(x))


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def mib_fp32(module: nn.Module) -> float:
    return count_parameters(module) * 4 / 2**20


__all__ = ["EventNet", "Fire", "FireBlock", "TemporalKernel", "count_parameters", "feature_side", "gaussian_taps", "mib_fp32"]
