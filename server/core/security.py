"""Password hashing (scrypt, self-describing hashes) and opaque random tokens."""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets

SCRYPT_N = 2**14
"""scrypt CPU/memory cost (RFC 7914); with r=8 this is 16 MiB per hash."""
SCRYPT_R = 8
SCRYPT_P = 1
SCRYPT_SALT_BYTES = 16
SCRYPT_KEY_BYTES = 32
SCRYPT_MAXMEM_BYTES = 128 * 1024 * 1024
TOKEN_BYTES = 32
"""Random bytes in a session or device token (256 bit)."""

_ALGORITHM = "scrypt"


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).decode("ascii").rstrip("=")


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


def _scrypt(password: str, salt: bytes, n: int, r: int, p: int, key_bytes: int) -> bytes:
    return hashlib.scrypt(
        password.encode("utf-8"), salt=salt, n=n, r=r, p=p, maxmem=SCRYPT_MAXMEM_BYTES, dklen=key_bytes
    )


def hash_password(password: str) -> str:
    """A self-describing scrypt hash: ``scrypt$n=16384,r=8,p=1$<salt>$<key>`` (base64url).

    Args:
        password: the clear-text password.

    Returns:
        The encoded hash, carrying its algorithm and parameters so they can be raised later.
    """
    salt = secrets.token_bytes(SCRYPT_SALT_BYTES)
    key = _scrypt(password, salt, SCRYPT_N, SCRYPT_R, SCRYPT_P, SCRYPT_KEY_BYTES)
    return f"{_ALGORITHM}$n={SCRYPT_N},r={SCRYPT_R},p={SCRYPT_P}${_b64(salt)}${_b64(key)}"


def _parse(encoded: str) -> tuple[int, int, int, bytes, bytes]:
    algorithm, params, salt, key = encoded.split("$")
    if algorithm != _ALGORITHM:
        raise ValueError(f"unknown password hash algorithm {algorithm!r}")
    values = dict(item.split("=") for item in params.split(","))
    return int(values["n"]), int(values["r"]), int(values["p"]), _unb64(salt), _unb64(key)


def verify_password(password: str, encoded: str) -> bool:
    """Whether ``password`` matches ``encoded`` (constant-time comparison of the derived keys)."""
    try:
        n, r, p, salt, key = _parse(encoded)
    except (ValueError, KeyError):
        return False
    return hmac.compare_digest(_scrypt(password, salt, n, r, p, len(key)), key)


def password_needs_rehash(encoded: str) -> bool:
    """Whether ``encoded`` was made with weaker parameters than the current ones."""
    try:
        n, r, p, _, key = _parse(encoded)
    except (ValueError, KeyError):
        return True
    return (n, r, p, len(key)) < (SCRYPT_N, SCRYPT_R, SCRYPT_P, SCRYPT_KEY_BYTES)


DUMMY_PASSWORD_HASH = hash_password(secrets.token_urlsafe(16))
"""Checked against when the account does not exist, so unknown names cost the same time."""


def new_token() -> str:
    """A fresh opaque token (URL-safe text, 256 random bits)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def token_sha256(token: str) -> str:
    """The hex SHA-256 of a token: what the database stores instead of the token."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()
