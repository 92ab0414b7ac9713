"""Mask encodings: a stack of BEV masks (C, H, W, uint8 0 or 255) as bytes and back, exactly.

Every encoding but ``raw`` carries one bit per mask pixel, in the raster's C-major order
(channel, row, column), and decodes to exactly the masks it was given:

    raw     C x H x W bytes, as the simulator holds them (any uint8 values)
    packed  the bits, 8 to a byte (``np.packbits``): ceil(C H W / 8) bytes
    rle     run lengths of the bits, alternating, starting with a run of zeros (0 where the
            first bit is set), each an unsigned LEB128 varint (7 bits a byte, the high bit
            set on every byte but a number's last)
    png     the channels stacked into one (C H, W) 1-bit PNG (``cv2.imencode``, bilevel,
            zlib level 9)
    png8    the packed bits as a (C H, ceil(W / 8)) 8-bit grey PNG (zlib level 9)
    deflate the packed bits through zlib (level 9, no PNG container)

``deflate`` is the default (``DEFAULT``), chosen by measurement on local BEVs of the
``quick`` world (``results/2026-12-21-bev-codec.json``, ``docs/communication.md``): it
is the smallest at both 32 x 32 and 128 x 128 (67 B mean for quick's eight channels,
against 130 B for ``png``, 282 B for ``rle`` and 1024 B ``packed``) and the fastest of
the compressing encodings at 32 x 32 (36 us to encode and decode). A mask is a road band,
a few lane lines, boxes and a path: long runs and repeated rows, which deflate's matches
take whole, where ``rle`` pays a varint per run and PNG its 57 B container and a filter
byte per row. At 128 x 128 ``rle`` is faster (0.23 against 0.42 ms) but eight times
larger; bytes on the air are what the channel is short of.

A decoder is given bytes that an honest sender may not have made: each returns None
(never raises) for bytes that do not decode to exactly C x H x W masks.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

DEFAULT = "deflate"
_VARINT_MAX = 5  # bytes of the longest varint read: 35 bits, beyond any raster's pixels
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 9]
_PNG_BILEVEL = [cv2.IMWRITE_PNG_BILEVEL, 1, *_PNG]
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"  # then IHDR: length, type, width, height (>u4)

Shape = tuple[int, int, int]


@dataclass(frozen=True)
class MaskEncoding:
    name: str
    code: int  # what the message header says (0-15)
    encode: Callable[[np.ndarray], bytes]  # (C, H, W) uint8 masks -> bytes
    decode: Callable[[bytes, Shape], np.ndarray | None]  # None: not C x H x W masks
    size: Callable[[Shape], int] | None = None  # the bytes of every message, where fixed


def _bits(masks: np.ndarray) -> np.ndarray:
    """(C, H, W) 0/255 masks -> their bits, flat; ValueError on any other value."""
    bits = masks.reshape(-1) != 0
    if masks.dtype != np.uint8 or np.count_nonzero(masks.reshape(-1)[bits] != 255):
        raise ValueError("masks must be uint8 0 or 255")
    return bits.view(np.uint8)


def _masks(bits: np.ndarray, shape: Shape) -> np.ndarray:
    return (bits.astype(np.uint8) * np.uint8(255)).reshape(shape)


def _raw_decode(data: bytes, shape: Shape) -> np.ndarray | None:
    if len(data) != int(np.prod(shape)):
        return None
    return np.frombuffer(data, np.uint8).reshape(shape).copy()


def _packed_decode(data: bytes, shape: Shape) -> np.ndarray | None:
    n = int(np.prod(shape))
    if len(data) != (n + 7) // 8:
        return None
    return _masks(np.unpackbits(np.frombuffer(data, np.uint8), count=n), shape)


def varint_encode(values: np.ndarray) -> bytes:
    """Non-negative integers (< 2^35) as unsigned LEB128 varints, vectorised."""
    v = np.asarray(values, np.int64)
    width = 1 + sum((v >= 1 << (7 * k)).astype(np.int64) for k in range(1, _VARINT_MAX))
    start = np.cumsum(width) - width
    out = np.zeros(int(width.sum()), np.uint8)
    for k in range(int(width.max(initial=0))):
        has = width > k
        more = np.where(width[has] > k + 1, 0x80, 0)
        out[start[has] + k] = ((v[has] >> (7 * k)) & 0x7F) | more
    return out.tobytes()


def varint_decode(data: bytes) -> np.ndarray | None:
    """The integers of ``varint_encode``'s bytes; None where the bytes are not varints."""
    b = np.frombuffer(data, np.uint8)
    last = b < 0x80  # the last byte of each number
    if len(b) == 0 or not last[-1]:
        return None
    ends = np.flatnonzero(last)
    start = np.r_[0, ends[:-1] + 1]
    width = ends - start + 1
    if width.max() > _VARINT_MAX:
        return None
    k = np.arange(len(b)) - np.repeat(start, width)  # each byte's place in its number
    return np.add.reduceat((b & 0x7F).astype(np.int64) << (7 * k), start)


