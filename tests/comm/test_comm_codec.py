import hashlib
import hmac
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from callwm.comm.auth import Keyring
from callwm.comm.bev_message import BevCodec
from callwm.comm.bits import pack_uint, unpack_uint
from callwm.comm.codec import Codec
from callwm.comm.message import LatentFormat, Message, Messages, Requests

FMT = LatentFormat(deter=64, max_waypoints=10)


@st.composite
def messages(draw, fmt=FMT):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(0, fmt.max_waypoints))
    return Message(
        sender=draw(st.integers(0, 2**32 - 1)),
        seq=draw(st.integers(0, 2**32 - 1)),
        time_ms=draw(st.integers(0, 2**32 - 1)),
        pose=rng.uniform(-1e4, 1e4, 3).astype(np.float32),
        z=rng.integers(0, fmt.classes, fmt.groups),
        h=rng.uniform(-1, 1, fmt.deter).astype(np.float32) * draw(st.floats(1e-3, 1)),
        waypoints=rng.integers(0, 128, (n, 2)),
    )


def assert_same(a: Messages, b: Messages, h_atol: float) -> None:
    for name in ("sender", "seq", "time_ms", "pose", "z", "waypoints", "n_waypoints"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert np.allclose(a.h, b.h, rtol=0, atol=h_atol)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 16), st.integers(1, 32))
