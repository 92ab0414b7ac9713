"""Message authentication: HMAC-SHA256 with per-vehicle keys, truncated tags.

Each vehicle's key is derived from a run secret (``HMAC(secret, "callwm-v2v" | id)``),
standing in for the per-vehicle credentials a real V2X security service would issue.
A receiver checks a tag with the claimed sender's key, so a forger without the run
secret cannot produce a message that passes as any vehicle's.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from callwm.errors import UserError


class Keyring:
    def __init__(self, secret: bytes | None = None, tag_bytes: int = 16) -> None:
        if not 4 <= tag_bytes <= 32:
            raise UserError(f"comm.tag_bytes must be between 4 and 32, got {tag_bytes}")
        self.secret = secrets.token_bytes(32) if secret is None else bytes(secret)
        self.tag_bytes = tag_bytes
        self._keys: dict[int, bytes] = {}

    def key(self, vehicle: int) -> bytes:
        key = self._keys.get(vehicle)
        if key is None:
            label = b"callwm-v2v" + int(vehicle).to_bytes(8, "big", signed=True)
            key = hmac.new(self.secret, label, hashlib.sha256).digest()
            self._keys[vehicle] = key
        return key

    def tag(self, vehicle: int, body: bytes) -> bytes:
        return hmac.new(self.key(vehicle), body, hashlib.sha256).digest()[: self.tag_bytes]

    def verify(self, vehicle: int, body: bytes, tag: bytes) -> bool:
        return hmac.compare_digest(self.tag(vehicle, body), tag)
