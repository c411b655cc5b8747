"""Signing-state files: unreadable, garbage or near the 48-bit end are refused.

A state file near 2^48 used to make the outgoing timestamps wrap (every peer then
refuses our packets as replayed, with no diagnostic); a garbage file was silently
ignored. Both are now a :class:`SigningStateError` naming the path and the reason, raised
by :func:`check_signing_state` (the CLI's parse-time check) and by the signers.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from companion.mavlink.signing import (
    END_MARGIN_UNITS,
    MAX_TIMESTAMP,
    SigningStateError,
    SigningTimestamps,
    check_signing_state,
    link_signers,
    signing_time,
)

KEY = bytes(range(32))


def test_a_missing_file_in_a_writable_directory_passes(tmp_path: Path) -> None:
    check_signing_state(tmp_path / "new" / "deeper" / "signing_ts")
    assert not (tmp_path / "new").exists()  # the check creates nothing


def test_a_good_file_passes_and_is_used(tmp_path: Path) -> None:
    path = tmp_path / "signing_ts"
    now = signing_time(1.8e9)
    path.write_text(f"{now + 1000}\n", encoding="ascii")
    check_signing_state(path)
    assert SigningTimestamps(path, wall_clock=lambda: 1.8e9).next() == now + 1001


@pytest.mark.parametrize("content", ["garbage\n", "", "-5\n", "12.5\n", "0x10\n",
                                     "1" * 200])
def test_a_garbage_file_is_an_error_naming_the_path(tmp_path: Path, content: str) -> None:
    path = tmp_path / "signing_ts"
    path.write_text(content, encoding="ascii")
    with pytest.raises(SigningStateError, match=r"signing_ts.*not a signing timestamp"):
        check_signing_state(path)
    with pytest.raises(SigningStateError):
        SigningTimestamps(path)


@pytest.mark.parametrize("value", [MAX_TIMESTAMP - 5, MAX_TIMESTAMP,
                                   MAX_TIMESTAMP - END_MARGIN_UNITS + 1, 1 << 48])
def test_a_timestamp_near_the_48_bit_end_is_refused(tmp_path: Path, value: int) -> None:
    path = tmp_path / "signing_ts"
    path.write_text(f"{value}\n", encoding="ascii")
    with pytest.raises(SigningStateError, match="48-bit end"):
        check_signing_state(path)
    with pytest.raises(SigningStateError, match=re.escape(str(path))):
        link_signers(KEY, path)  # the signers refuse to start from it


def test_a_timestamp_just_before_the_margin_still_starts(tmp_path: Path) -> None:
    path = tmp_path / "signing_ts"
    value = MAX_TIMESTAMP - END_MARGIN_UNITS - 10
    path.write_text(f"{value}\n", encoding="ascii")
    check_signing_state(path)
    ts = SigningTimestamps(path, wall_clock=lambda: 1.8e9)
    first = ts.next()
    assert value < first <= MAX_TIMESTAMP


def test_a_directory_instead_of_a_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SigningStateError, match="not a regular file"):
        check_signing_state(tmp_path)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads and writes any file")
def test_an_unreadable_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "signing_ts"
    path.write_text("123\n", encoding="ascii")
    path.chmod(0)
    try:
        with pytest.raises(SigningStateError, match="cannot be read"):
            check_signing_state(path)
    finally:
        path.chmod(0o600)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads and writes any file")
def test_a_read_only_directory_is_refused(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "signing_ts").write_text("123\n", encoding="ascii")
    ro.chmod(0o500)
    try:
        with pytest.raises(SigningStateError, match="cannot be written"):
            check_signing_state(ro / "signing_ts")
        with pytest.raises(SigningStateError, match="cannot be written"):
            check_signing_state(ro / "other")
    finally:
        ro.chmod(0o700)


def test_a_file_below_a_regular_file_is_refused(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="ascii")
    with pytest.raises(SigningStateError, match="cannot be"):
        check_signing_state(blocker / "signing_ts")


def test_the_error_is_a_value_error() -> None:
    assert issubclass(SigningStateError, ValueError)
