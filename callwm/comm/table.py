"""A map of int64 keys to int64 values held in sorted arrays, read and written in bulk."""

from __future__ import annotations

import numpy as np


class KeyTable:
    def __init__(self) -> None:
        self.keys = np.zeros(0, np.int64)  # (K,) sorted, unique
        self.values = np.zeros(0, np.int64)  # (K,)

    def get(self, keys: np.ndarray, default: int) -> np.ndarray:
        """(P,) values of ``keys`` (P,), ``default`` where absent."""
        keys = np.asarray(keys, np.int64)
        pos = np.searchsorted(self.keys, keys)
        found = pos < len(self.keys)
        found[found] = self.keys[pos[found]] == keys[found]
        out = np.full(len(keys), default, np.int64)
        out[found] = self.values[pos[found]]
        return out

    def set(self, keys: np.ndarray, values: np.ndarray) -> None:
        """Write ``values`` (P,) at unique ``keys`` (P,), replacing what was there."""
        both = np.concatenate([np.asarray(keys, np.int64), self.keys])
        vals = np.concatenate([np.asarray(values, np.int64), self.values])
        self.keys, first = np.unique(both, return_index=True)  # a new value comes first
        self.values = vals[first]


def link_keys(receivers: np.ndarray, senders: np.ndarray) -> np.ndarray:
    """(P,) int64 keys of (receiver, sender) pairs: receiver << 32 | sender."""
    return np.asarray(receivers, np.int64) << 32 | np.asarray(senders, np.int64)
