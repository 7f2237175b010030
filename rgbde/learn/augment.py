"""Label-exact data augmentation for the delta networks: the mirror and the square's symmetries.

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

The same argument holds for every symmetry of the square crop (the dihedral
group D4: four quarter turns about the crop centre, each with or without the
mirror). A pixel map ``p -> A p`` (``A`` a 2 x 2 signed permutation, pixel axes
= camera x and y) is the scene moved by ``M = diag(A, 1)`` in camera axes,
exact when ``fx = fy`` (the DAVIS model here) and the crop is centred on the
principal point: the label becomes ``(M t, det(M) M r)`` (``dihedral_label_map``).
The quarter turns and the half turn are proper rotations about the optical axis,
so they need no mirrored object at all. ``dihedral`` augmentation gives every
training sample a uniformly random one of the eight.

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


#: The eight symmetries of the square as (transpose, flip W, flip H): the
#: image is transposed first, then flipped. Element 0 is the identity.
DIHEDRAL = tuple((tr, fw, fh) for tr in (False, True) for fw in (False, True) for fh in (False, True))


def dihedral_matrix(element: tuple) -> np.ndarray:
    """(3, 3) ``M``: the camera-frame motion of the scene that one image symmetry shows.

    ``element`` = (transpose, flip_w, flip_h). Content at centred pixel ``p``
    moves to ``F T p`` (``T`` swaps x and y, ``F`` negates the flipped axes).
    """
    transpose, flip_w, flip_h = element
    T = np.array([[0.0, 1.0], [1.0, 0.0]]) if transpose else np.eye(2)
    F = np.diag([-1.0 if flip_w else 1.0, -1.0 if flip_h else 1.0])
    M = np.eye(3)
    M[:2, :2] = F @ T
    return M


def dihedral_label_map(element: tuple) -> np.ndarray:
    """(6, 6) float32 ``L``: label of the transformed sample = ``L @ label`` (translation ``M t``, rotation ``det(M) M r``).

    The two label ranges are per block, so the map is the same on normalised labels.
    """
    M = dihedral_matrix(element)
    L = np.zeros((6, 6))
    L[:3, :3] = M
    L[3:, 3:] = np.linalg.det(M) * M
    return L.astype(np.float32)


def apply_dihedral(x, element: tuple):
    """Image tensor (..., H, W) with H == W transformed by ``element`` (transpose, then flips)."""
    import torch

    transpose, flip_w, flip_h = element
    if transpose:
        x = x.transpose(-1, -2)
    dims = [d for d, on in ((-1, flip_w), (-2, flip_h)) if on]
    return torch.flip(x, dims=dims) if dims else x


def dihedral_choices(batch_size: int, seed: int, epoch: int, step: int, rank: int = 0) -> np.ndarray:
    """(batch_size,) int in [0, 8): each sample's element of ``DIHEDRAL`` (deterministic in its arguments)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), int(step), int(rank), 0xD4]))
    return rng.integers(0, len(DIHEDRAL), size=int(batch_size))


def dihedral_batch(inputs, label, choices: np.ndarray):
    """Each sample ``i`` of a batch through ``DIHEDRAL[choices[i]]``: images (N, C, S, S), labels (N, 6) mapped.

    ``inputs``: list of torch tensors; ``label``: (N, 6) torch tensor. Returns new tensors.
    """
    import torch

    choices = np.asarray(choices, dtype=np.int64)
    if not choices.any():
        return inputs, label
    out = [x.clone() for x in inputs]
    label = label.clone()
    for k in np.unique(choices):
        if k == 0:
            continue
        sel = torch.from_numpy(choices == k)
        for x_out, x in zip(out, inputs):
            if x.shape[-1] != x.shape[-2]:
                raise ValueError(f"dihedral augmentation needs square images, got {tuple(x.shape[-2:])}")
            x_out[sel] = apply_dihedral(x[sel], DIHEDRAL[k])
        L = torch.from_numpy(dihedral_label_map(DIHEDRAL[k])).to(label.dtype)
        label[sel] = label[sel] @ L.T
    return out, label
