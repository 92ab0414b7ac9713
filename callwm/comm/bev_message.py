"""The ``full`` setting's message: a vehicle's raw BEV, metered like the latent messages.

Layout: header (1 B), sender (4 B), seq (4 B), timestamp (4 B), pose (12 B float32),
the BEV as C x H x W uint8 masks (raw, as the simulator holds it) or packed to one bit
per mask pixel, then the same tag as latent messages (``comm.auth``), when a keyring signs.
"""

from __future__ import annotations

import numpy as np

from callwm.comm.auth import Keyring
from callwm.comm.codec import HEADER_BYTES

VERSION = 1


class BevCodec:
    def __init__(self, shape: tuple[int, int, int], keyring: Keyring | None, packed: bool = False):
        self.keyring = keyring
        self.packed = packed
        raster = int(np.prod(shape))
        self.sizes = {**HEADER_BYTES, "bev": (raster + 7) // 8 if packed else raster}
        self.tag_bytes = 0 if keyring is None else keyring.tag_bytes

    def encode(
        self,
        sender: np.ndarray,
        seq: np.ndarray,
        time_ms: np.ndarray,
        pose: np.ndarray,
        bev: np.ndarray,
    ) -> list[bytes]:
        """sender, seq, time_ms (M,), pose (M, 3), bev (M, C, H, W) uint8 masks."""
        m = len(sender)
        flat = bev.reshape(m, -1)
        raster = np.packbits(flat > 0, axis=1) if self.packed else flat
        head = np.column_stack([sender, seq, time_ms]).astype(">u4").view(np.uint8).reshape(m, 12)
        body = np.concatenate(
            [
                np.full((m, 1), (VERSION << 1) | int(self.packed), np.uint8),
                head,
                pose.astype(">f4").view(np.uint8).reshape(m, 12),
                raster.astype(np.uint8),
            ],
            axis=1,
        )
        out = []
        for i in range(m):
            data = body[i].tobytes()
            if self.keyring is not None:
                data += self.keyring.tag(int(sender[i]), data)
            out.append(data)
        return out

    def split(self, data: bytes) -> dict[str, bytes]:
        out, at = {}, 0
        for name, size in self.sizes.items():
            out[name], at = data[at : at + size], at + size
        out["tag"] = data[at:]
        return out
