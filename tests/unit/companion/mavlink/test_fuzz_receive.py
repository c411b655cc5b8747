"""Fuzzing the receive paths (issue 6): random and mutated MAVLink frames, valid
messages with hostile field values, truncated and bit-flipped frames, wrong CRCs, fed
to the companion's vehicle and target sessions and to the harness's autopilot. No
exception escapes, nothing non-finite reaches a measurement, and every datagram is
accounted for in the counters."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.events import TargetMeasured
from companion.mavlink.session import MavlinkSession
from companion.mavlink.target_session import TargetSession
from sitl_harness.autopilot import AutopilotConfig, SimulatedAutopilot
from sitl_harness.models.vehicle import VehicleState

ORIGIN = (47.397742, 8.545594, 488.0)
SRC = ("127.0.0.1", 14560)
hostile_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                          st.sampled_from([math.nan, math.inf, -math.inf, 3.4e38, -0.0]))
int32 = st.integers(-(2**31), 2**31 - 1)
SETTINGS = settings(max_examples=300, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _packer(system: int = 2) -> mavlink2.MAVLink:
    return mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)


def _pack(tx: mavlink2.MAVLink, msg: mavlink2.MAVLink_message) -> bytes:
    data = bytes(msg.pack(tx))
    tx.seq = (tx.seq + 1) % 256
    return data


@st.composite
def hostile_messages(draw) -> mavlink2.MAVLink_message:
    kind = draw(st.sampled_from(["follow", "gpi", "heartbeat", "local", "ack"]))
    f = lambda: draw(hostile_float)  # noqa: E731
    if kind == "follow":
        return mavlink2.MAVLink_follow_target_message(
            draw(st.integers(0, 2**64 - 1)), draw(st.integers(0, 255)), draw(int32),
            draw(int32), f(), [f(), f(), f()], [f(), f(), f()], [f(), f(), f(), f()],
            [f(), f(), f()], [f(), f(), f()], draw(st.integers(0, 2**64 - 1)))
    if kind == "gpi":
        i16 = st.integers(-(2**15), 2**15 - 1)
        return mavlink2.MAVLink_global_position_int_message(
            draw(st.integers(0, 2**32 - 1)), draw(int32), draw(int32), draw(int32),
            draw(int32), draw(i16), draw(i16), draw(i16), draw(st.integers(0, 65535)))
    if kind == "heartbeat":
        return mavlink2.MAVLink_heartbeat_message(
            draw(st.integers(0, 255)), draw(st.integers(0, 255)), draw(st.integers(0, 255)),
            draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 255)), 3)
    if kind == "local":
        return mavlink2.MAVLink_local_position_ned_message(
            draw(st.integers(0, 2**32 - 1)), f(), f(), f(), f(), f(), f())
    return mavlink2.MAVLink_command_ack_message(
        draw(st.integers(0, 65535)), draw(st.integers(0, 255)), draw(st.integers(0, 255)),
        draw(int32), draw(st.integers(0, 255)), draw(st.integers(0, 255)))


@st.composite
def datagrams(draw) -> bytes:
    """A frame as sent, then possibly truncated, bit-flipped, CRC-broken or random."""
    how = draw(st.sampled_from(["valid", "truncate", "flip", "crc", "random", "concat"]))
    if how == "random":
        return draw(st.binary(min_size=0, max_size=300))
    system = draw(st.sampled_from([1, 2, 3]))
    data = bytearray(_pack(_packer(system), draw(hostile_messages())))
    if how == "truncate":
        data = data[: draw(st.integers(0, max(len(data) - 1, 0)))]
    elif how == "flip":
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] ^= 1 << draw(st.integers(0, 7))
    elif how == "crc":
        data[-1] ^= 0xFF
    elif how == "concat":
        data += _pack(_packer(system), draw(hostile_messages()))
    return bytes(data)


def _accounted(counters: dict) -> int:
    return int(counters["received"]) + sum(int(v) for v in counters["rejected"].values())


@SETTINGS
@given(st.lists(datagrams(), min_size=1, max_size=8))
def test_target_session_survives_and_accounts_for_everything(grams):
    s = TargetSession(origin=ORIGIN, target_system_id=2)
    for i, d in enumerate(grams):
        before = _accounted(s.counters())
        s.receive_datagram(d, SRC, 0.1 * i)
        after = _accounted(s.counters())
        if d:
            assert after > before, d.hex()  # every non-empty datagram leaves a trace
    while (e := s.next_event()) is not None:
        if isinstance(e, TargetMeasured):
            m = e.measurement
            assert np.all(np.isfinite(m.p_enu_m))
            assert m.v_enu_m_s is None or np.all(np.isfinite(m.v_enu_m_s))


@SETTINGS
@given(st.lists(datagrams(), min_size=1, max_size=8))
def test_vehicle_session_survives_and_accounts_for_everything(grams):
    s = MavlinkSession(now_s=0.0)
    for i, d in enumerate(grams):
        before = _accounted(s.counters())
        s.receive_datagram(d, ("127.0.0.1", 14540), 0.1 * i)
        after = _accounted(s.counters())
        if d:
            assert after > before, d.hex()
        s.handle_timer(0.1 * i + 0.05)
        s.datagrams_to_send(0.1 * i + 0.05)
        while s.next_event() is not None:
            pass
    if s.telemetry is not None:  # whatever got through is finite
        assert np.all(np.isfinite(s.telemetry.p_ned_m))
        assert np.all(np.isfinite(s.telemetry.v_ned_m_s))


@SETTINGS
@given(st.lists(datagrams(), min_size=1, max_size=8))
def test_harness_autopilot_survives_hostile_frames(grams):
    ap = SimulatedAutopilot(VehicleState.initial(np.array([0.0, 0.0, 30.0]), 5.0, 0.0, 0.0),
                            AutopilotConfig())
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    fed = 0
    for i, d in enumerate(grams):
        try:
            msgs = parser.parse_buffer(d) or []
        except Exception:  # the harness's wire resets its parser the same way
            parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            msgs = []
        for m in msgs:
            ap.receive(m, 0.1 * i)
            fed += 1
        ap.tick(0.1 * i + 0.05)
    c = ap.counters
    assert c["received"] == fed
    assert c.get("handler_errors", 0) == 0  # hostile values are malformed, not bugs
    assert np.all(np.isfinite(ap.position_enu))
