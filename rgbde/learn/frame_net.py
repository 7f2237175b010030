"""Garon et al.'s two-stream RGB-D tracking network (ECCV 2018; the paper's fig. 3b).

Architecture (``S`` = input side; ``fire-x-y`` squeezes to x channels and
expands to y, half 1x1 and half 3x3 convolutions, as SqueezeNet)::

    A (4, S, S)                          B (4, S, S)
    normalise (mean/std of A)            normalise (mean/std of B)
    conv3-64 stride 2, ELU, BN           conv3-64 stride 2, ELU, BN
    fire-32-64 ++ skip, pool 2, BN       fire-32-64 ++ skip, pool 2, BN   -> 128 ch each
                    concatenate                                          -> 256
                    fire-64-256  ++ skip, pool 2, BN, dropout2d 0.3      -> 512
                    fire-128-512 ++ skip, pool 2, BN, dropout2d 0.3      -> 1024
                    fire-256-512 ++ skip, pool 2, BN                     -> 1536
                    flatten, dropout 0.3, FC-500, ELU, BN1d, FC-6, tanh

"``++ skip``" is the skip link: the fire module's output is concatenated with
its input before the 2x2 max pooling. Activations are ELU, as in the authors'
code; batch norm follows the activation.

Dropout placement follows the authors' released network (2D dropout 0.3 after
the first two shared fire blocks, dropout 0.3 on the flattened features before
FC-500); the RGB-D-E paper's caption (30 % after every fire module and FC-500)
describes its event net.

Parameter count: the paper's figure names the last module ``fire-256-1024``;
the authors' code expands it to 512 (256 1x1 + 256 3x3), which with the skip
link makes 1536 channels. That is what we build, and at S = 184 it gives
**20,651,674 parameters** (20.65 M, 79 MiB fp32), the figure of the issue;
19.2 M of them are FC-500 (1536 x 5 x 5 inputs). Expanding to 1024 would give
2048 x 5 x 5 inputs to FC-500 and about 27.3 M parameters. Other input sizes
change only FC-500: the feature side is ``((S - 3) // 2 + 1)`` halved four
times (184 -> 5, 128 -> 3, 96 -> 2): 8.36 M parameters at 128, 4.52 M at 96, 2.22 M at 64.

Inputs are normalised inside ``forward`` by per-channel buffers
(``mean_a``, ``std_a``, ``mean_b``, ``std_b``, saved with the weights); set
them with ``set_normalisation`` or ``fit_normalisation`` (from a training
subset; ``compute_normalisation``). Until then they are 0 / 1.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from rgbde.errors import InputError
# Both nets open with a 3x3 stride-2 convolution and pool 2x2 four times: one formula of the last feature side.
from rgbde.learn.event_net import feature_side

#: Channels per input: R, G, B, relative depth (``rgbde.learn.frame_samples``).
IN_CHANNELS = 4


class Fire(nn.Module):
    """SqueezeNet fire module: 1x1 squeeze, then 1x1 and 3x3 expands concatenated, ELU."""

    def __init__(self, in_channels: int, squeeze: int, expand1x1: int, expand3x3: int):
        super().__init__()
        self.squeeze = nn.Conv2d(in_channels, squeeze, kernel_size=1)
        self.expand1x1 = nn.Conv2d(squeeze, expand1x1, kernel_size=1)
        self.expand3x3 = nn.Conv2d(squeeze, expand3x3, kernel_size=3, padding=1)
        self.out_channels = expand1x1 + expand3x3

    def forward(self, x):
        s = F.elu(self.squeeze(x))
        return F.elu(torch.cat([self.expand1x1(s), self.expand3x3(s)], 1))


class FireBlock(nn.Module):
    """Fire module with skip link (output ++ input), 2x2 max pooling, batch norm, optional dropout."""

    def __init__(self, in_channels: int, squeeze: int, expand: int, dropout: float = 0.0):
        super().__init__()
        self.fire = Fire(in_channels, squeeze, expand // 2, expand // 2)
        self.out_channels = in_channels + expand
        self.bn = nn.BatchNorm2d(self.out_channels)
        self.dropout = nn.Dropout2d(dropout) if dropout > 0 else nn.Identity()

    def forward(self, x):
        x = torch.cat([self.fire(x), x], 1)
        return self.dropout(self.bn(F.max_pool2d(x, 2)))


class _Stem(nn.Module):
    """One input stream: conv3-64 (stride 2), ELU, BN, then fire-32-64 block."""

    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(IN_CHANNELS, 64, kernel_size=3, stride=2)
        self.bn = nn.BatchNorm2d(64)
        self.fire = FireBlock(64, 32, 64)

    def forward(self, x):
        return self.fire(self.bn(F.elu(self.conv(x))))


class FrameNet(nn.Module):
    """Two-stream RGB-D delta network. ``forward(a, b) -> (N, 6)`` in [-1, 1].

    Args:
        input_size: side S of both inputs (4, S, S) [px]; at least 48.
        dropout: dropout probability (Garon: 0.3).

    Example:
        >>> net = FrameNet(input_size=96).eval()
        >>> net(torch.zeros(2, 4, 96, 96), torch.zeros(2, 4, 96, 96)).shape
        torch.Size([2, 6])
    """

    def __init__(self, input_size: int = 184, *, dropout: float = 0.3):
        super().__init__()
        self.input_size = int(input_size)
        side = feature_side(self.input_size)
        if side < 1:
            raise InputError("input_size", f"too small for four 2x2 poolings after the stride-2 conv: {input_size}")
        self.stem_a = _Stem()
        self.stem_b = _Stem()
        self.block1 = FireBlock(256, 64, 256, dropout)     # fire-64-256  -> 512
        self.block2 = FireBlock(512, 128, 512, dropout)    # fire-128-512 -> 1024
        self.block3 = FireBlock(1024, 256, 512)            # fire-256-512 -> 1536 (see module doc)
        self.view_size = self.block3.out_channels * side * side
        self.dropout = nn.Dropout(dropout)
        self.fc1 = nn.Linear(self.view_size, 500)
        self.fc_bn = nn.BatchNorm1d(500)
        self.fc2 = nn.Linear(500, 6)
        for name in ("mean_a", "mean_b"):
            self.register_buffer(name, torch.zeros(IN_CHANNELS))
        for name in ("std_a", "std_b"):
            self.register_buffer(name, torch.ones(IN_CHANNELS))

    def set_normalisation(self, mean_a, std_a, mean_b, std_b) -> None:
        """Set the per-channel input statistics (4,) each; std must be positive."""
        values = {}
        for name, v in (("mean_a", mean_a), ("std_a", std_a), ("mean_b", mean_b), ("std_b", std_b)):
            t = torch.as_tensor(np.asarray(v, dtype=np.float32)).reshape(-1)
            if t.numel() != IN_CHANNELS or not torch.all(torch.isfinite(t)):
                raise InputError(name, f"expected {IN_CHANNELS} finite values, got {tuple(t.shape)}")
            if name.startswith("std") and not torch.all(t > 0):
                raise InputError(name, f"standard deviations must be positive, got {t.tolist()}")
            values[name] = t
        with torch.no_grad():
            for name, t in values.items():
                getattr(self, name).copy_(t)

    def fit_normalisation(self, batch: dict, stats: dict | None = None) -> None:
        """Set the statistics from a training subset ``{"a": (N, 4, S, S), "b": ...}``.

        ``stats`` (dataset-wide statistics from the trainer) is not needed here.
        """
        self.set_normalisation(*compute_normalisation(batch["a"], batch["b"]))

    def normalisation(self) -> dict[str, np.ndarray]:
        """The current statistics as numpy arrays (copies)."""
        return {n: getattr(self, n).detach().cpu().numpy().copy() for n in ("mean_a", "std_a", "mean_b", "std_b")}

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        expected = (IN_CHANNELS, self.input_size, self.input_size)
        if not torch.jit.is_tracing() and (tuple(a.shape[-3:]) != expected or a.shape != b.shape):
            raise InputError("a/b", f"expected (N, {IN_CHANNELS}, {self.input_size}, {self.input_size}) each, "
                                    f"got {tuple(a.shape)} and {tuple(b.shape)}")
        dtype = self.fc1.weight.dtype
        a = (a.to(dtype) - self.mean_a.view(1, -1, 1, 1).to(dtype)) / self.std_a.view(1, -1, 1, 1).to(dtype)
        b = (b.to(dtype) - self.mean_b.view(1, -1, 1, 1).to(dtype)) / self.std_b.view(1, -1, 1, 1).to(dtype)
        x = torch.cat([self.stem_a(a), self.stem_b(b)], 1)
        x = self.block3(self.block2(self.block1(x)))
        x = self.dropout(torch.flatten(x, 1))
        x = self.fc_bn(F.elu(self.fc1(x)))
        return torch.tanh(self.fc2(x))


def compute_normalisation(a, b, *, max_samples: int = 2048, min_std: float = 0.05):
    """Per-channel mean and std of inputs A and B over (up to ``max_samples`` of) a training subset.

    Args:
        a, b: (N, 4, S, S) arrays or tensors (any float dtype).
        min_std: floor of each std, in the inputs' units ([0, 1] colour, metres).
            A constant channel would divide by zero, and a nearly constant one
            (the blue channel of a yellow object's render: std ~0.014) would
            blow its rare bright pixels up to ~70 units; 0.05 caps that at 20.

    Returns:
        ``(mean_a, std_a, mean_b, std_b)``, (4,) float32 numpy each.
    """
    out = []
    for name, x in (("a", a), ("b", b)):
        x = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
        if x.ndim != 4 or x.shape[1] != IN_CHANNELS:
            raise InputError(name, f"expected (N, {IN_CHANNELS}, S, S), got {x.shape}")
        x = x[:max_samples]
        mean = np.zeros(IN_CHANNELS)
        std = np.zeros(IN_CHANNELS)
        for c in range(IN_CHANNELS):
            ch = x[:, c].astype(np.float64)
            mean[c] = ch.mean()
            std[c] = max(ch.std(), min_std)
        out += [mean.astype(np.float32), std.astype(np.float32)]
    return tuple(out)


def parameter_count(net: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in net.parameters() if p.requires_grad)
