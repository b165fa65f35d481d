"""Bearer tokens: made once, shown once, stored as their SHA-256 only.

A token is 32 random bytes (``secrets.token_urlsafe``), so a fast hash is enough: nobody
can guess one to match a leaked hash (a slow password hash is for low-entropy secrets).
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

PREFIX = "png_"


def new_token() -> str:
    """A fresh bearer token."""
    return PREFIX + secrets.token_urlsafe(32)


def token_hash(token: str) -> str:
    """The SHA-256 (hex) of ``token``, as stored."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def bearer(header: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header (None without one)."""
    if not header:
        return None
    kind, _, value = header.partition(" ")
    if kind.lower() != "bearer" or not value.strip():
        return None
    return value.strip()


def same_hash(a: str, b: str) -> bool:
    """Compare two hashes in constant time."""
    return hmac.compare_digest(a, b)
