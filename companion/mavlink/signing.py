"""MAVLink 2 message signing for the companion's links (docs/spec/mavlink-notes.md "Message
signing").

A signed packet ends with a 13-byte trailer: link id (1 byte), timestamp (6 bytes,
little endian, 10 us units since 2015-01-01 00:00 UTC) and the first 6 bytes of
``sha256(key + header + payload + CRC + link id + timestamp)``.

* :class:`SigningTimestamps` hands out strictly increasing outgoing timestamps that
  start at ``max(now, last persisted + 1)``; the last one is written to a small state
  file (default :data:`DEFAULT_STATE_PATH`) at most once a second and at close. Each
  periodic write stores a value :data:`RESERVE_UNITS` ahead of the one in use, so a
  crash (no write at close) cannot make the next run reuse a timestamp either.
* :class:`Signer` signs what a codec packs (through pymavlink's ``MAVLink.signing``
  with the timestamp set before every packet) and verifies what it parsed *itself*:
  pymavlink's ``check_signature`` neither tells an unsigned from a forged or a replayed
  packet nor checks the signature before it moves a stream's timestamp (a forged packet
  with a high timestamp would block the genuine stream). :meth:`Signer.check` returns
  ``"unsigned"``, ``"bad_signature"`` or ``"replayed"`` (the ``rejected`` counters of
  docs/spec/cli.md) or ``None``; the stream timestamp moves only after the signature verified.
  :meth:`Signer.sender_age_s` tells how old an authenticated packet is by its sender's
  signing clock (a relay that holds authentic packets back cannot hide their age).

The key is held in a private attribute and never appears in a repr, message or log.

Signing state (:func:`check_signing_state`): a state file that cannot be read, parsed or
written, or that holds a timestamp within :data:`END_MARGIN_UNITS` (one year) of the
48-bit end (:data:`MAX_TIMESTAMP`, about 2104), is a :class:`SigningStateError` naming
the path and the reason. :class:`SigningTimestamps` refuses to start from such a file
(and from a wall clock that close to the end): starting from it would wrap the outgoing
timestamps and every peer would refuse our packets as replayed, with no diagnostic. A
missing file is fine when its directory can be created or written.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = ["DEFAULT_STATE_PATH", "END_MARGIN_UNITS", "KEY_BYTES", "MAX_TIMESTAMP", "Signer",
           "SigningStateError", "SigningTimestamps", "check_signing_state", "read_signing_state",
           "signing_time"]

KEY_BYTES = 32
EPOCH_2015_UNIX_S = 1_420_070_400
UNITS_PER_S = 100_000  # 10 us
MAX_BEHIND_UNITS = 60 * UNITS_PER_S  # older than 1 minute behind our clock: replayed
RESERVE_UNITS = 2 * UNITS_PER_S  # a periodic save covers the next 2 s of timestamps
SAVE_PERIOD_S = 1.0
TRAILER_BYTES = 13
MAX_TIMESTAMP = (1 << 48) - 1
END_MARGIN_UNITS = 365 * 86_400 * UNITS_PER_S  # refuse to start within a year of the end
STATE_FILE_MAX_BYTES = 64  # a decimal 48-bit number and a newline; more is not ours
DEFAULT_STATE_PATH = Path("~/.local/state/parnav/signing_ts")
_V2_MARKER = mavlink2.PROTOCOL_MARKER_V2
_V2_HEADER = 10


def signing_time(wall_s: float) -> int:
    """MAVLink signing timestamp (10 us since 2015-01-01 UTC) of a Unix time."""
    return max(0, int((wall_s - EPOCH_2015_UNIX_S) * UNITS_PER_S))


def check_key(key: bytes) -> bytes:
    """The key as bytes; ValueError (without the key's content) if it is not 32 bytes."""
    if not isinstance(key, bytes | bytearray) or len(key) != KEY_BYTES:
        raise ValueError(f"a signing key is {KEY_BYTES} bytes")
    return bytes(key)


class SigningStateError(ValueError):
    """A signing-state file that cannot be used; the message names the path and why."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"signing state {path}: {reason}")
        self.path = path
        self.reason = reason


def _near_end(value: int) -> bool:
    return value > MAX_TIMESTAMP - END_MARGIN_UNITS


def _nearest_dir(path: Path) -> Path:
    """The nearest existing ancestor of ``path`` (bounded by the path's depth)."""
    for parent in path.parents:
        if parent.exists():
            return parent
    return Path("/")


def read_signing_state(path: Path) -> int | None:
    """The timestamp a state file holds, ``None`` if it does not exist; else
    :class:`SigningStateError` (unreadable, not a decimal number in 0..2^48-1, too
    close to the 48-bit end)."""
    try:
        with path.open("rb") as f:
            raw = f.read(STATE_FILE_MAX_BYTES + 1)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise SigningStateError(path, f"cannot be read ({exc.strerror or exc})") from None
    if len(raw) > STATE_FILE_MAX_BYTES:
        raise SigningStateError(path, f"is not a signing timestamp (over "
                                      f"{STATE_FILE_MAX_BYTES} bytes)")
    text = raw.decode("ascii", errors="replace").strip()
    if not text.isdigit():
        raise SigningStateError(path, f"is not a signing timestamp (expected a decimal "
                                      f"number, got {text[:20]!r})")
    value = int(text)
    if value > MAX_TIMESTAMP:
        raise SigningStateError(path, f"timestamp {value} is past the 48-bit end "
                                      f"{MAX_TIMESTAMP}")
    if _near_end(value):
        raise SigningStateError(path, f"timestamp {value} is within {END_MARGIN_UNITS} "
                                      f"units (one year) of the 48-bit end {MAX_TIMESTAMP}: "
                                      "outgoing timestamps would wrap")
    return value


def check_signing_state(path: Path) -> None:
    """Raise :class:`SigningStateError` if the signing-state file at ``path`` (``~`` is
    expanded) cannot be read, parsed or written, or holds a timestamp within
    :data:`END_MARGIN_UNITS` of the 48-bit end. A missing file passes when its nearest
    existing directory is writable. Creates and changes nothing."""
    path = Path(path).expanduser()
    if path.exists() and not path.is_file():
        raise SigningStateError(path, "is not a regular file")
    if read_signing_state(path) is None:
        where = _nearest_dir(path)
        if not where.is_dir():
            raise SigningStateError(path, f"cannot be created ({where} is not a directory)")
        if not os.access(where, os.W_OK | os.X_OK):
            raise SigningStateError(path, f"cannot be written ({where} is not writable)")
        return
    if not os.access(path, os.W_OK) or not os.access(path.parent, os.W_OK | os.X_OK):
        raise SigningStateError(path, "cannot be written (the file or its directory is "
                                      "read-only)")


class SigningTimestamps:
    """Strictly increasing outgoing timestamps, persisted in ``state_path``.

    ``state_path=None`` keeps them in memory only. ``wall_clock`` is injected (Unix
    seconds) so that tests can drive it; the default is :func:`time.time`. A state file
    :func:`check_signing_state` refuses, or a first timestamp within
    :data:`END_MARGIN_UNITS` of the 48-bit end, raises :class:`SigningStateError`.
    """

    def __init__(self, state_path: str | Path | None = DEFAULT_STATE_PATH, *,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.path = None if state_path is None else Path(state_path).expanduser()
        self._clock = wall_clock
        self.persisted = self._load()
        self._next = max(signing_time(self._clock()), self.persisted + 1)
        if _near_end(self._next):
            raise SigningStateError(self.path or Path("<memory>"),
                                    f"the first timestamp {self._next} is within one year "
                                    "of the 48-bit end (wall clock)")
        self.first = self._next
        self.last: int | None = None  # the last one handed out
        self._last_save_wall = -math.inf
        self._reserved = self.persisted
        self.save_errors = 0

    def __repr__(self) -> str:
        return f"SigningTimestamps(path={str(self.path)!r}, next={self._next})"

    def _load(self) -> int:
        if self.path is None:
            return 0
        check_signing_state(self.path)
        return read_signing_state(self.path) or 0

    def next(self) -> int:
        """A timestamp never handed out before (by this run or a persisted earlier one)."""
        wall = self._clock()
        ts = max(signing_time(wall), self._next)
        self._next = ts + 1
        self.last = ts
        if ts >= self._reserved or wall - self._last_save_wall >= SAVE_PERIOD_S:
            self._save(ts + RESERVE_UNITS, wall)
        return ts

    def _save(self, value: int, wall: float) -> None:
        self._last_save_wall = wall
        self._reserved = value
        if self.path is None:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(self.path.name + ".tmp")
            tmp.write_text(f"{value}\n", encoding="ascii")
            os.replace(tmp, self.path)
            self.persisted = value
        except OSError:
            self.save_errors += 1  # signing goes on; the next run starts from the clock

    def close(self) -> None:
        """Write the last timestamp handed out (or keep the reservation if higher)."""
        if self.last is not None:
            self._save(max(self.last, self.persisted), self._clock())


class Signer:
    """Sign outgoing and check incoming packets of one link with one key.

    ``link_id`` goes into our trailers; ``timestamps`` may be shared by the links of
    one process (one persisted sequence). Incoming per-stream timestamps, keyed by
    ``(system, component, link_id)``, live here and are not persisted.
    """

    def __init__(self, key: bytes, *, link_id: int = 0,
                 timestamps: SigningTimestamps | None = None,
                 wall_clock: Callable[[], float] | None = None) -> None:
        if not 0 <= link_id <= 255:
            raise ValueError(f"link_id is 0..255, got {link_id}")
        self.__key = check_key(key)
        self.link_id = link_id
        self.timestamps = timestamps or SigningTimestamps(None)
        self._clock = wall_clock or time.time
        self._streams: dict[tuple[int, int, int], int] = {}

    def __repr__(self) -> str:
        return f"Signer(link_id={self.link_id}, key=<redacted>)"

    def attach(self, mav: mavlink2.MAVLink) -> None:
        """Make ``mav`` sign what it packs (call :meth:`before_pack` before each pack)."""
        mav.signing.secret_key = self.__key
        mav.signing.link_id = self.link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = self.timestamps.next()

    def before_pack(self, mav: mavlink2.MAVLink) -> None:
        mav.signing.timestamp = self.timestamps.next()

    def check(self, packet: bytes | bytearray) -> str | None:
        """Why one parsed packet (its raw bytes) must be rejected, or None if it is good."""
        if (len(packet) < _V2_HEADER + 2 + TRAILER_BYTES or packet[0] != _V2_MARKER
                or not packet[2] & mavlink2.MAVLINK_IFLAG_SIGNED):
            return "unsigned"
        expected = hashlib.sha256(self.__key + bytes(packet[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(packet[-6:])):
            return "bad_signature"
        link_id = packet[-TRAILER_BYTES]
        ts = int.from_bytes(packet[-12:-6], "little")
        stream = (packet[5], packet[6], link_id)
        last = self._streams.get(stream)
        if last is not None and ts <= last:
            return "replayed"
        if ts + MAX_BEHIND_UNITS < signing_time(self._clock()):
            return "replayed"
        self._streams[stream] = ts
        return None

    def sender_age_s(self, packet: bytes | bytearray) -> float | None:
        """How old a signed packet is by its sender's clock: our wall clock in signing
        units (the time base :class:`SigningTimestamps` starts from) minus the packet's
        signing timestamp, in seconds (negative when the sender's clock is ahead);
        None for a packet without a signature trailer."""
        if (len(packet) < _V2_HEADER + 2 + TRAILER_BYTES or packet[0] != _V2_MARKER
                or not packet[2] & mavlink2.MAVLINK_IFLAG_SIGNED):
            return None
        ts = int.from_bytes(packet[-12:-6], "little")
        return (signing_time(self._clock()) - ts) / UNITS_PER_S

    def close(self) -> None:
        self.timestamps.close()


VEHICLE_LINK_ID = 0
TARGET_LINK_ID = 1


def link_signers(key: bytes | None, state_path: str | Path | None = DEFAULT_STATE_PATH,
                 ) -> tuple[Signer | None, Signer | None]:
    """The vehicle-link and target-link signers of one process (one persisted timestamp
    sequence, link ids 0 and 1), or ``(None, None)`` without a key."""
    if key is None:
        return None, None
    stamps = SigningTimestamps(state_path)
    return (Signer(key, link_id=VEHICLE_LINK_ID, timestamps=stamps),
            Signer(key, link_id=TARGET_LINK_ID, timestamps=stamps))
