"""Sealed payloads: authenticated encryption bound to the key a message travels on.

A run's peers share a 32-byte secret. ``seal(secret, key, payload)`` is
``MAGIC | nonce (12 random bytes) | ChaCha20-Poly1305(payload, aad=key)``: a peer without the
secret can neither read a payload nor make one that opens, and a sealed payload moved to
another key (another sender's identity) does not open either. ``open_sealed`` raises
``SealError`` on anything that does not open.
"""

from __future__ import annotations

import os
import secrets

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers.aead import ChaCha20Poly1305

MAGIC = b"MVS1"
NONCE_BYTES = 12
TAG_BYTES = 16
SECRET_BYTES = 32
SECRET_ENV = "MAVSIM_RUN_SECRET"
"""Environment variable that hands a run's secret (hex) to the processes the env spawns."""


class SealError(ValueError):
    """A payload that is not sealed with this secret for this key."""


def new_secret() -> bytes:
    """A fresh random run secret."""
    return secrets.token_bytes(SECRET_BYTES)


def parse_secret(text: str) -> bytes:
    """A secret from its hex form (64 hex digits); ``SealError`` otherwise."""
    try:
        raw = bytes.fromhex(text.strip())
    except ValueError:
        raise SealError("a run secret is 64 hex digits") from None
    if len(raw) != SECRET_BYTES:
        raise SealError("a run secret is 64 hex digits")
    return raw


class Sealer:
    """Seals and opens payloads with one run secret."""

    def __init__(self, secret: bytes) -> None:
        if not isinstance(secret, bytes) or len(secret) != SECRET_BYTES:
            raise SealError(f"a run secret is {SECRET_BYTES} bytes")
        self._aead = ChaCha20Poly1305(secret)

    def seal(self, key: str, payload: bytes) -> bytes:
        nonce = os.urandom(NONCE_BYTES)
        return MAGIC + nonce + self._aead.encrypt(nonce, bytes(payload), key.encode("utf-8"))

    def open(self, key: str, data: bytes, max_bytes: int | None = None) -> bytes:
        data = bytes(data)
        if max_bytes is not None and len(data) > max_bytes + len(MAGIC) + NONCE_BYTES + TAG_BYTES:
            raise SealError(f"{key}: sealed payload over {max_bytes} bytes")
        if len(data) < len(MAGIC) + NONCE_BYTES + TAG_BYTES or not data.startswith(MAGIC):
            raise SealError(f"{key}: not a sealed payload")
        nonce = data[len(MAGIC) : len(MAGIC) + NONCE_BYTES]
        try:
            return self._aead.decrypt(nonce, data[len(MAGIC) + NONCE_BYTES :], key.encode("utf-8"))
        except InvalidTag:
            raise SealError(f"{key}: does not open with the run secret") from None
