"""Message authentication: who can sign as which vehicle, and how a receiver checks it.

A ``RunAuthority`` stands in for a V2X public-key infrastructure. Its own secret is drawn
at random when a run (or a resumed part of one) starts, never from the seed, and it
issues each vehicle its credential as the vehicle enters the world. ``comm.auth`` picks
the scheme, and so the authority (``run_authority``):

- ``ed25519`` and ``ecdsa-p256`` (``SignatureAuthority``): each vehicle signs with its
  own private key. Its certificate (vehicle id, public key, the authority's signature
  over both) lets every receiver check a message with the claimed sender's public key,
  as IEEE 1609.2 does with ECDSA P-256. A receiver holds no private key but its own, so
  no vehicle can sign as another. The tag is the 64-byte signature (P-256 as fixed-size
  r and s). A P-256 signature is accepted in its low-s form only (s <= n / 2), so a body
  has one valid signature, not two.
- ``hmac`` (``HmacAuthority``): HMAC-SHA256 under a per-vehicle key derived from a
  random run secret, truncated to ``comm.tag_bytes`` (at least ``MIN_TAG_BYTES``: a
  guessed tag passes with probability 2^-64 or less). Cheap, but every receiver must
  hold the run secret to check any sender, so it keeps out outsiders only: an insider can
  sign as anyone.
- ``none``: no tag, and no authority.

Every authority keeps one interface: ``enrol`` issues a vehicle's credential and lists
the vehicle in ``certificates``, ``sign`` tags a body with a credential, ``key_of`` is
the key a receiver checks a listed vehicle's tags with (None where its certificate does
not hold), and ``verify`` checks a tag with that key.

The ``Keyring`` plays both sides of the simulated radio: ``tag`` signs as a vehicle with
that vehicle's own credential (enrolling it on its first message); ``verify`` checks
with what the certificate list says about the claimed sender (an id not listed is
refused before any check; a certificate counts only for the vehicle id it names),
caching checked keys in a bounded LRU that only grows for certified senders. Neither an
authority nor a keyring can be pickled: credentials stay in the process that drew them.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from collections import OrderedDict
from typing import Any, Literal, NamedTuple

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec, ed25519
from cryptography.hazmat.primitives.asymmetric.utils import (
    decode_dss_signature,
    encode_dss_signature,
)

from callwm.errors import UserError

Scheme = Literal["none", "hmac", "ed25519", "ecdsa-p256"]
SIGNATURE_BYTES = 64  # Ed25519, and P-256's r and s as 32 bytes each
KEY_CACHE = 4096  # receivers' checked keys kept (LRU)
MIN_TAG_BYTES = 8  # hmac: a 64-bit tag, a guess passes with probability 2^-64
P256_ORDER = 0xFFFFFFFF00000000FFFFFFFFFFFFFFFFBCE6FAADA7179E84F3B9CAC2FC632551
_RAW = serialization.Encoding.Raw, serialization.PublicFormat.Raw
_COMPRESSED = serialization.Encoding.X962, serialization.PublicFormat.CompressedPoint


class Ed25519:
    @staticmethod
    def generate() -> Any:
        return ed25519.Ed25519PrivateKey.generate()

    @staticmethod
    def public_bytes(private: Any) -> bytes:
        return private.public_key().public_bytes(*_RAW)

    @staticmethod
    def load_public(data: bytes) -> Any:
        return ed25519.Ed25519PublicKey.from_public_bytes(data)

    @staticmethod
    def sign(private: Any, data: bytes) -> bytes:
        return private.sign(data)

    @staticmethod
    def verify(public: Any, signature: bytes, data: bytes) -> bool:
        try:
            public.verify(signature, data)
        except InvalidSignature:
            return False
        return True


class EcdsaP256:
    _ALGORITHM = ec.ECDSA(hashes.SHA256())

    @staticmethod
    def generate() -> Any:
        return ec.generate_private_key(ec.SECP256R1())

    @staticmethod
    def public_bytes(private: Any) -> bytes:
        return private.public_key().public_bytes(*_COMPRESSED)

    @staticmethod
    def load_public(data: bytes) -> Any:
        return ec.EllipticCurvePublicKey.from_encoded_point(ec.SECP256R1(), data)

    @classmethod
    def sign(cls, private: Any, data: bytes) -> bytes:
        """The low-s signature: (r, s) and (r, n - s) both verify; s <= n / 2 is sent."""
        r, s = decode_dss_signature(private.sign(data, cls._ALGORITHM))
        s = min(s, P256_ORDER - s)
        return r.to_bytes(32, "big") + s.to_bytes(32, "big")

    @classmethod
    def verify(cls, public: Any, signature: bytes, data: bytes) -> bool:
        r, s = int.from_bytes(signature[:32], "big"), int.from_bytes(signature[32:], "big")
        if s > P256_ORDER // 2:  # the high-s twin of a valid signature
            return False
        try:
            public.verify(encode_dss_signature(r, s), data, cls._ALGORITHM)
        except InvalidSignature:
            return False
        return True


SUITES = {"ed25519": Ed25519, "ecdsa-p256": EcdsaP256}


def _vehicle_label(vehicle: int) -> bytes:
    return b"callwm-v2v" + int(vehicle).to_bytes(8, "big", signed=True)


def _no_pickle(holder: object) -> None:
    raise TypeError(
        f"a {type(holder).__name__} holds this run's credentials and is not pickled; "
        "a copy builds its own (callwm.comm.latent_fusion.LatentFusion does)"
    )


class Certificate(NamedTuple):
    vehicle: int
    public: bytes  # the vehicle's public key, encoded
    signature: bytes  # the authority's over label(vehicle) | public

    def body(self) -> bytes:
        return _vehicle_label(self.vehicle) + self.public


class RunAuthority:
    """Certifies vehicles under a secret drawn at random; ``certificates`` is the list
    receivers consult. A signing scheme is one subclass."""

    tag_bytes: int  # the length of a tag

    def __init__(self) -> None:
        self.certificates: dict[int, Certificate | None] = {}

    def __reduce__(self):
        _no_pickle(self)

    def enrol(self, vehicle: int) -> Any:
        """A new vehicle's credential; the vehicle is listed in ``certificates``."""
        raise NotImplementedError

    def sign(self, credential: Any, body: bytes) -> bytes:
        """The tag of ``body`` under a vehicle's ``credential``."""
        raise NotImplementedError

    def key_of(self, vehicle: int) -> Any:
        """The key that checks listed ``vehicle``'s tags, per its entry in
        ``certificates``; None if the entry does not hold."""
        raise NotImplementedError

    def verify(self, key: Any, body: bytes, tag: bytes) -> bool:
        """Whether ``tag`` on ``body`` checks with ``key`` (from ``key_of``)."""
        raise NotImplementedError


