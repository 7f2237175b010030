"""Label-exact data augmentation for the delta networks: the left-right mirror.

Mirroring a sample's images left-right (about the vertical line through the
crop centre) shows the mirror image of the scene, ``M = diag(-1, 1, 1)`` in
camera axes: a projection commutes with it, so the events or RGB-D pixels of
the mirrored scene are exactly the mirrored pixels. The pose delta of the
mirrored scene is ``t' = M t`` and ``R' = M R M``, whose rotation vector is
``det(M) M r = (r_x, -r_y, -r_z)`` (a rotation vector is a pseudo-vector).
So a mirrored sample keeps an exact label after multiplying it by
``MIRROR_LABEL_SIGNS`` when the crop is centred on the principal point, as the
RGB-D samples are (the prior pose is on the optical axis). The event samples'
crops are offset by N(0, 25) px: flipping about the crop centre then mirrors
the scene about a plane tilted by the offset's angle (about 5 deg at 1
sigma), so their mirrored labels are approximate to that angle. The object itself is mirrored too; the default duck
is close to bilaterally symmetric, so its mirror image is close to the duck
in another orientation, and the mirrored background photo and light are
as likely as the originals.

The draws are a function of ``(seed, epoch, step, rank)`` only, so a resumed
run repeats them exactly.
"""

from __future__ import annotations

import numpy as np

#: Label (t_x, t_y, t_z, r_x, r_y, r_z) of the mirrored scene = label * these signs.
MIRROR_LABEL_SIGNS = np.array([-1.0, 1.0, 1.0, 1.0, -1.0, -1.0], dtype=np.float32)


def mirror_flags(batch_size: int, prob: float, seed: int, epoch: int, step: int, rank: int = 0) -> np.ndarray:
    """(batch_size,) bool: which samples of a batch to mirror (deterministic in its arguments)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), int(step), int(rank), 0x4D1]))
    return rng.uniform(size=int(batch_size)) < float(prob)


def mirror_batch(inputs, label, flags: np.ndarray):
    """Mirror the flagged samples of a batch: images (N, C, H, W) flipped along W, labels re-signed.

    ``inputs``: list of torch tensors; ``label``: (N, 6) torch tensor. Returns new tensors.
    """
    import torch

    sel = torch.from_numpy(np.asarray(flags, dtype=bool))
    if not bool(sel.any()):
        return inputs, label
    out = []
    for x in inputs:
        x = x.clone()
        x[sel] = torch.flip(x[sel], dims=[-1])
        out.append(x)
    label = label.clone()
    label[sel] = label[sel] * torch.from_numpy(MIRROR_LABEL_SIGNS).to(label.dtype)
    return out, label
