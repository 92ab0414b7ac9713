import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.bev.raster import Rasteriser
from callwm.bev.road import RoadCanvas
from callwm.bev.visibility import Sensor, visible
from callwm.comm.auth import Keyring
from callwm.comm.bev_fusion import FUSED_CHANNELS
from callwm.comm.bev_message import LocalBevCodec
from callwm.comm.codec import HEADER_BYTES
from callwm.comm.mask_codec import DEFAULT, ENCODINGS, varint_decode, varint_encode

FRAME = BevFrame(size=32, meters=16.0, ego_offset=6.0)  # quick's
SHAPE = (len(CHANNELS), FRAME.size, FRAME.size)


@pytest.fixture
def local_bevs(road, state_factory):
    """(6, C, 32, 32) local BEVs of six vehicles on a three-lane road, as senders render them."""
    pos = [[20, 0], [28, 0], [24, 3.5], [16, -3.5], [34, 3.5], [22, 7]]
    state = dataclasses.replace(state_factory(pos, yaw=[0, 0.05, 0, -0.1, 0, 0.2]), road=road)
    rows = np.arange(len(pos))
    none = np.zeros((len(rows), state.n), bool)
    raster = Rasteriser(FRAME, RoadCanvas(road, FRAME.ppm))
    return raster.render(state, rows, visible(state, rows, Sensor()), none, none)


def masks_strategy(shape=(3, 8, 12)):
    """Random 0/255 masks: noise, boxes, all clear or all set."""
    n = int(np.prod(shape))
    return st.one_of(
        st.binary(min_size=(n + 7) // 8, max_size=(n + 7) // 8).map(
            lambda b: np.unpackbits(np.frombuffer(b, np.uint8), count=n).reshape(shape) * 255
        ),
        st.sampled_from([0, 255]).map(lambda v: np.full(shape, v, np.uint8)),
        st.tuples(*(st.integers(0, s) for s in shape[1:] * 2)).map(lambda r: _box(shape, *r)),
    ).map(lambda m: m.astype(np.uint8))


def _box(shape, r0, c0, r1, c1):
    out = np.zeros(shape, np.uint8)
    out[:, min(r0, r1) : max(r0, r1), min(c0, c1) : max(c0, c1)] = 255
    return out


@pytest.mark.parametrize("name", list(ENCODINGS))
@settings(max_examples=60, deadline=None)
@given(masks=masks_strategy())
def test_every_encoding_round_trips_random_masks_exactly(name, masks):
    enc = ENCODINGS[name]
    data = enc.encode(masks)
    assert np.array_equal(enc.decode(data, masks.shape), masks)
    if enc.size is not None:
        assert len(data) == enc.size(masks.shape)


@pytest.mark.parametrize("name", list(ENCODINGS))
def test_every_encoding_round_trips_real_bevs_exactly(name, local_bevs):
    enc = ENCODINGS[name]
    assert local_bevs[:, CHANNEL_INDEX["seen"]].any()  # the BEVs see vehicles
    for bev in local_bevs:
        assert np.array_equal(enc.decode(enc.encode(bev), bev.shape), bev)


@pytest.mark.parametrize("name", [n for n in ENCODINGS if n != "raw"])
def test_masks_other_than_0_or_255_are_refused_by_the_encoder(name):
    with pytest.raises(ValueError, match="0 or 255"):
        ENCODINGS[name].encode(np.full((1, 4, 4), 7, np.uint8))


@given(st.lists(st.integers(0, (1 << 35) - 1), max_size=40))
def test_varints_round_trip(values):
    back = varint_decode(varint_encode(np.array(values, np.int64)))
    assert (back is None and not values) or back.tolist() == values


@pytest.mark.parametrize("name", [n for n in ENCODINGS if n != "raw"])
@settings(max_examples=40, deadline=None)
@given(junk=st.binary(max_size=200))
def test_decoders_never_raise_on_junk(name, junk):
    out = ENCODINGS[name].decode(junk, (3, 8, 12))
    assert out is None or (out.shape == (3, 8, 12) and out.dtype == np.uint8)


def _message(codec, bev, sender=7):
    return codec.encode(
        np.array([sender]), np.array([3]), np.array([300]), np.array([[1.5, -2.0, 0.25]]), bev
    )[0]


