"""MAVLink 2 signing keys: loading, checking, making and deriving them.

A signing key is 32 bytes (MAVLink message signing,
https://mavlink.io/en/guide/message_signing.html). A run has one *swarm
secret*, held by the orchestrator only, and one key per UAV derived from it
(:func:`derive_uav_key`): plant i and controller i hold UAV i's key and
nothing else, the router holds all N. The project stores a key as 64
hexadecimal digits, in a file or in an environment variable
(``COSIM_MAVLINK_KEY`` by default). Whitespace (a trailing newline) is
ignored; anything else that is not exactly 64 hex digits is a
:class:`~cosim.errors.ScenarioError` that says how to make a valid key.

Make a key::

    python -c "import secrets; print(secrets.token_hex(32))" > mavlink.key
    export COSIM_MAVLINK_KEY=$(cat mavlink.key)
"""
from __future__ import annotations

import hashlib
import os
import secrets
from pathlib import Path

from cosim.errors import ScenarioError

__all__ = [
    "DEFAULT_KEY_ENV",
    "KEY_LEN_BYTES",
    "UAV_KEY_PERSON",
    "check_key",
    "derive_uav_key",
    "derive_uav_keys",
    "generate_key_hex",
    "key_from_env",
    "key_from_file",
    "key_from_hex",
    "key_from_passphrase",
    "load_signing_key",
]

KEY_LEN_BYTES = 32
DEFAULT_KEY_ENV = "COSIM_MAVLINK_KEY"
_HOW = ('make one with: python -c "import secrets; print(secrets.token_hex(32))" > mavlink.key')


def check_key(key: bytes) -> bytes:
    """Return ``key`` as ``bytes`` if it is a 32-byte signing key, else raise ScenarioError."""
    if not isinstance(key, (bytes, bytearray)):
        raise ScenarioError(f"MAVLink signing key must be bytes, got {type(key).__name__}")
    if len(key) != KEY_LEN_BYTES:
        raise ScenarioError(
            f"MAVLink signing key must be {KEY_LEN_BYTES} bytes, got {len(key)}; {_HOW}")
    return bytes(key)


def key_from_hex(text: str, *, source: str = "key") -> bytes:
    """Parse 64 hex digits (surrounding whitespace ignored) into a 32-byte key.

    ``source`` names where the text came from, for the error message.
    """
    digits = "".join(text.split())
    if len(digits) != 2 * KEY_LEN_BYTES:
        raise ScenarioError(
            f"{source}: a MAVLink signing key is {2 * KEY_LEN_BYTES} hex digits "
            f"({KEY_LEN_BYTES} bytes), got {len(digits)} characters; {_HOW}")
    try:
        return bytes.fromhex(digits)
    except ValueError:
        raise ScenarioError(
            f"{source}: the MAVLink signing key is not hexadecimal; {_HOW}") from None


def key_from_file(path: str | os.PathLike[str]) -> bytes:
    """Read a key file holding 64 hex digits."""
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii")
    except FileNotFoundError:
        raise ScenarioError(f"MAVLink signing key file {p} does not exist; {_HOW}") from None
    except (UnicodeDecodeError, OSError) as exc:
        raise ScenarioError(f"MAVLink signing key file {p} cannot be read as text: {exc}") from None
    return key_from_hex(text, source=str(p))


def key_from_env(var: str = DEFAULT_KEY_ENV) -> bytes | None:
    """The key in environment variable ``var`` (64 hex digits), or None if it is unset or empty."""
    text = os.environ.get(var, "")
    if not text.strip():
        return None
    return key_from_hex(text, source=f"environment variable {var}")


def load_signing_key(path: str | os.PathLike[str] | None = None,
                     env_var: str = DEFAULT_KEY_ENV, *, required: bool = True) -> bytes | None:
    """The run's signing key: from ``path`` if given, else from ``env_var``.

    Raises ScenarioError when ``required`` and neither gives a key (a run
    with signing off must say so explicitly with ``required=False``).
    """
    if path is not None:
        return key_from_file(path)
    key = key_from_env(env_var)
    if key is None and required:
        raise ScenarioError(
            f"MAVLink signing is on but no key was given: set {env_var} to 64 hex digits "
            f"or pass a key file; {_HOW}")
    return key


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of a UTF-8 passphrase, the convention of MAVProxy's ``signing setup``.

    Only for talking to tools that take a passphrase; prefer a random key.
    """
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def generate_key_hex() -> str:
    """A fresh random key as 64 hex digits."""
    return secrets.token_hex(KEY_LEN_BYTES)


#: BLAKE2b personalisation prefix of the per-UAV keys (followed by the UAV index).
UAV_KEY_PERSON = b"cosim-uav"


def derive_uav_key(secret: bytes, uav: int) -> bytes:
    """UAV ``uav``'s 32-byte signing key, derived from the swarm ``secret``.

    ``k_i = BLAKE2b-256(key=S, person=b"cosim-uav" + i as 4 bytes big-endian, data=b"")``

    BLAKE2b used as a keyed PRF (a KDF for a uniformly random secret, RFC 7693 sec. 2.5):
    deterministic, distinct per UAV, and one UAV's key tells nothing about the secret or
    another UAV's key. ``uav`` is the UAV index (0-based, sysid - 1).
    """
    if not isinstance(uav, int) or not 0 <= uav < 2**32:
        raise ScenarioError(f"UAV index for a signing key must be an int in 0..2**32-1, "
                            f"got {uav!r}")
    person = UAV_KEY_PERSON + uav.to_bytes(4, "big")
    return hashlib.blake2b(b"", digest_size=KEY_LEN_BYTES, key=check_key(secret),
                           person=person).digest()


def derive_uav_keys(secret: bytes, n: int) -> list[bytes]:
    """The keys of UAVs 0..n-1 (:func:`derive_uav_key`)."""
    return [derive_uav_key(secret, i) for i in range(n)]
