"""Staleness by the sender's signing clock (issue 14): an authentic target packet a
relay held back 8 s is 8 s old for ``target_timeout``, whatever its arrival time."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.codec import MavlinkCodec
from companion.mavlink.events import TargetMeasured
from companion.mavlink.signing import Signer, SigningTimestamps
from companion.mavlink.target_session import SENDER_CLOCK_TOLERANCE_S, TargetSession

KEY = bytes(range(32))
ORIGIN = (47.397742, 8.545594, 488.0)
WALL = 1.8e9  # the companion's wall clock (Unix s), frozen


def follow_target(codec: MavlinkCodec, stamp_ms: int) -> bytes:
    return codec.pack(mavlink2.MAVLink_follow_target_message(
        stamp_ms, 1, 473977420, 85455940, 500.0, [1.0, 0.0, 0.0], [0.0] * 3,
        [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0))


def sender(clock_s: float, link_id: int = 4) -> MavlinkCodec:
    """A target source that signs with KEY on a wall clock reading ``clock_s`` (each
    ``link_id`` is its own signing stream)."""
    stamps = SigningTimestamps(None, wall_clock=lambda: clock_s)
    return MavlinkCodec(2, 1, Signer(KEY, link_id=link_id, timestamps=stamps))


def session(signed: bool = True) -> TargetSession:
    signer = Signer(KEY, link_id=1, wall_clock=lambda: WALL) if signed else None
    return TargetSession(origin=ORIGIN, target_system_id=2, signer=signer)


def measured(s: TargetSession) -> list:
    out = []
    while (e := s.next_event()) is not None:
        if isinstance(e, TargetMeasured):
            out.append(e.measurement)
    return out


def test_a_packet_held_back_8_s_carries_its_age() -> None:
    s = session()
    s.receive_datagram(follow_target(sender(WALL - 8.0), 1000), None, 100.0)
    (m,) = measured(s)
    assert m.sender_age_s == pytest.approx(8.0 - SENDER_CLOCK_TOLERANCE_S, abs=1e-3)
    assert 100.0 - m.arrival_s > 7.0  # stale for any target_timeout below 7 s
    assert s.aged == 1 and s.counters()["received"] == 1


def test_a_fresh_packet_and_a_small_clock_offset_keep_their_arrival() -> None:
    s = session()
    s.receive_datagram(follow_target(sender(WALL), 1000), None, 100.0)
    s.receive_datagram(follow_target(sender(WALL - 0.3, 5), 1020), None, 100.02)
    s.receive_datagram(follow_target(sender(WALL + 5.0, 6), 1040), None, 100.04)  # ahead
    assert [m.arrival_s for m in measured(s)] == [100.0, 100.02, 100.04]
    assert s.aged == 0


def test_aged_arrivals_stay_in_order() -> None:
    s = session()
    for i in range(10):
        s.receive_datagram(follow_target(sender(WALL - 8.0 + 0.02 * i), 1000 + 20 * i), None,
                           100.0 + 0.02 * i)
    arrivals = [m.arrival_s for m in measured(s)]
    assert arrivals == sorted(arrivals) and len(arrivals) == 10


def test_unsigned_links_are_judged_on_arrival_only() -> None:
    s = session(signed=False)
    s.receive_datagram(follow_target(sender(WALL - 8.0), 1000), None, 100.0)
    (m,) = measured(s)
    assert m.arrival_s == 100.0 and m.sender_age_s == 0.0