class SignatureAuthority(RunAuthority):
    """``ed25519`` and ``ecdsa-p256``: a private key per vehicle, certified with the
    authority's own."""

    tag_bytes = SIGNATURE_BYTES

    def __init__(self, suite: type[Ed25519] | type[EcdsaP256]) -> None:
        super().__init__()
        self.suite = suite
        self._key = suite.generate()
        self.public = suite.load_public(suite.public_bytes(self._key))

    def enrol(self, vehicle: int) -> Any:
        private = self.suite.generate()
        public = self.suite.public_bytes(private)
        body = _vehicle_label(vehicle) + public
        self.certificates[vehicle] = Certificate(vehicle, public, self.suite.sign(self._key, body))
        return private

    def sign(self, credential: Any, body: bytes) -> bytes:
        return self.suite.sign(credential, body)

    def key_of(self, vehicle: int) -> Any:
        cert = self.certificates[vehicle]
        if cert.vehicle != vehicle:  # another vehicle's certificate: not this id's key
            return None
        if not self.suite.verify(self.public, cert.signature, cert.body()):
            return None
        return self.suite.load_public(cert.public)

    def verify(self, key: Any, body: bytes, tag: bytes) -> bool:
        return self.suite.verify(key, tag, body)


class HmacAuthority(RunAuthority):
    """``hmac``: a vehicle's key is derived from a random run secret, and the list is the
    set of vehicles enrolled (it holds no certificates)."""

    def __init__(self, tag_bytes: int) -> None:
        if not MIN_TAG_BYTES <= tag_bytes <= 32:
            raise UserError(
                f"comm.tag_bytes must be between {MIN_TAG_BYTES} and 32, got {tag_bytes}"
            )
        super().__init__()
        self.tag_bytes = tag_bytes
        self._secret = secrets.token_bytes(32)

    def enrol(self, vehicle: int) -> bytes:
        self.certificates[vehicle] = None
        return self.key_of(vehicle)

    def sign(self, credential: bytes, body: bytes) -> bytes:
        return hmac.new(credential, body, hashlib.sha256).digest()[: self.tag_bytes]

    def key_of(self, vehicle: int) -> bytes:
        """The vehicle's key, derived from the run secret: its credential and the key
        that checks its tags alike."""
        return hmac.new(self._secret, _vehicle_label(vehicle), hashlib.sha256).digest()

    def verify(self, key: bytes, body: bytes, tag: bytes) -> bool:
        return hmac.compare_digest(self.sign(key, body), tag)


def run_authority(scheme: Scheme, tag_bytes: int) -> RunAuthority:
    """A new authority for signing ``scheme``; ``tag_bytes`` is the length of an ``hmac``
    tag (a signature's is fixed)."""
    if scheme in SUITES:
        return SignatureAuthority(SUITES[scheme])
    if scheme == "hmac":
        return HmacAuthority(tag_bytes)
    raise UserError(f"comm.auth '{scheme}' signs nothing; choose hmac, ed25519 or ecdsa-p256")


class Keyring:
    def __init__(self, scheme: Scheme = "ed25519", tag_bytes: int = 16) -> None:
        self.authority = run_authority(scheme, tag_bytes)
        self.tag_bytes = self.authority.tag_bytes
        self._own: dict[int, Any] = {}  # vehicle id -> its credential (sender side)
        self._checked: OrderedDict[int, Any] = OrderedDict()  # receivers' LRU of keys

    def __reduce__(self):
        _no_pickle(self)

    def tag(self, vehicle: int, body: bytes) -> bytes:
        """``body`` signed with ``vehicle``'s own credential."""
        own = self._own.get(vehicle)
        if own is None:
            own = self._own[vehicle] = self.authority.enrol(vehicle)
        return self.authority.sign(own, body)

    def verify(self, vehicle: int, body: bytes, tag: bytes) -> bool:
        """Whether ``tag`` on ``body`` is ``vehicle``'s, per the certificate list."""
        key = self._key_of(vehicle)
        return key is not None and self.authority.verify(key, body, tag)

    def _key_of(self, vehicle: int) -> Any:
        """The checked verification key of a certified ``vehicle``; None if uncertified."""
        key = self._checked.get(vehicle)
        if key is not None:
            self._checked.move_to_end(vehicle)
            return key
        if vehicle not in self.authority.certificates:
            return None
        key = self.authority.key_of(vehicle)
        if key is None:
            return None
        self._checked[vehicle] = key
        if len(self._checked) > KEY_CACHE:
            self._checked.popitem(last=False)
        return key

    @property
    def cached(self) -> int:
        """Verification keys held by the receivers' cache."""
        return len(self._checked)