@pytest.mark.parametrize("name", list(ENCODINGS))
def test_local_bev_message_round_trips_and_is_sized_from_its_bytes(name, local_bevs):
    codec = LocalBevCodec(FRAME.size, Keyring("hmac", 16), encoding=name)
    payloads = codec.encode(
        np.arange(6) + 10, np.arange(6), np.full(6, 500), np.zeros((6, 3)), local_bevs
    )
    out, idx, rejected = codec.decode(payloads)
    assert idx.tolist() == list(range(6)) and not rejected
    assert np.array_equal(out.masks, local_bevs)
    assert out.sender.tolist() == list(range(10, 16)) and out.seq.tolist() == list(range(6))
    assert out.time_ms.tolist() == [500] * 6 and np.array_equal(out.pose, np.zeros((6, 3)))
    for p, bev in zip(payloads, local_bevs, strict=True):
        fields = codec.split(p)
        assert len(fields["bev"]) == len(ENCODINGS[name].encode(bev))
        assert len(p) == sum(HEADER_BYTES.values()) + len(fields["bev"]) + 16
        assert sum(len(v) for v in fields.values()) == len(p)


def test_the_fused_channels_alone_travel_and_the_rest_decode_as_zero(local_bevs):
    codec = LocalBevCodec(FRAME.size, None, channels=FUSED_CHANNELS)
    full = LocalBevCodec(FRAME.size, None)
    one = _message(codec, local_bevs[:1])
    assert len(one) < len(_message(full, local_bevs[:1]))
    out, _, _ = codec.decode([one])
    sent = [CHANNEL_INDEX[c] for c in FUSED_CHANNELS]
    assert np.array_equal(out.masks[0, sent], local_bevs[0, sent])
    assert not np.delete(out.masks[0], sent, axis=0).any()


def test_a_receiver_decodes_whichever_encoding_the_sender_chose(local_bevs):
    receiver = LocalBevCodec(FRAME.size, None, encoding="raw")
    payloads = [_message(LocalBevCodec(FRAME.size, None, n), local_bevs[:1]) for n in ENCODINGS]
    out, idx, rejected = receiver.decode(payloads)
    assert len(idx) == len(ENCODINGS) and not rejected
    assert all(np.array_equal(m, local_bevs[0]) for m in out.masks)


@pytest.mark.parametrize("name", list(ENCODINGS))
@pytest.mark.parametrize("auth", ["ed25519", "hmac"])
def test_damaged_truncated_and_forged_messages_are_refused(name, auth, local_bevs):
    keyring = Keyring(auth) if auth != "hmac" else Keyring("hmac", 16)
    codec = LocalBevCodec(FRAME.size, keyring, encoding=name)
    good = _message(codec, local_bevs[:1])
    mid = len(good) // 2
    flipped = good[:mid] + bytes([good[mid] ^ 0x10]) + good[mid + 1 :]
    truncated = good[:-1]
    cut_payload = good[:30] + good[-keyring.tag_bytes :]
    wrong_tag = good[:-1] + bytes([good[-1] ^ 1])
    as_other = good[:1] + (8).to_bytes(4, "big") + good[5:]  # claims another sender
    foreign = bytes([0x4F]) + good[1:]
    out, idx, rejected = codec.decode(
        [flipped, truncated, cut_payload, wrong_tag, as_other, foreign, good, b""]
    )
    assert idx.tolist() == [6]
    assert sum(rejected.values()) == 7
    assert rejected["format"] == 2  # the unknown encoding, the empty message
    assert rejected["tag"] + rejected["length"] == 5


def test_without_signatures_a_damaged_payload_is_refused_as_a_value(local_bevs):
    codec = LocalBevCodec(FRAME.size, None, encoding=DEFAULT)
    good = _message(codec, local_bevs[:1])
    nan_pose = good[:13] + np.array([np.nan] * 3, ">f4").tobytes() + good[25:]
    _, idx, rejected = codec.decode([good[:-3], nan_pose, good[:26], good])
    assert idx.tolist() == [3] and rejected == {"value": 3}


def test_unknown_encodings_and_bad_masks_are_refused_when_encoding():
    with pytest.raises(ValueError, match="unknown mask encoding"):
        LocalBevCodec(32, None, encoding="jpeg")
    codec = LocalBevCodec(4, None)
    with pytest.raises(ValueError, match="0 or 255"):
        codec.encode(np.array([1]), [0], [0], np.zeros((1, 3)), np.full((1, *SHAPE[:1], 4, 4), 9))
