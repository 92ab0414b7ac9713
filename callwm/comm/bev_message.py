"""BEV messages: a vehicle's BEV masks on the wire, with the header of every message.

The ``full`` setting's message (``BevCodec``), which the ``full`` and ``oracle`` settings
meter: header (1 B: version << 1 | packed), sender (4 B), seq (4 B), timestamp (4 B),
pose (12 B float32), the BEV as C x H x W uint8 masks (raw, as the simulator holds it) or
packed to one bit per mask pixel, then the same tag as latent messages (``comm.auth``),
when a keyring signs.

A sender's local BEV (``LocalBevCodec``: its own sensor's view, with occlusion), the
message of agents whose world models differ (the paper's Appendix F): header (1 B:
``0x40 | encoding code``), sender, seq, timestamp and pose as above, the masks of the
channels it sends in one of ``callwm.comm.mask_codec``'s encodings (``deflate`` by
default: the smallest on real BEVs, see there), then the sender's tag over every byte
before it. Its length varies with the encoding and the scene; the payload is what lies
between the pose and the tag. A receiver decodes every encoding it knows, whichever the
sender chose, and refuses a message as latent messages are refused (counted by reason):
``format`` (a header of no known encoding), ``length`` (shorter than header and tag, or
not the size of a fixed-size encoding), ``tag`` (it does not verify with the claimed
sender's key), ``value`` (a non-finite pose, or a payload that is not exactly the masks).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS
from callwm.comm.auth import Keyring
from callwm.comm.codec import HEADER_BYTES
from callwm.comm.mask_codec import BY_CODE, DEFAULT, ENCODINGS

VERSION = 1
LOCAL_KIND = 0x40  # the high nibble of a local BEV message's header; the low: its encoding
_FIXED = sum(HEADER_BYTES.values())  # header, sender, seq, timestamp and pose: 25 B


def _heads(header: np.ndarray, sender, seq, time_ms, pose) -> np.ndarray:
    """(M, 25) uint8: the header byte, sender, seq, timestamp (uint32) and pose (float32)."""
    m = len(sender)
    ids = np.column_stack([sender, np.asarray(seq) % (1 << 32), time_ms]).astype(">u4")
    return np.concatenate(
        [
            np.asarray(header, np.uint8).reshape(m, 1),
            ids.view(np.uint8).reshape(m, 12),
            np.asarray(pose).astype(">f4").view(np.uint8).reshape(m, 12),
        ],
        axis=1,
    )


class _BevWire:
    """What both BEV messages share: the head, the tag and the byte accounting."""

    keyring: Keyring | None
    tag_bytes: int

    def _header(self) -> int:
        raise NotImplementedError

    def _payloads(self, bev: np.ndarray) -> list[bytes]:
        """The masks field of each message: bev (M, C, H, W) -> M bytes."""
        raise NotImplementedError

    def encode(
        self,
        sender: np.ndarray,
        seq: np.ndarray,
        time_ms: np.ndarray,
        pose: np.ndarray,
        bev: np.ndarray,
    ) -> list[bytes]:
        """sender, seq, time_ms (M,), pose (M, 3), bev (M, C, H, W) uint8 masks -> one
        ``bytes`` per sender, tagged where a keyring signs."""
        sender = np.asarray(sender)
        if len(sender) and (sender.min() < 0 or sender.max() >= 1 << 32):
            raise ValueError("sender ids must fit in 32 bits")
        heads = _heads(np.full(len(sender), self._header()), sender, seq, time_ms, pose)
        out = []
        for i, payload in enumerate(self._payloads(bev)):
            data = heads[i].tobytes() + payload
            if self.keyring is not None:
                data += self.keyring.tag(int(sender[i]), data)
            out.append(data)
        return out

    def split(self, data: bytes) -> dict[str, bytes]:
        """The fields of one encoded message, as bytes (for byte accounting)."""
        out, at = {}, 0
        for name, size in HEADER_BYTES.items():
            out[name], at = data[at : at + size], at + size
        end = len(data) - self.tag_bytes
        out["bev"], out["tag"] = data[at:end], data[end:]
        return out


class BevCodec(_BevWire):
    def __init__(self, shape: tuple[int, int, int], keyring: Keyring | None, packed: bool = False):
        self.keyring = keyring
        self.packed = packed
        raster = int(np.prod(shape))
        self.sizes = {**HEADER_BYTES, "bev": (raster + 7) // 8 if packed else raster}
        self.tag_bytes = 0 if keyring is None else keyring.tag_bytes

    def _header(self) -> int:
        return (VERSION << 1) | int(self.packed)

    def _payloads(self, bev: np.ndarray) -> list[bytes]:
        flat = bev.reshape(len(bev), -1)
        raster = np.packbits(flat > 0, axis=1) if self.packed else flat.astype(np.uint8)
        return [row.tobytes() for row in raster]


@dataclass
class BevMessages:
    """Decoded local BEV messages: sender, seq, time_ms (M,), pose (M, 3) float32, and
    masks (M, C, H, W) uint8 in the BEV's channel layout (``CHANNELS``; a channel the
    codec does not send is zero)."""

    sender: np.ndarray
    seq: np.ndarray
    time_ms: np.ndarray
    pose: np.ndarray
    masks: np.ndarray

    def __len__(self) -> int:
        return len(self.sender)


class LocalBevCodec(_BevWire):
    """Encodes and decodes a sender's local BEV masks, in one of ``ENCODINGS``."""

    def __init__(
        self,
        size: int,
        keyring: Keyring | None,
        encoding: str = DEFAULT,
        channels: tuple[str, ...] = CHANNELS,
    ) -> None:
        """``size``: the BEV's pixels per side; ``channels``: the ones it sends, of ``CHANNELS``."""
        if encoding not in ENCODINGS:
            raise ValueError(f"unknown mask encoding {encoding!r}: one of {sorted(ENCODINGS)}")
        self.encoding = ENCODINGS[encoding]
        self.keyring = keyring
        self.tag_bytes = 0 if keyring is None else keyring.tag_bytes
        self.size = size
        self.channels = tuple(channels)
        self.index = np.array([CHANNEL_INDEX[c] for c in self.channels], np.int64)
        self.shape = (len(self.channels), size, size)  # what a message carries

    def _header(self) -> int:
        return LOCAL_KIND | self.encoding.code

    def _payloads(self, bev: np.ndarray) -> list[bytes]:
        """bev (M, len(CHANNELS), S, S) uint8 masks, 0 or 255 but in ``raw``."""
        return [self.encoding.encode(masks) for masks in bev[:, self.index]]

    def decode(self, payloads: list[bytes]) -> tuple[BevMessages, np.ndarray, Counter]:
        """Decode and check payloads; malformed or unauthentic ones are dropped.

        Returns the decoded messages, the index into ``payloads`` of each, and the
        rejections counted by reason ("format", "length", "tag", "value").
        """
        rejected: Counter = Counter()
        keep, heads, masks = [], [], []
        for i, p in enumerate(payloads):
            enc = BY_CODE.get(p[0] & 0x0F) if p and p[0] & 0xF0 == LOCAL_KIND else None
            if enc is None:
                rejected["format"] += 1
                continue
            end = len(p) - self.tag_bytes
            fixed = None if enc.size is None else _FIXED + enc.size(self.shape)
            if end < _FIXED or fixed not in (None, end):
                rejected["length"] += 1
                continue
            sender = int.from_bytes(p[1:5], "big")
            if self.keyring is not None and not self.keyring.verify(sender, p[:end], p[end:]):
                rejected["tag"] += 1
                continue
            pose = np.frombuffer(p, ">f4", 3, 13)
            sent = enc.decode(p[_FIXED:end], self.shape) if np.isfinite(pose).all() else None
            if sent is None:
                rejected["value"] += 1
                continue
            keep.append(i)
            heads.append(np.frombuffer(p, ">u4", 3, 1))
            masks.append(sent)
        ids = np.array(heads, np.int64).reshape(-1, 3)
        full = np.zeros((len(keep), len(CHANNELS), self.size, self.size), np.uint8)
        if keep:
            full[:, self.index] = np.stack(masks)
        poses = [np.frombuffer(payloads[i], ">f4", 3, 13) for i in keep]
        out = BevMessages(
            sender=ids[:, 0],
            seq=ids[:, 1],
            time_ms=ids[:, 2],
            pose=np.array(poses, np.float32).reshape(-1, 3),
            masks=full,
        )
        return out, np.array(keep, np.int64), +rejected
