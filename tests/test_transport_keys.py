"""Signing keys from a file or an environment variable, with clear errors."""
from __future__ import annotations

import hashlib

import pytest

from cosim.errors import ScenarioError
from cosim.transport.keys import (DEFAULT_KEY_ENV, generate_key_hex, key_from_env, key_from_file,
                                  key_from_hex, key_from_passphrase, load_signing_key)

HEX = "00112233445566778899aabbccddeeff" * 2


def test_hex_file_with_newline(tmp_path):
    p = tmp_path / "mavlink.key"
    p.write_text(HEX + "\n")
    assert key_from_file(p) == bytes.fromhex(HEX)


@pytest.mark.parametrize("text, match", [
    (HEX[:-2], "64 hex digits"),          # 31 bytes
    (HEX + "00", "got 66 characters"),    # 33 bytes
    ("zz" * 32, "not hexadecimal"),
    ("", "got 0 characters"),
])
def test_wrong_keys_say_what_is_wrong_and_how_to_fix_it(tmp_path, text, match):
    p = tmp_path / "bad.key"
    p.write_text(text)
    with pytest.raises(ScenarioError, match=match) as info:
        key_from_file(p)
    assert "secrets.token_hex(32)" in str(info.value) and str(p) in str(info.value)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        key_from_file(tmp_path / "nope.key")
    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(200, 232)))  # 32 raw bytes are not the project's format
    with pytest.raises(ScenarioError):
        key_from_file(raw)


def test_environment_variable(monkeypatch):
    monkeypatch.delenv(DEFAULT_KEY_ENV, raising=False)
    assert key_from_env() is None
    with pytest.raises(ScenarioError, match=DEFAULT_KEY_ENV):
        load_signing_key()
    assert load_signing_key(required=False) is None
    monkeypatch.setenv(DEFAULT_KEY_ENV, HEX.upper())
    assert load_signing_key() == bytes.fromhex(HEX)
    monkeypatch.setenv(DEFAULT_KEY_ENV, "abcd")
    with pytest.raises(ScenarioError, match=f"environment variable {DEFAULT_KEY_ENV}"):
        load_signing_key()


def test_file_takes_precedence_over_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(DEFAULT_KEY_ENV, "ff" * 32)
    p = tmp_path / "k"
    p.write_text(HEX)
    assert load_signing_key(p) == bytes.fromhex(HEX)


def test_generated_and_passphrase_keys():
    k = generate_key_hex()
    assert len(key_from_hex(k)) == 32 and generate_key_hex() != k
    assert key_from_passphrase("swarm") == hashlib.sha256(b"swarm").digest()
