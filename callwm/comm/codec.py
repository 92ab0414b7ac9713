"""The binary wire format of a message, batched with numpy, tagged by ``callwm.comm.auth``.

Layout (big-endian, one message):

    header     1 B   request bit (bit 7, 0 here) | version (bits 6-2) | kind (low 2 bits):
                     the h precision code of a keyframe (0 float32, 1 float16, 2 int8), or 3
                     for a delta
    sender     4 B   uint32 vehicle id
    seq        4 B   uint32 sequence number
    timestamp  4 B   uint32 ms of the run clock (it goes on across episodes)
    pose      12 B   float32 x, y, yaw
    z               G indices of ceil(log2(classes)) bits, packed (32 x 5 bits = 20 B)
    h               keyframe: D x float16 | D x float32 | float32 scale + D x int8
                    (a format without latents, G = D = 0, has neither z nor h)
    action     1 B   delta: the action that led to this state (its h is the receiver's to
                     roll forward, ``callwm.comm.keyframes``)
    history         delta with ``comm.delta_history`` K > 1: 1 B count c <= K - 1, then K - 1
                    slots of z (as above) + 1 B action: the steps before this one since the
                    chain's last restart (periodic and join keyframes' steps included), newest
                    first, each with the action that led to it; the first c are filled, the
                    rest zero (so every delta is the same size)
    waypoints       1 B count n, then n x 14 bits packed (7 bits per axis)
    tag             the sender's signature (64 B: Ed25519, or ECDSA P-256 r and s), or
                    HMAC-SHA256 truncated to ``comm.tag_bytes``; absent with ``comm.auth: none``

The waypoint count makes the length variable; a receiver knows every other size from the
header, the shared world model and ``comm.delta_history``, so a message of any other length
is malformed.

A resync request (``comm.resync``, ``Requests``), one receiver asking one sender for a
keyframe, has a layout of its own:

    header     1 B   0x84: the request bit (0x80) | version 1 << 2, kind bits 0
    requester  4 B   uint32 vehicle id of the receiver that asks (it signs the request)
    target     4 B   uint32 vehicle id of the sender asked
    seq        4 B   uint32 the requester's request counter, +1 per step it asks
    timestamp  4 B   uint32 ms of the run clock
    tag              as above, the requester's
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from callwm.comm.auth import Keyring
from callwm.comm.bits import pack_uint, packed_bytes, unpack_uint
from callwm.comm.message import (
    WAYPOINT_GRID,
    LatentFormat,
    Messages,
    Requests,
    within_bound,
)

VERSION = 1
H_CODES = {"float32": 0, "float16": 1, "int8": 2}
DELTA_CODE = 3  # the header's kind bits of a delta
REQUEST_BYTE = 0x80 | VERSION << 2  # the header byte of a resync request
REQUEST_SIZES = {"header": 1, "requester": 4, "target": 4, "seq": 4, "timestamp": 4}
WAYPOINT_BITS = 14  # 7 bits per axis of the 128x128 grid
_AXIS_BITS = WAYPOINT_BITS // 2
assert 1 << _AXIS_BITS == WAYPOINT_GRID


def _h_bytes(fmt: LatentFormat) -> int:
    if not fmt.deter:  # a format without latents
        return 0
    return {"float32": 4 * fmt.deter, "float16": 2 * fmt.deter, "int8": 4 + fmt.deter}[fmt.h_dtype]


def _be(values: np.ndarray, dtype: str) -> np.ndarray:
    """(M, k) values -> (M, k * itemsize) uint8 in big-endian ``dtype``."""
    a = np.ascontiguousarray(np.asarray(values).astype(dtype))
    return a.view(np.uint8).reshape(a.shape[0], a.shape[1] * a.itemsize)


def _from_be(data: np.ndarray, dtype: str) -> np.ndarray:
    """(M, k * itemsize) uint8 -> (M, k) native values."""
    return np.ascontiguousarray(data).view(dtype).astype(np.dtype(dtype).newbyteorder("="))


# the fields every message starts with, latent or raw BEV: bytes on the air
HEADER_BYTES = {"header": 1, "sender": 4, "seq": 4, "timestamp": 4, "pose": 12}


class Codec:
    """Encodes and decodes batches of ``Messages`` for one latent format."""

    def __init__(
        self, fmt: LatentFormat, keyring: Keyring | None = None, delta_history: int = 1
    ) -> None:
        """``delta_history``: K, the steps a delta carries (``comm.delta_history``)."""
        self.fmt = fmt
        self.keyring = keyring
        self.tag_bytes = 0 if keyring is None else keyring.tag_bytes
        z = {**HEADER_BYTES, "z": packed_bytes(fmt.groups, fmt.z_bits)}
        self.sizes = {**z, "h": _h_bytes(fmt)}  # a keyframe's fields before the waypoints
        self.delta_sizes = {**z, "action": 1}  # a delta's
        self.slots = delta_history - 1  # earlier steps a delta repeats
        if self.slots:
            self.delta_sizes["history"] = 1 + self.slots * (z["z"] + 1)
        self.header_byte = (VERSION << 2) | H_CODES[fmt.h_dtype]
        self.delta_byte = (VERSION << 2) | DELTA_CODE
        # header byte -> (fields, bytes before the waypoint count)
        self._kinds = {
            b: (sizes, sum(sizes.values()))
            for b, sizes in ((self.header_byte, self.sizes), (self.delta_byte, self.delta_sizes))
        }
        # waypoint payload bytes -> waypoint count (ceil(1.75 n) is strictly increasing)
        self._count_of = {packed_bytes(n, WAYPOINT_BITS): n for n in range(fmt.max_waypoints + 1)}

    def length(self, n_waypoints: int, keyframe: bool = True) -> int:
        fixed = self._kinds[self.header_byte if keyframe else self.delta_byte][1]
        return fixed + 1 + packed_bytes(n_waypoints, WAYPOINT_BITS) + self.tag_bytes

    def kind(self, data: bytes) -> str:
        """The kind of message the header says: "delta", "request" or "keyframe"."""
        kinds = {self.delta_byte: "delta", REQUEST_BYTE: "request"}
        return kinds.get(data[0] if data else -1, "keyframe")

    def _tagged(self, sender: int, body: bytes) -> bytes:
        """``body`` with ``sender``'s tag appended (as it is without ``comm.auth``)."""
        return body if self.keyring is None else body + self.keyring.tag(sender, body)

    # ------------------------------------------------------------ encode

    def _h_field(self, h: np.ndarray) -> np.ndarray:
        if not self.fmt.deter:
            return np.zeros((len(h), 0), np.uint8)
        if self.fmt.h_dtype == "float32":
            return _be(h, ">f4")
        if self.fmt.h_dtype == "float16":
            return _be(h, ">f2")
        peak = np.abs(h).max(axis=1, keepdims=True)  # (M, 1)
        # a non-finite h travels as a NaN scale, which every receiver rejects as "value"
        scale = np.where(peak > 0, peak / 127.0, 1.0)
        scale = np.where(np.isfinite(peak), scale, np.nan).astype(np.float32)
        with np.errstate(invalid="ignore"):
            q = np.where(np.isfinite(h / scale), np.rint(h / scale), 0).clip(-127, 127)
        return np.concatenate([_be(scale, ">f4"), _be(q, "i1")], axis=1)

    def _history_field(self, m: Messages) -> np.ndarray:
        """(M, history bytes): the count of filled slots, then the slots, zero-padded."""
        fmt, count, slots = self.fmt, len(m), self.slots
        if not slots:
            return np.zeros((count, 0), np.uint8)
        action = np.full((count, slots), -1, np.int64)
        z = np.zeros((count, slots, fmt.groups), np.int64)
        w = min(slots, m.past_action.shape[1])  # a message may hold fewer slots
        action[:, :w], z[:, :w] = m.past_action[:, :w], m.past_z[:, :w]
        filled = action >= 0
        z = np.where(filled[..., None], z, 0).reshape(count * slots, fmt.groups)
        entries = np.concatenate(
            [pack_uint(z, fmt.z_bits), np.where(filled, action, 0).reshape(-1, 1)], axis=1
        )
        size = self.delta_sizes["history"] - 1
        return np.concatenate(
            [filled.sum(axis=1, keepdims=True), entries.reshape(count, size)], axis=1
        ).astype(np.uint8)

    def encode(self, m: Messages) -> list[bytes]:
        """One ``bytes`` per message row."""
        fmt, count = self.fmt, len(m)
        if count and (m.sender.min() < 0 or m.sender.max() >= 1 << 32):
            raise ValueError("sender ids must fit in 32 bits")
        z = np.r_[m.z.ravel(), m.past_z.ravel()]  # a delta's history included
        if z.size and (z.min() < 0 or z.max() >= fmt.classes):
            raise ValueError(f"z indices must be in [0, {fmt.classes})")
        if count and m.n_waypoints.max() > fmt.max_waypoints:
            raise ValueError(f"at most {fmt.max_waypoints} waypoints per message")
        act = np.r_[m.action[~m.keyframe], m.past_action[m.past_action >= 0]]
        if act.size and (act.min() < 0 or act.max() >= fmt.actions):
            raise ValueError(f"a delta's actions must be in [0, {fmt.actions})")
        start = [
            _be(m.sender[:, None], ">u4"),
            _be(m.seq[:, None] % (1 << 32), ">u4"),
            _be(m.time_ms[:, None], ">u4"),
            _be(m.pose, ">f4"),
            pack_uint(m.z, fmt.z_bits),
        ]
        key = np.concatenate(
            [np.full((count, 1), self.header_byte, np.uint8), *start, self._h_field(m.h)], axis=1
        )  # (M, fixed) keyframe bodies
        body = np.concatenate(
            [
                np.full((count, 1), self.delta_byte, np.uint8),
                *start,
                _be(m.action[:, None], "u1"),
                self._history_field(m),
            ],
            axis=1,
        )  # (M, delta fixed) delta bodies
        slot = np.arange(fmt.max_waypoints)[None, :]
        cells = np.clip(m.waypoints, 0, WAYPOINT_GRID - 1)
        code = (cells[..., 0] << _AXIS_BITS) | cells[..., 1]  # (M, W) 14-bit values
        code = np.where(slot < m.n_waypoints[:, None], code, 0)  # zero padding bits
        wp = pack_uint(code, WAYPOINT_BITS)  # (M, ceil(14 W / 8))
        out = []
        for i in range(count):
            n = int(m.n_waypoints[i])
            head = key[i] if m.keyframe[i] else body[i]
            data = head.tobytes() + bytes([n]) + wp[i, : packed_bytes(n, WAYPOINT_BITS)].tobytes()
            out.append(self._tagged(int(m.sender[i]), data))
        return out

    def encode_requests(self, r: Requests) -> list[bytes]:
        """One ``bytes`` per resync request, signed by its requester."""
        ids = np.r_[r.sender, r.target]
        if len(ids) and (ids.min() < 0 or ids.max() >= 1 << 32):
            raise ValueError("vehicle ids must fit in 32 bits")
        body = np.concatenate(
            [
                np.full((len(r), 1), REQUEST_BYTE, np.uint8),
                _be(r.sender[:, None], ">u4"),
                _be(r.target[:, None], ">u4"),
                _be(r.seq[:, None] % (1 << 32), ">u4"),
                _be(r.time_ms[:, None], ">u4"),
            ],
            axis=1,
        )
        return [self._tagged(int(i), row.tobytes()) for i, row in zip(r.sender, body, strict=True)]

    # ------------------------------------------------------------ decode

    def split(self, data: bytes) -> dict[str, bytes]:
        """The fields of one encoded message, as bytes (for byte accounting)."""
        out, at, kind = {}, 0, self.kind(data)
        sizes = {"delta": self.delta_sizes, "keyframe": self.sizes, "request": REQUEST_SIZES}
        for name, size in sizes[kind].items():
            out[name], at = data[at : at + size], at + size
        end = len(data) - self.tag_bytes
        if kind != "request":
            out["waypoints"] = data[at:end]
        out["tag"] = data[end:]
        return out

    def decode(self, payloads: list[bytes]) -> tuple[Messages, np.ndarray, Counter]:
        """Decode and check payloads; malformed or unauthentic ones are dropped.

        Returns the decoded messages, the index into ``payloads`` of each, and the
        rejections counted by reason ("length", "format", "tag", "value").
        """
        rejected: Counter = Counter()
        groups: dict[tuple[int, int], list[int]] = {}
        for i, p in enumerate(payloads):
            groups.setdefault((p[0] if p else -1, len(p)), []).append(i)
        parts, index = [], []
        for (kind, length), idx in groups.items():
            if kind not in self._kinds:
                rejected["format"] += len(idx)
                continue
            fixed = self._kinds[kind][1]
            n = self._count_of.get(length - fixed - 1 - self.tag_bytes)
            if n is None:
                rejected["length"] += len(idx)
                continue
            idx = np.asarray(idx)
            raw = np.frombuffer(b"".join(payloads[i] for i in idx), np.uint8)
            raw = raw.reshape(len(idx), length)  # (M, L)
            ok = raw[:, fixed] == n
            rejected["length"] += int((~ok).sum())
            if self.keyring is not None:
                ok &= self._verify(raw, ok, rejected)
            m = self._parse(raw[ok], n, kind == self.header_byte)
            bad = self._impossible(m)
            rejected["value"] += int(bad.sum())
            parts.append(m.take(~bad))
            index.append(idx[ok][~bad])
        index_arr = np.concatenate(index) if index else np.zeros(0, np.int64)
        return Messages.concat(parts, self.fmt), index_arr, +rejected

    def decode_requests(self, payloads: list[bytes]) -> tuple[Requests, np.ndarray, Counter]:
        """Decode and check resync requests, as ``decode`` does messages: returns the
        authentic ones, the index into ``payloads`` of each, and the rejections by reason
        ("format", "length", "tag")."""
        rejected: Counter = Counter()
        length = sum(REQUEST_SIZES.values()) + self.tag_bytes
        kind = np.array([p[0] if p else -1 for p in payloads], np.int64)
        size = np.array([len(p) for p in payloads], np.int64)
        rejected["format"] = int((kind != REQUEST_BYTE).sum())
        rejected["length"] = int(((kind == REQUEST_BYTE) & (size != length)).sum())
        idx = np.flatnonzero((kind == REQUEST_BYTE) & (size == length))
        raw = np.frombuffer(b"".join(payloads[i] for i in idx), np.uint8).reshape(-1, length)
        if self.keyring is not None:
            ok = self._verify(raw, np.ones(len(idx), bool), rejected)
            raw, idx = raw[ok], idx[ok]

        def field(at: int) -> np.ndarray:  # the uint32 field at byte ``at``
            return _from_be(raw[:, at : at + 4], ">u4")[:, 0].astype(np.int64)

        requests = Requests(sender=field(1), seq=field(9), time_ms=field(13), target=field(5))
        return requests, idx, +rejected

    def _verify(self, raw: np.ndarray, ok: np.ndarray, rejected: Counter) -> np.ndarray:
        senders = _from_be(raw[:, 1:5], ">u4")[:, 0]
        end = raw.shape[1] - self.tag_bytes
        valid = np.zeros(raw.shape[0], bool)
        for i in np.flatnonzero(ok):
            row = raw[i]
            valid[i] = self.keyring.verify(
                int(senders[i]), row[:end].tobytes(), row[end:].tobytes()
            )
        rejected["tag"] += int((ok & ~valid).sum())
        return valid

    def _parse(self, raw: np.ndarray, n: int, keyframe: bool) -> Messages:
        fmt, at, cols = self.fmt, 0, {}
        for name, size in (self.sizes if keyframe else self.delta_sizes).items():
            cols[name], at = raw[:, at : at + size], at + size
        rows, slots = raw.shape[0], self.slots
        action = np.zeros(rows, np.int64)
        past_z = np.zeros((rows, slots, fmt.groups), np.int64)
        past_action = np.full((rows, slots), -1, np.int64)
        if not keyframe:  # h is the receiver's to roll forward
            h = np.zeros((rows, fmt.deter), np.float32)
            action = cols["action"][:, 0].astype(np.int64)
        elif not fmt.deter:
            h = np.zeros((rows, 0), np.float32)
        elif fmt.h_dtype == "int8":
            scale = _from_be(cols["h"][:, :4], ">f4")
            with np.errstate(invalid="ignore", over="ignore"):  # bad scales -> "value"
                h = _from_be(cols["h"][:, 4:], "i1").astype(np.float32) * scale
        else:
            h = _from_be(cols["h"], ">f4" if fmt.h_dtype == "float32" else ">f2")
        if not keyframe and slots:
            count, entries = cols["history"][:, :1], cols["history"][:, 1:]
            z_bytes = self.delta_sizes["z"]
            entries = entries.reshape(rows, slots, z_bytes + 1)
            filled = np.arange(slots) < count  # (M, slots)
            z = unpack_uint(
                entries[..., :-1].reshape(rows * slots, z_bytes), fmt.groups, fmt.z_bits
            )
            past_z = np.where(filled[..., None], z.reshape(past_z.shape), 0)
            past_action = np.where(filled, entries[..., -1].astype(np.int64), -1)
            past_action[count[:, 0] > slots] = fmt.actions  # a count beyond: refused as "value"
        code = unpack_uint(
            raw[:, at + 1 : at + 1 + packed_bytes(n, WAYPOINT_BITS)], n, WAYPOINT_BITS
        )
        wp = np.zeros((rows, fmt.max_waypoints, 2), np.int64)
        wp[:, :n, 0], wp[:, :n, 1] = code >> _AXIS_BITS, code & (WAYPOINT_GRID - 1)
        return Messages(
            sender=_from_be(cols["sender"], ">u4")[:, 0].astype(np.int64),
            seq=_from_be(cols["seq"], ">u4")[:, 0].astype(np.int64),
            time_ms=_from_be(cols["timestamp"], ">u4")[:, 0].astype(np.int64),
            pose=_from_be(cols["pose"], ">f4"),
            z=unpack_uint(cols["z"], fmt.groups, fmt.z_bits),
            h=h.astype(np.float32),
            waypoints=wp,
            n_waypoints=np.full(rows, n, np.int64),
            action=action,
            keyframe=np.full(rows, keyframe),
            past_z=past_z,
            past_action=past_action,
        )

    def _impossible(self, m: Messages) -> np.ndarray:
        """(M,) True where a value cannot come from an honest sender: a non-finite pose,
        an h beyond ``h_bound`` (NaN and infinities included), an index out of its table."""
        return (
            ~np.isfinite(m.pose).all(axis=1)
            | ~within_bound(m.h, self.fmt.h_bound)
            | (m.z >= self.fmt.classes).any(axis=1)
            | (m.action >= self.fmt.actions)
            | (m.past_z >= self.fmt.classes).any(axis=(1, 2))
            | (m.past_action >= self.fmt.actions).any(axis=1)
        )
