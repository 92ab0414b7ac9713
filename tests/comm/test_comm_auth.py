import hashlib
import hmac

import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric import ec, ed25519

from callwm.comm import auth
from callwm.comm.auth import Certificate, Keyring
from callwm.comm.codec import Codec
from callwm.comm.message import LatentFormat, Message, Messages

FMT = LatentFormat(deter=64, max_waypoints=10)
SIGNING = ["hmac", "ed25519", "ecdsa-p256"]


def message(sender, seq=1):
    """A batch of one message of ``sender``."""
    m = Message(
        sender,
        seq,
        100,
        np.array([3.0, -1.0, 0.2], np.float32),
        np.arange(32) % 32,
        np.linspace(-1, 1, 64).astype(np.float32),
        np.array([[3, 4], [5, 6]]),
    )
    return Messages.of([m], FMT)


def signed_by(codec, signer, m):
    """``m`` (claiming its own sender) signed with ``signer``'s credential."""
    body = codec.encode(m)[0][: -codec.tag_bytes]
    return body + codec.keyring.tag(signer, body)


@pytest.mark.parametrize("scheme", SIGNING)
def test_a_vehicle_signing_as_another_is_rejected(scheme):
    codec = Codec(FMT, Keyring(scheme))
    codec.encode(message(7))  # vehicles 7 and 8 are both certified
    codec.encode(message(8))
    honest = signed_by(codec, 8, message(8))
    as_other = signed_by(codec, 7, message(8))  # vehicle 7 claims to be 8
    _, idx, rejected = codec.decode([honest, as_other])
    assert idx.tolist() == [0] and rejected == {"tag": 1}


def _seed_credentials(scheme: str, vehicle: int) -> list:
    """What someone who knows ``seed: 0`` from config.yaml could derive for a vehicle."""
    seeds = [b"callwm-run-0", hashlib.sha256(b"callwm-run-0").digest()]
    if scheme == "hmac":
        label = b"callwm-v2v" + vehicle.to_bytes(8, "big", signed=True)
        return [hmac.new(s, label, hashlib.sha256).digest() for s in seeds]
    if scheme == "ed25519":
        return [ed25519.Ed25519PrivateKey.from_private_bytes(seeds[1])]
    return [ec.derive_private_key(int.from_bytes(seeds[1], "big"), ec.SECP256R1())]


@pytest.mark.parametrize("scheme", SIGNING)
def test_keys_derived_from_the_seed_sign_nothing_that_is_accepted(scheme):
    ring = Keyring(scheme, 16)
    codec = Codec(FMT, ring)
    body = codec.encode(message(3))[0][: -codec.tag_bytes]  # vehicle 3 is certified
    forged = []
    for cred in _seed_credentials(scheme, 3):
        if scheme == "hmac":
            forged.append(body + hmac.new(cred, body, hashlib.sha256).digest()[:16])
        else:
            forged.append(body + ring.authority.suite.sign(cred, body))
    _, idx, rejected = codec.decode(forged)
    assert len(idx) == 0 and rejected == {"tag": len(forged)}
    # two keyrings built alike (same seed everywhere) share no key
    other = Codec(FMT, Keyring(scheme, 16))
    assert not len(codec.decode(other.encode(message(3)))[0])


@pytest.mark.parametrize("scheme", ["ed25519", "ecdsa-p256"])
def test_a_swapped_certificate_is_refused(scheme):
    ring = Keyring(scheme)
    codec = Codec(FMT, ring)
    codec.encode(message(4))
    cert = ring.authority.certificates[4]
    # an attacker puts its own public key on the list under vehicle 4's name
    attacker = ring.authority.suite.generate()
    public = ring.authority.suite.public_bytes(attacker)
    ring.authority.certificates[4] = Certificate(4, public, cert.signature)
    body = codec.encode(message(4))[0][: -codec.tag_bytes]
    forged = body + ring.authority.suite.sign(attacker, body)
    assert not len(codec.decode([forged])[0])
    assert ring.cached == 0


@pytest.mark.parametrize("scheme", SIGNING)
def test_every_single_bit_flip_of_a_signed_message_is_rejected(scheme):
    codec = Codec(FMT, Keyring(scheme))
    (data,) = codec.encode(message(9))
    flips = []
    for bit in range(8 * len(data)):
        b = bytearray(data)
        b[bit // 8] ^= 1 << (bit % 8)
        flips.append(bytes(b))
    _, idx, rejected = codec.decode([data, *flips])
    assert idx.tolist() == [0]
    assert sum(rejected.values()) == len(flips)


@pytest.mark.parametrize("scheme", SIGNING)
def test_the_key_cache_grows_only_for_certified_senders_and_is_bounded(scheme, monkeypatch):
    monkeypatch.setattr(auth, "KEY_CACHE", 8)
    ring = Keyring(scheme)
    codec = Codec(FMT, ring)
    body = codec.encode(message(1))[0][: -codec.tag_bytes]
    # claimed senders nobody certified: refused, nothing cached
    for sender in range(1000, 3000):
        assert not ring.verify(sender, body, bytes(codec.tag_bytes))
    assert ring.cached == 0
    honest = codec.encode(Messages.concat([message(v) for v in range(20)], FMT))
    _, idx, _ = codec.decode(honest)
    assert len(idx) == 20 and ring.cached == 8  # least recently used keys make room


FUZZ = 3000  # random payloads per scheme, each of a valid length behind a valid header


@pytest.mark.parametrize("scheme", SIGNING)
def test_random_payloads_of_valid_shape_never_pass(scheme):
    codec = Codec(FMT, Keyring(scheme))
    (good,) = codec.encode(message(5))  # vehicle 5 is certified
    rng = np.random.default_rng(19)
    junk = rng.integers(0, 256, (FUZZ, len(good)), dtype=np.uint8)
    junk[:, 0] = good[0]  # the header byte of this format
    count = sum(codec.sizes.values())  # a keyframe's fields before the waypoint count
    junk[:, count] = good[count]  # the waypoint count that fits the length
    junk[: FUZZ // 2, 1:5] = np.frombuffer(good[1:5], np.uint8)  # half claim vehicle 5
    _, idx, rejected = codec.decode([bytes(row) for row in junk])
    assert len(idx) == 0 and rejected == {"tag": FUZZ}
