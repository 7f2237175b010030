"""Precise batch-norm statistics: recompute every BN layer's running mean/variance on training data.

Training keeps an exponential moving average of the batch statistics
(momentum 0.1, so mostly the last ~10 batches, taken while the weights were
still moving). For these nets that average can be far from the statistics
of the final weights: measured on the RGB-D net after one fine-tuning epoch,
eval-mode MSE on held-out pairs was 0.113 with the moving averages and 0.051
after recomputing them on 1,024 training pairs (the ``t_z`` output alone went
from 0.376 to 0.048), while the weights were unchanged. Recomputing them with
a plain average over a fixed subset of training batches (PreciseBN, as in Wu
& Johnson, "Rethinking 'Batch' in BatchNorm", 2021) removes that error; the
trainer does it after every epoch, before validation and checkpointing.
"""

from __future__ import annotations

import numpy as np


def batch_norm_layers(model) -> list:
    import torch

    return [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]


def recompute_bn_stats(model, batches, *, device=None, channels_last: bool = False) -> int:
    """Replace the running statistics of every BN layer by their average over ``batches``.

    Args:
        model: the network (any mode; restored afterwards).
        batches: iterable of input tuples ``(x1, ..., xk)`` of torch tensors (labels not needed).

    Returns the number of samples seen (0: the model is left unchanged).
    """
    import torch

    layers = batch_norm_layers(model)
    if not layers:
        return 0
    was_training = model.training
    saved = [(m.momentum, m.running_mean.clone(), m.running_var.clone(), m.num_batches_tracked.clone())
             for m in layers]
    for m in layers:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the batches below
    model.train()
    # Dropout would perturb the statistics the eval-mode network will see.
    dropouts = [m for m in model.modules() if isinstance(m, torch.nn.modules.dropout._DropoutNd)]
    for m in dropouts:
        m.eval()
    seen = 0
    with torch.no_grad():
        for inputs in batches:
            xs = []
            for x in inputs:
                x = x.to(device) if device is not None else x
                if channels_last and x.dim() == 4:
                    x = x.contiguous(memory_format=torch.channels_last)
                xs.append(x)
            model(*xs)
            seen += int(xs[0].shape[0])
    for m, (momentum, mean, var, count) in zip(layers, saved):
        m.momentum = momentum
        if seen == 0:
            m.running_mean.copy_(mean)
            m.running_var.copy_(var)
            m.num_batches_tracked.copy_(count)
    model.train(was_training)
    return seen


def subset_batches(dataset, n: int, batch_size: int, seed: int, epoch: int):
    """Batches (input tensors only) of ``n`` samples of a map-style dataset, drawn by ``(seed, epoch)``."""
    import torch

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), 0xB47]))
    idx = rng.permutation(len(dataset))[: min(int(n), len(dataset))]
    for k in range(0, len(idx), int(batch_size)):
        items = [dataset[int(i)] for i in idx[k:k + batch_size]]
        if len(items) < 2:  # a BN batch of one has no variance
            break
        yield tuple(torch.stack([it[j] for it in items]) for j in range(len(items[0]) - 1))
