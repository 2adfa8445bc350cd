"""Signing keys: format and permissions checked, with the file named in every error."""

from __future__ import annotations

import os

import pytest

from quadsil import signing


def test_raw_and_hex_keys_load(tmp_path) -> None:
    key = signing.write_key(tmp_path / "raw")
    assert signing.load_key(tmp_path / "raw") == key
    hexed = tmp_path / "hex"
    hexed.write_text(key.hex() + "\n")
    hexed.chmod(0o600)
    assert signing.load_key(hexed) == key


@pytest.mark.parametrize(
    ("content", "mode", "why"),
    [(os.urandom(32), 0o640, "group/others"), (b"short", 0o600, "32 bytes"),
     (b"zz" * 32, 0o600, "32 bytes")],
)  # fmt: skip
def test_bad_keys_are_refused_with_the_file_and_the_reason(tmp_path, content, mode, why) -> None:
    p = tmp_path / "k"
    p.write_bytes(content)
    p.chmod(mode)
    with pytest.raises(signing.SigningKeyError, match=why) as e:
        signing.load_key(p)
    assert str(p) in str(e.value)


def test_a_missing_key_file_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(signing.SigningKeyError, match="cannot read"):
        signing.load_key(tmp_path / "nope")
