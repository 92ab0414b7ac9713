"""Bit packing of small unsigned integers, most significant bit first, rows at once."""

from __future__ import annotations

import numpy as np


def packed_bytes(n: int, bits: int) -> int:
    """Bytes that ``n`` values of ``bits`` bits occupy (the last byte zero-padded)."""
    return (n * bits + 7) // 8


def pack_uint(values: np.ndarray, bits: int) -> np.ndarray:
    """(M, n) unsigned ints, each < 2**bits -> (M, packed_bytes(n, bits)) uint8."""
    v = np.asarray(values, dtype=np.uint32)
    shifts = np.arange(bits - 1, -1, -1, dtype=np.uint32)
    b = ((v[..., None] >> shifts) & 1).astype(np.uint8)  # (M, n, bits)
    return np.packbits(b.reshape(v.shape[0], v.shape[1] * bits), axis=-1)


def unpack_uint(data: np.ndarray, n: int, bits: int) -> np.ndarray:
    """Inverse of ``pack_uint``: (M, packed_bytes(n, bits)) uint8 -> (M, n) int64."""
    b = np.unpackbits(data, axis=-1, count=n * bits).reshape(data.shape[0], n, bits)
    weights = (1 << np.arange(bits - 1, -1, -1)).astype(np.int64)
    return b.astype(np.int64) @ weights
