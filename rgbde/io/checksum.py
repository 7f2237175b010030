"""Checksums of payloads: CRC32C of byte ranges (shards), SHA-256 of named tensors (weights, checkpoints).

``tensors_sha256`` hashes, name by name in sorted order, each tensor's name,
dtype, shape and raw bytes (C order), so it does not depend on how a file lays
the tensors out, and a changed dtype or shape changes it as a flipped byte does.

Example:
    >>> import torch
    >>> tensors_sha256({"w": torch.zeros(2)}) == tensors_sha256({"w": torch.zeros(2)})
    True
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping

import crc32c as _crc32c


def crc32c(data) -> int:
    """The CRC32C (Castagnoli) of a bytes-like object (``bytes``, ``memoryview``, ``mmap`` slice)."""
    return int(_crc32c.crc32c(data))


def tensor_bytes(t) -> memoryview:
    """The raw bytes of a torch tensor in C order (any dtype, bfloat16 and bool included)."""
    import torch

    flat = t.detach().cpu().contiguous().reshape(-1)
    return memoryview(flat.view(torch.uint8).numpy()) if flat.numel() else memoryview(b"")


def tensors_sha256(tensors: Mapping[str, object], extra: bytes = b"") -> str:
    """Hex SHA-256 of ``{name: torch tensor}`` (names, dtypes, shapes, bytes), followed by ``extra``."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name]
        data = tensor_bytes(t)
        h.update(json.dumps([name, str(t.dtype), list(t.shape), data.nbytes]).encode("utf-8"))
        h.update(data)
    h.update(extra)
    return h.hexdigest()