def _rle_encode(masks: np.ndarray) -> bytes:
    bits = _bits(masks)
    edges = np.flatnonzero(bits[1:] != bits[:-1]) + 1
    runs = np.diff(np.r_[0, edges, bits.size])
    if bits.size and bits[0]:
        runs = np.r_[0, runs]  # the first run is of zeros
    return varint_encode(runs)


def _rle_decode(data: bytes, shape: Shape) -> np.ndarray | None:
    runs = varint_decode(data)
    if runs is None or runs.sum() != int(np.prod(shape)):
        return None
    bits = np.repeat(np.arange(len(runs), dtype=np.int64) & 1, runs)
    return _masks(bits, shape)


def _png_encode(masks: np.ndarray) -> bytes:
    c, h, w = masks.shape
    _bits(masks)  # the values check
    ok, buf = cv2.imencode(".png", masks.reshape(c * h, w), _PNG_BILEVEL)
    assert ok
    return buf.tobytes()


def _png_image(data: bytes, rows: int, cols: int) -> np.ndarray | None:
    """The (rows, cols) grey image a PNG holds; None for anything else (its header's size
    is checked before anything is decompressed)."""
    if data[:8] != _PNG_SIGNATURE or data[16:24] != np.array([cols, rows], ">u4").tobytes():
        return None
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint8 or img.shape != (rows, cols):
        return None
    return img


def _png_decode(data: bytes, shape: Shape) -> np.ndarray | None:
    c, h, w = shape
    img = _png_image(data, c * h, w)
    if img is None or np.count_nonzero(img[img != 0] != 255):
        return None
    return img.reshape(shape).copy()


def _png8_encode(masks: np.ndarray) -> bytes:
    c, h, w = masks.shape
    rows = np.packbits(_bits(masks).reshape(c * h, w), axis=1)
    ok, buf = cv2.imencode(".png", rows, _PNG)
    assert ok
    return buf.tobytes()


def _png8_decode(data: bytes, shape: Shape) -> np.ndarray | None:
    c, h, w = shape
    img = _png_image(data, c * h, (w + 7) // 8)
    if img is None:
        return None
    return _masks(np.unpackbits(img, axis=1, count=w), shape)


def _deflate_decode(data: bytes, shape: Shape) -> np.ndarray | None:
    n = (int(np.prod(shape)) + 7) // 8
    try:
        z = zlib.decompressobj()
        packed = z.decompress(data, n + 1)  # at most one byte beyond: no bomb
    except zlib.error:
        return None
    if not z.eof or z.unused_data or z.unconsumed_tail:
        return None
    return _packed_decode(packed, shape)


ENCODINGS: dict[str, MaskEncoding] = {
    e.name: e
    for e in (
        MaskEncoding(
            "raw",
            0,
            lambda m: np.ascontiguousarray(m, np.uint8).tobytes(),
            _raw_decode,
            lambda s: int(np.prod(s)),
        ),
        MaskEncoding(
            "packed",
            1,
            lambda m: np.packbits(_bits(m)).tobytes(),
            _packed_decode,
            lambda s: (int(np.prod(s)) + 7) // 8,
        ),
        MaskEncoding("rle", 2, _rle_encode, _rle_decode),
        MaskEncoding("png", 3, _png_encode, _png_decode),
        MaskEncoding("png8", 4, _png8_encode, _png8_decode),
        MaskEncoding(
            "deflate",
            5,
            lambda m: zlib.compress(np.packbits(_bits(m)).tobytes(), 9),
            _deflate_decode,
        ),
    )
}
BY_CODE: dict[int, MaskEncoding] = {e.code: e for e in ENCODINGS.values()}