def test_bit_packing_round_trip(bits, n):
    rng = np.random.default_rng(bits * 100 + n)
    v = rng.integers(0, 1 << bits, (3, n))
    packed = pack_uint(v, bits)
    assert packed.shape == (3, (n * bits + 7) // 8)
    assert np.array_equal(unpack_uint(packed, n, bits), v)


@settings(max_examples=40, deadline=None)
@given(
    messages(),
    st.sampled_from(["float16", "float32", "int8"]),
    st.sampled_from(["none", "hmac", "ed25519", "ecdsa-p256"]),
)
def test_round_trip_within_h_precision(m, h_dtype, auth):
    fmt = LatentFormat(deter=FMT.deter, h_dtype=h_dtype)
    codec = Codec(fmt, Keyring(auth) if auth != "none" else None)
    sent = Messages.of([m], fmt)
    back, _, _ = codec.decode(codec.encode(sent))
    peak = float(np.abs(m.h).max())
    tol = {"float32": 0.0, "float16": peak * 2**-10 + 1e-7, "int8": peak / 254 * 1.001}[h_dtype]
    assert len(back) == 1
    assert_same(sent, back, tol)


@settings(max_examples=30, deadline=None)
@given(messages())
def test_sizes_are_bit_exact(m):
    codec = Codec(FMT, Keyring("hmac", 12))
    (data,) = codec.encode(Messages.of([m], FMT))
    n = len(m.waypoints)
    fields = {k: len(v) for k, v in codec.split(data).items()}
    assert fields["z"] == 20  # 32 indices x 5 bits
    assert fields["h"] == 2 * FMT.deter
    assert fields["waypoints"] == 1 + (14 * n + 7) // 8
    assert fields["tag"] == 12
    assert len(data) == 1 + 4 + 4 + 4 + 12 + 20 + 2 * FMT.deter + 1 + (14 * n + 7) // 8 + 12
    assert sum(fields.values()) == len(data) == codec.length(n)


def test_paper_size_h_and_int8_scale():
    m = Message(
        1,
        0,
        0,
        np.zeros(3, np.float32),
        np.zeros(32, int),
        np.ones(2048, np.float32),
        np.zeros((0, 2), int),
    )
    for h_dtype, size in (("float32", 8192), ("int8", 2048 + 4)):
        codec = Codec(LatentFormat(h_dtype=h_dtype))
        (data,) = codec.encode(Messages.of([m], codec.fmt))
        assert len(codec.split(data)["h"]) == size


def test_hmac_tag_is_truncated_hmac_sha256_with_per_vehicle_key():
    ring = Keyring("hmac", 16)
    codec = Codec(FMT, ring)
    m = Message(
        42,
        1,
        100,
        np.zeros(3, np.float32),
        np.zeros(32, int),
        np.zeros(64, np.float32),
        np.zeros((0, 2), int),
    )
    (data,) = codec.encode(Messages.of([m], FMT))
    body, tag = data[:-16], data[-16:]
    key = ring.authority.key_of(42)
    assert tag == hmac.new(key, body, hashlib.sha256).digest()[:16]
    assert key != ring.authority.key_of(43)
    assert Keyring("hmac").authority.key_of(42) != key  # a random secret per keyring


@pytest.mark.parametrize("scheme", ["hmac", "ed25519", "ecdsa-p256"])
def test_wrong_length_and_tampering_are_rejected_and_counted(scheme):
    codec = Codec(FMT, Keyring(scheme))
    m = Message(
        5,
        9,
        100,
        np.ones(3, np.float32),
        np.arange(32) % 32,
        np.ones(64, np.float32),
        np.array([[3, 4]]),
    )
    (data,) = codec.encode(Messages.of([m], FMT))
    flipped = bytearray(data)
    flipped[40] ^= 1
    (other_key,) = Codec(FMT, Keyring(scheme)).encode(Messages.of([m], FMT))  # another run's
    count_lie = bytearray(data)
    count_lie[sum(codec.sizes.values())] = 0  # says no waypoints but carries one
    out, idx, rejected = codec.decode(
        [data, data[:-1], data + b"\0", bytes(flipped), other_key, bytes(count_lie)]
    )
    assert idx.tolist() == [0]
    assert rejected == {"length": 3, "tag": 2}


def test_impossible_values_are_rejected():
    codec = Codec(FMT, Keyring("ed25519"))
    base = dict(sender=5, seq=1, time_ms=0, z=np.zeros(32, int), waypoints=np.zeros((0, 2), int))
    nan_pose = Message(
        pose=np.array([np.nan, 0, 0], np.float32), h=np.zeros(64, np.float32), **base
    )
    inf_h = Message(pose=np.zeros(3, np.float32), h=np.full(64, np.inf, np.float32), **base)
    fine = Message(pose=np.zeros(3, np.float32), h=np.zeros(64, np.float32), **base)
    _, idx, rejected = codec.decode(codec.encode(Messages.of([nan_pose, inf_h, fine], FMT)))
    assert idx.tolist() == [2] and rejected == {"value": 2}
    # int8: a non-finite h travels with a NaN scale and is refused too, not read as zeros
    i8 = Codec(LatentFormat(deter=64, h_dtype="int8"), Keyring("ed25519"))
    one_nan = Message(pose=np.zeros(3, np.float32), h=np.r_[np.ones(63), np.nan], **base)
    _, idx, rejected = i8.decode(i8.encode(Messages.of([inf_h, one_nan, fine], i8.fmt)))
    assert idx.tolist() == [2] and rejected == {"value": 2}


def test_a_receiver_with_another_precision_rejects_the_format():
    m = Message(
        5,
        1,
        0,
        np.zeros(3, np.float32),
        np.zeros(32, int),
        np.zeros(64, np.float32),
        np.zeros((0, 2), int),
    )
    (data,) = Codec(FMT).encode(Messages.of([m], FMT))
    # same length, other h precision code in the header: refused, not misread
    fake = bytes([data[0] ^ 1]) + data[1:]
    _, idx, rejected = Codec(FMT).decode([fake])
    assert len(idx) == 0 and rejected == {"format": 1}


def test_encode_refuses_values_the_format_cannot_carry():
    codec = Codec(FMT)
    bad_z = Message(
        1,
        0,
        0,
        np.zeros(3, np.float32),
        np.full(32, 32),
        np.zeros(64, np.float32),
        np.zeros((0, 2), int),
    )
    with pytest.raises(ValueError, match="z indices"):
        codec.encode(Messages.of([bad_z], FMT))


def test_empty_batches_encode_and_decode():
    codec = Codec(FMT, Keyring("ed25519"))
    assert codec.encode(Messages.of([], FMT)) == []
    out, idx, rejected = codec.decode([])
    assert len(out) == 0 and len(idx) == 0 and not rejected


@pytest.mark.parametrize("packed", [False, True])
def test_full_setting_bev_message_round_trip_and_size(packed):
    rng = np.random.default_rng(3)
    bev = (rng.random((2, 7, 16, 16)) > 0.5).astype(np.uint8) * 255
    codec = BevCodec((7, 16, 16), Keyring("hmac", 16), packed=packed)
    out = codec.encode(np.array([1, 2]), np.array([0, 0]), np.array([0, 0]), np.zeros((2, 3)), bev)
    raster = 7 * 16 * 16 // 8 if packed else 7 * 16 * 16
    assert [len(p) for p in out] == [1 + 12 + 12 + raster + 16] * 2
    raster_bytes = np.frombuffer(codec.split(out[1])["bev"], np.uint8)
    masks = np.unpackbits(raster_bytes) * np.uint8(255) if packed else raster_bytes
    assert np.array_equal(masks.reshape(bev[1].shape), bev[1])
    assert len(codec.split(out[0])["bev"]) == raster


@settings(max_examples=80, deadline=None)
@given(st.binary(min_size=0, max_size=300), messages())
def test_arbitrary_bytes_never_crash_and_never_pass_authentication(junk, m):
    codec = Codec(FMT, Keyring("ed25519"))
    (good,) = codec.encode(Messages.of([m], FMT))
    # random bytes, and random bytes cut to a valid length with a valid header
    spliced = bytes([good[0]]) + (junk * (len(good) // max(len(junk), 1) + 1))[: len(good) - 1]
    out, idx, rejected = codec.decode([junk, spliced, good])
    assert idx.tolist() == [2]
    assert sum(rejected.values()) == 2


def _delta(history: int) -> Messages:
    """One delta of sender 7 at seq 9 whose history holds ``history - 1`` earlier steps."""
    rng = np.random.default_rng(1)
    z = rng.integers(0, 32, (1, 3, 32))
    return Messages(
        sender=np.array([7]),
        seq=np.array([9]),
        time_ms=np.array([900]),
        pose=np.array([[1.5, -2.0, 0.25]], np.float32),
        z=z[:, 0],
        h=np.zeros((1, FMT.deter), np.float32),
        waypoints=np.array([[[3, 4], [5, 6]] + [[0, 0]] * 8]),
        n_waypoints=np.array([2]),
        action=np.array([11]),
        keyframe=np.array([False]),
        past_z=z[:, 1:history],
        past_action=np.array([[4, 2][: history - 1]]),
    )


def test_an_empty_batch_joins_batches_with_history():
    """A step's decoded batches concatenate when one is empty (it has no history slots)."""
    codec = Codec(FMT, delta_history=3)
    empty, _, _ = codec.decode([])
    full, _, _ = codec.decode(codec.encode(_delta(3)))
    both = Messages.concat([empty, full, empty], FMT)
    assert len(both) == 1 and np.array_equal(both.past_z, full.past_z)


def test_a_delta_without_history_keeps_its_bytes():
    m = _delta(1)
    head = bytes([(1 << 2) | 3]) + struct.pack(">III3f", 7, 9, 900, 1.5, -2.0, 0.25)
    wp = pack_uint(np.array([[(3 << 7) | 4, (5 << 7) | 6]]), 14).tobytes()
    want = head + pack_uint(m.z, 5).tobytes() + bytes([11, 2]) + wp
    assert Codec(FMT).encode(m) == [want]
    assert Codec(FMT, delta_history=1).encode(m) == [want]


@pytest.mark.parametrize("history", [2, 3])
def test_a_delta_carries_its_history_in_fixed_slots(history):
    codec, plain = Codec(FMT, delta_history=3), Codec(FMT)
    m = _delta(history)
    (data,) = codec.encode(m)
    fields, today = codec.split(data), plain.split(plain.encode(m)[0])
    assert fields == {**today, "history": fields["history"]}  # the history comes on top
    slots = b"".join(
        pack_uint(m.past_z[:, j], 5).tobytes() + bytes([m.past_action[0, j]])
        for j in range(history - 1)
    )
    assert fields["history"] == bytes([history - 1]) + slots.ljust(2 * 21, b"\0")
    back, _, rejected = codec.decode([data])
    assert not rejected
    assert back.past_action.tolist() == [[4, 2][: history - 1] + [-1] * (3 - history)]
    assert np.array_equal(back.past_z[:, : history - 1], m.past_z)
    assert not back.past_z[:, history - 1 :].any()


def test_a_history_count_beyond_its_slots_is_refused():
    codec = Codec(FMT, delta_history=3)
    (data,) = codec.encode(_delta(3))
    at = len(data) - len(codec.split(data)["history"]) - 1 - 4  # 2 waypoints: 1 + 4 B
    assert data[at] == 2
    _, idx, rejected = codec.decode([data[:at] + bytes([3]) + data[at + 1 :]])
    assert len(idx) == 0 and rejected == {"value": 1}


@pytest.mark.parametrize("auth,tag", [("ed25519", 64), ("hmac", 16), (None, 0)])
def test_a_resync_request_is_17_bytes_and_its_tag(auth, tag):
    ring = None if auth is None else Keyring(auth)
    codec = Codec(LatentFormat(), ring)
    asked = Requests(
        sender=np.array([7, 7, 9]),
        seq=np.array([3, 3, 0]),
        time_ms=np.array([1200, 1200, 1300]),
        target=np.array([11, 12, 11]),
    )
    payloads = codec.encode_requests(asked)
    assert [len(p) for p in payloads] == [17 + tag] * 3
    assert payloads[0][:17] == bytes([0x84]) + struct.pack(">IIII", 7, 11, 3, 1200)
    assert codec.kind(payloads[0]) == "request"
    fields = {k: len(v) for k, v in codec.split(payloads[0]).items()}
    assert fields == {
        "header": 1,
        "requester": 4,
        "target": 4,
        "seq": 4,
        "timestamp": 4,
        "tag": tag,
    }
    got, idx, rejected = codec.decode_requests(payloads)
    assert idx.tolist() == [0, 1, 2] and not rejected
    for name in ("sender", "seq", "time_ms", "target"):
        assert getattr(got, name).tolist() == getattr(asked, name).tolist()
    # a request is no state message, and a state message no request
    assert codec.decode(payloads)[2] == {"format": 3}
    (state,) = codec.encode(
        Messages.of(
            [Message(7, 0, 0, np.zeros(3), np.zeros(32, int), np.zeros(2048), np.zeros((0, 2)))],
            codec.fmt,
        )
    )
    assert codec.decode_requests([state, payloads[0][:-1] if tag else payloads[0] + b"x"])[2] == {
        "format": 1,
        "length": 1,
    }
    if ring is not None:  # signed with another run's keys, or altered: refused
        forged = Codec(LatentFormat(), Keyring(auth)).encode_requests(asked)[:1]
        altered = [payloads[0][:5] + bytes([12]) + payloads[0][6:]]  # another target
        assert codec.decode_requests(forged + altered)[2] == {"tag": 2}
