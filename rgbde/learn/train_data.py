"""What a training run reads: samples by index (from shards or made on the fly) and each epoch's batches.

The batch order of epoch ``e`` depends only on ``(seed, e)`` (``epoch_order``),
so a resumed run sees the batches an uninterrupted one would; under DDP each
rank takes its slice of every global batch (``rank_batches``).
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError


class ArrayDataset:
    """Map-style dataset over a ``ShardedData`` (or any ``get(i) -> dict``) restricted to ``indices``."""

    def __init__(self, source, indices, input_keys):
        self.source = source
        self.indices = np.asarray(indices, dtype=np.int64)
        self.input_keys = tuple(input_keys)

    def __len__(self):
        return len(self.indices)

    def __getitem__(self, i):
        import torch

        sample = self.source.get(int(self.indices[i]))
        out = tuple(torch.from_numpy(np.array(sample[k], dtype=np.float32)) for k in self.input_keys)
        return out + (torch.from_numpy(np.array(sample["label"], dtype=np.float32)),)


class OnTheFlySource:
    """``get(i)`` generates sample ``i`` of a dataset (inside each DataLoader worker)."""

    def __init__(self, kind: str, cfg, seed: int, n: int, object_ref: str | None = None):
        from rgbde.learn.shards import SampleMaker

        self.maker = SampleMaker(kind, cfg, seed, object_ref=object_ref)
        self.n = int(n)
        self.stats = None
        self.object = self.maker.object_identity

    def __len__(self):
        return self.n

    def get(self, i: int) -> dict:
        return self.maker(i)


def epoch_order(n: int, seed: int, epoch: int) -> np.ndarray:
    """The permutation of ``range(n)`` used in ``epoch`` (a function of seed and epoch only)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), 0x5EED])).permutation(n)


def rank_batches(n: int, seed: int, epoch: int, batch_size: int, rank: int, world: int) -> list[np.ndarray]:
    """This rank's batches of positions for ``epoch``: full global batches only, each split over ranks."""
    order = epoch_order(n, seed, epoch)
    per_rank = batch_size // world
    if per_rank < 1:
        raise InputError("batch_size", f"{batch_size} is smaller than the {world} processes")
    steps = n // (per_rank * world)
    if steps < 1:
        raise InputError("data", f"{n} training samples do not fill one batch of {per_rank * world}")
    order = order[: steps * per_rank * world].reshape(steps, world, per_rank)
    return [order[s, rank] for s in range(steps)]


def split_indices(n: int, val_fraction: float, group: int) -> tuple[np.ndarray, np.ndarray]:
    """Train/validation indices: the last ``val_fraction`` of the samples, cut at a background group."""
    n_val = int(round(n * val_fraction / group)) * group
    if val_fraction > 0 and n_val == 0 and n > group:
        n_val = group
    return np.arange(n - n_val), np.arange(n - n_val, n)


__all__ = ["ArrayDataset", "OnTheFlySource", "epoch_order", "rank_batches", "split_indices"]
