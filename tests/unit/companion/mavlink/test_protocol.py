"""MavlinkSession against real pymavlink-packed messages, on a virtual clock.

The peer below is pymavlink's own generated ``MAVLink`` class packing what an
autopilot sends (docs/spec/mavlink-notes.md), and parsing what the session sends; the clock is
``now += TICK``. Nothing here opens a socket.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.events import (
    REJECT_REASONS,
    ArmedChanged,
    CommandAcked,
    CommandTimedOut,
    HeartbeatLost,
    HeartbeatReceived,
    LandedStateChanged,
    MessageRejected,
    ModeChanged,
    ParamSetResolved,
    ParamSetTimedOut,
    StatusText,
    VehicleConnected,
    VehicleTelemetryUpdated,
)
from companion.mavlink.session import (
    TYPE_MASK_VELOCITY,
    TYPE_MASK_VELOCITY_YAW,
    MavlinkSession,
    SessionError,
    decode_mode,
)

TICK = 0.05
VEHICLE = ("127.0.0.1", 14540)
PX4, ARDUPILOT = mavlink2.MAV_AUTOPILOT_PX4, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

PX4_OFFBOARD = 6 << 16  # 393216 (docs/spec/mavlink-notes.md "Modes")
PX4_HOLD = 50593792  # AUTO.LOITER
PX4_TAKEOFF = 33816576
PX4_LAND = 100925440
PX4_RTL = (4 << 16) | (5 << 24)
PX4_POSCTL = 3 << 16


class Peer:
    """A MAVLink endpoint packing and parsing with pymavlink (the autopilot side)."""

    def __init__(self, system: int = 1, component: int = 1) -> None:
        self.tx = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
        self.rx = mavlink2.MAVLink(None)

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        data = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        return bytes(data)

    def heartbeat(self, autopilot: int = PX4, base_mode: int = CUSTOM, custom_mode: int = 0,
                  mav_type: int = mavlink2.MAV_TYPE_QUADROTOR) -> bytes:
        return self.pack(mavlink2.MAVLink_heartbeat_message(
            mav_type, autopilot, base_mode, custom_mode, mavlink2.MAV_STATE_ACTIVE, 3))

    def ack(self, command: int, result: int = mavlink2.MAV_RESULT_ACCEPTED,
            target_system: int = 245, target_component: int = 191) -> bytes:
        return self.pack(mavlink2.MAVLink_command_ack_message(
            command, result, 0, 0, target_system, target_component))

    def local_position(self, p, v, t_ms: int = 1000) -> bytes:
        return self.pack(mavlink2.MAVLink_local_position_ned_message(t_ms, *p, *v))

    def parse(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        msgs = self.rx.parse_buffer(data) or []
        assert all(m.get_type() != "BAD_DATA" for m in msgs), msgs
        return msgs


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def advance(self, session: MavlinkSession, seconds: float, peer: Peer | None = None,
                ) -> list[tuple[float, mavlink2.MAVLink_message]]:
        """Step the virtual clock; return every message the session sent, with its time."""
        sent = []
        for _ in range(round(seconds / TICK)):
            self.now = round(self.now + TICK, 9)
            for data, _addr in session.datagrams_to_send(self.now):
                for m in (peer or Peer()).parse(data):
                    sent.append((self.now, m))
        return sent


def drain(session: MavlinkSession) -> list:
    events = []
    while (e := session.next_event()) is not None:
        events.append(e)
    return events


def connected_session(autopilot: int = PX4, base_mode: int = CUSTOM, custom_mode: int = 0,
                      ) -> tuple[MavlinkSession, Peer, Clock]:
    clock, peer = Clock(), Peer()
    s = MavlinkSession(now_s=clock.now)
    s.receive_datagram(peer.heartbeat(autopilot, base_mode, custom_mode), VEHICLE, clock.now)
    s.datagrams_to_send(clock.now)  # our first heartbeat
    drain(s)
    return s, peer, clock


def sent_of(session: MavlinkSession, now: float, kind: str) -> list[mavlink2.MAVLink_message]:
    peer = Peer()
    out = []
    for data, _ in session.datagrams_to_send(now):
        out += [m for m in peer.parse(data) if m.get_type() == kind]
    return out


# ----------------------------------------------------------------------------- identity


def test_heartbeat_identity_and_1hz():
    clock, peer = Clock(), Peer()
    s = MavlinkSession(now_s=0.0)
    first = s.datagrams_to_send(0.0)
    assert len(first) == 1
    data, addr = first[0]
    assert addr is None  # nobody heard yet: the shell decides where it goes
    assert data[0] == 0xFD  # MAVLink 2
    (hb,) = peer.parse(data)
    assert hb.get_type() == "HEARTBEAT"
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (245, 191)
    assert hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
    assert s.get_timer() == pytest.approx(1.0)
    sent = clock.advance(s, 10.0, peer)
    times = [t for t, m in sent if m.get_type() == "HEARTBEAT"]
    assert times == pytest.approx([1.0 * k for k in range(1, 11)])
    seqs = [m.get_seq() for _, m in sent]
    assert seqs == list(range(1, 11))  # our sequence numbers count up


def test_system_id_is_configurable():
    s = MavlinkSession(system_id=42)
    (hb,) = Peer().parse(s.datagrams_to_send(0.0)[0][0])
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (42, 191)
    with pytest.raises(ValueError, match="identity"):
        MavlinkSession(system_id=0)


# ----------------------------------------------------------------------------- discovery


def test_vehicle_is_first_heartbeat_of_component_1_of_a_nonzero_system():
    s = MavlinkSession()
    gcs = Peer(system=255, component=190)
    s.receive_datagram(gcs.heartbeat(autopilot=mavlink2.MAV_AUTOPILOT_INVALID), None, 0.0)
    s.receive_datagram(Peer(system=0, component=1).heartbeat(), None, 0.1)
    s.receive_datagram(Peer(system=3, component=100).heartbeat(), None, 0.2)
    assert s.vehicle_system is None
    assert s.counters()["rejected"]["gated"] == 3
    s.receive_datagram(Peer(system=7).heartbeat(ARDUPILOT), VEHICLE, 0.3)
    s.receive_datagram(Peer(system=8).heartbeat(PX4), ("10.0.0.1", 1), 0.4)
    assert (s.vehicle_system, s.autopilot, s.vehicle_addr) == (7, "ardupilot", VEHICLE)
    events = drain(s)
    connected = [e for e in events if isinstance(e, VehicleConnected)]
    assert connected == [VehicleConnected(7, 1, "ardupilot", False)]
    assert s.counters()["rejected"]["gated"] == 4
    assert s.counters()["received"] == 1
    # replies now go to where the vehicle's heartbeats come from
    assert {addr for _, addr in s.datagrams_to_send(1.0)} == {VEHICLE}


def test_vehicle_system_id_restricts_discovery():
    s = MavlinkSession(vehicle_system_id=2)
    s.receive_datagram(Peer(system=1).heartbeat(), None, 0.0)
    assert s.vehicle_system is None
    s.receive_datagram(Peer(system=2).heartbeat(), None, 0.1)
    assert s.vehicle_system == 2


def test_autopilot_traffic_before_its_first_heartbeat_is_received_not_used():
    s, peer = MavlinkSession(), Peer()
    s.receive_datagram(peer.local_position((1, 2, 3), (0, 0, 0)), VEHICLE, 0.0)
    s.receive_datagram(Peer(system=4, component=190).local_position((1, 2, 3), (0, 0, 0)),
                       None, 0.0)
    assert s.telemetry is None and s.vehicle_system is None
    assert s.counters()["received"] == 1 and s.counters()["rejected"]["gated"] == 1
    s.receive_datagram(peer.heartbeat(), VEHICLE, 0.1)
    s.receive_datagram(peer.local_position((1, 2, 3), (0, 0, 0)), VEHICLE, 0.2)
    assert s.telemetry is not None and s.telemetry.arrival_s == 0.2


def test_other_messages_from_other_systems_are_gated():
    s, _peer, _clock = connected_session()
    s.receive_datagram(Peer(system=9).local_position((1, 2, 3), (0, 0, 0)), None, 0.1)
    assert s.telemetry is None
    assert s.counters()["rejected"]["gated"] == 1


# ----------------------------------------------------------------------------- modes


@pytest.mark.parametrize(("custom", "normalized", "raw"), [
    (PX4_OFFBOARD, "offboard", "OFFBOARD"),
    (PX4_HOLD, "hold", "LOITER"),
    (PX4_TAKEOFF, "takeoff", "TAKEOFF"),
    (PX4_LAND, "land", "LAND"),
    (PX4_RTL, "rtl", "RTL"),
    (PX4_POSCTL, "POSCTL", "POSCTL"),
])
def test_px4_modes(custom, normalized, raw):
    assert decode_mode("px4", CUSTOM | ARMED, custom) == (normalized, raw)
    s, peer, _ = connected_session()
    s.receive_datagram(peer.heartbeat(PX4, CUSTOM | ARMED, custom), VEHICLE, 0.5)
    (hb,) = [e for e in drain(s) if isinstance(e, HeartbeatReceived)]
    assert (hb.mode, hb.mode_raw, hb.armed, hb.autopilot) == (normalized, raw, True, "px4")
    assert s.status(0.5).mode == "unknown"  # a new mode waits for the next heartbeat
    s.receive_datagram(peer.heartbeat(PX4, CUSTOM | ARMED, custom), VEHICLE, 1.5)
    assert s.status(1.5).mode == normalized


@pytest.mark.parametrize(("custom", "normalized", "raw"), [
    (4, "offboard", "GUIDED"),
    (5, "hold", "LOITER"),
    (17, "hold", "BRAKE"),
    (9, "land", "LAND"),
    (6, "rtl", "RTL"),
    (0, "STABILIZE", "STABILIZE"),
])
def test_ardupilot_modes(custom, normalized, raw):
    assert decode_mode("ardupilot", CUSTOM, custom) == (normalized, raw)
    s, peer, _ = connected_session(ARDUPILOT)
    s.receive_datagram(peer.heartbeat(ARDUPILOT, CUSTOM, custom), VEHICLE, 0.5)
    s.receive_datagram(peer.heartbeat(ARDUPILOT, CUSTOM, custom), VEHICLE, 1.5)
    assert (s.mode, s.mode_raw, s.armed) == (normalized, raw, False)


def test_mode_without_custom_mode_flag_is_unknown():
    assert decode_mode("px4", ARMED, PX4_OFFBOARD) == ("unknown", "UNKNOWN")
    assert decode_mode("ardupilot", 0, 4) == ("unknown", "UNKNOWN")


def test_mode_and_armed_changes_are_events():
    s, peer, _ = connected_session(PX4, CUSTOM, PX4_HOLD)
    s.receive_datagram(peer.heartbeat(PX4, CUSTOM | ARMED, PX4_HOLD), VEHICLE, 1.0)
    s.receive_datagram(peer.heartbeat(PX4, CUSTOM | ARMED, PX4_OFFBOARD), VEHICLE, 2.0)
    s.receive_datagram(peer.heartbeat(PX4, CUSTOM | ARMED, PX4_OFFBOARD), VEHICLE, 3.0)
    changes = [e for e in drain(s) if isinstance(e, ModeChanged | ArmedChanged)]
    assert changes == [ArmedChanged(True), ModeChanged("hold", "offboard")]


def test_set_mode_px4_encodes_main_and_sub_mode():
    s, peer, clock = connected_session(PX4, CUSTOM | ARMED, PX4_HOLD)
    s.set_mode("offboard", now_s=clock.now)
    (cmd,) = sent_of(s, clock.now, "COMMAND_LONG")
    assert cmd.command == mavlink2.MAV_CMD_DO_SET_MODE
    assert (cmd.param1, cmd.param2, cmd.param3) == (129.0, 6.0, 0.0)  # 1 | 128, main 6
    assert (cmd.target_system, cmd.target_component) == (1, 1)
    s.receive_datagram(peer.ack(mavlink2.MAV_CMD_DO_SET_MODE), VEHICLE, clock.now)
    s.receive_datagram(peer.heartbeat(PX4, CUSTOM, PX4_HOLD), VEHICLE, clock.now)  # disarmed
    sent_of(s, clock.now, "COMMAND_LONG")  # our heartbeat request (the claim waits)
    clock.now += 1.0
    s.receive_datagram(peer.heartbeat(PX4, CUSTOM, PX4_HOLD), VEHICLE, clock.now)  # confirmed
    assert not s.armed
    s.set_mode("hold", now_s=clock.now)
    (cmd,) = [c for c in sent_of(s, clock.now, "COMMAND_LONG")
              if c.command == mavlink2.MAV_CMD_DO_SET_MODE]  # not the request's retry
    assert (cmd.param1, cmd.param2, cmd.param3) == (1.0, 4.0, 3.0)  # AUTO.LOITER
    with pytest.raises(ValueError, match="no mode"):
        s.set_mode("warp", now_s=clock.now)


def test_set_mode_ardupilot_uses_custom_mode():
    s, _peer, clock = connected_session(ARDUPILOT, CUSTOM, 5)
    s.set_mode("offboard", now_s=clock.now)
    s.set_mode("BRAKE", now_s=clock.now)
    cmds = sent_of(s, clock.now, "COMMAND_LONG")
    assert [(c.param1, c.param2) for c in cmds] == [(1.0, 4.0), (1.0, 17.0)]


def test_takeoff_params_per_dialect():
    s, _p, clock = connected_session(PX4)
    s.takeoff(12.0, now_s=clock.now)
    (cmd,) = sent_of(s, clock.now, "COMMAND_LONG")
    assert cmd.command == mavlink2.MAV_CMD_NAV_TAKEOFF and math.isnan(cmd.param7)
    s, _p, clock = connected_session(ARDUPILOT)
    s.takeoff(12.0, now_s=clock.now)
    (cmd,) = sent_of(s, clock.now, "COMMAND_LONG")
    assert cmd.command == mavlink2.MAV_CMD_NAV_TAKEOFF and cmd.param7 == 12.0
    with pytest.raises(ValueError, match="positive"):
        s.takeoff(-1.0, now_s=clock.now)


# ----------------------------------------------------------------------------- commands


def test_command_is_retried_4_times_half_a_second_apart_then_times_out():
    s, peer, clock = connected_session()
    cid = s.arm(now_s=clock.now)
    sent = [(0.0, m) for m in sent_of(s, clock.now, "COMMAND_LONG")]
    events = []
    for _ in range(round(3.0 / TICK)):
        sent += [(t, m) for t, m in clock.advance(s, TICK, peer)
                 if m.get_type() == "COMMAND_LONG"]
        events += [(clock.now, e) for e in drain(s)]
    assert [t for t, _ in sent] == pytest.approx([0.0, 0.5, 1.0, 1.5])
    assert [m.confirmation for _, m in sent] == [0, 1, 2, 3]
    assert all(m.command == 400 and m.param1 == 1.0 for _, m in sent)
    timeouts = [(t, e) for t, e in events if isinstance(e, CommandTimedOut)]
    assert len(timeouts) == 1
    t, e = timeouts[0]
    assert t == pytest.approx(2.0)
    assert (e.command_id, e.command, e.attempts, e.reason) == (cid, 400, 4, "no_ack")
    assert s.pending_commands() == {}


def test_ack_resolves_and_stops_retries():
    s, peer, clock = connected_session()
    cid = s.arm(now_s=clock.now)
    sent_of(s, clock.now, "COMMAND_LONG")
    retries = [m for _, m in clock.advance(s, 0.6, peer) if m.get_type() == "COMMAND_LONG"]
    assert len(retries) == 1
    s.receive_datagram(peer.ack(400), VEHICLE, clock.now)
    s.receive_datagram(peer.ack(400), VEHICLE, clock.now)  # answer to the retry: ignored
    acks = [e for e in drain(s) if isinstance(e, CommandAcked)]
    assert acks == [CommandAcked(cid, 400, 0, "ACCEPTED", 2)]
    later = [m for _, m in clock.advance(s, 3.0, peer) if m.get_type() == "COMMAND_LONG"]
    assert later == []
    assert not [e for e in drain(s) if isinstance(e, CommandTimedOut)]


def test_denied_ack_is_reported_with_its_result():
    s, peer, clock = connected_session()
    cid = s.arm(now_s=clock.now)
    s.receive_datagram(peer.ack(400, mavlink2.MAV_RESULT_DENIED), VEHICLE, clock.now)
    (ack,) = [e for e in drain(s) if isinstance(e, CommandAcked)]
    assert (ack.command_id, ack.result_name) == (cid, "DENIED")


def test_ack_for_another_client_does_not_resolve():
    s, peer, clock = connected_session()
    s.arm(now_s=clock.now)
    s.receive_datagram(peer.ack(400, target_system=255, target_component=190), VEHICLE, 0.1)
    assert not [e for e in drain(s) if isinstance(e, CommandAcked)]
    assert s.counters()["rejected"]["gated"] == 1
    assert 400 in s.pending_commands()


def test_in_progress_stops_retries_until_the_final_ack():
    s, peer, clock = connected_session()
    cid = s.takeoff(5.0, now_s=clock.now)
    sent_of(s, clock.now, "COMMAND_LONG")
    s.receive_datagram(peer.ack(22, mavlink2.MAV_RESULT_IN_PROGRESS), VEHICLE, clock.now)
    resent = [m for _, m in clock.advance(s, 2.0, peer) if m.get_type() == "COMMAND_LONG"]
    assert resent == []
    s.receive_datagram(peer.ack(22), VEHICLE, clock.now)
    (ack,) = [e for e in drain(s) if isinstance(e, CommandAcked)]
    assert (ack.command_id, ack.result_name) == (cid, "ACCEPTED")


def test_same_command_again_supersedes_the_pending_one():
    s, _peer, clock = connected_session()
    first = s.set_mode("hold", now_s=clock.now)
    second = s.set_mode("offboard", now_s=clock.now)
    (e,) = [e for e in drain(s) if isinstance(e, CommandTimedOut)]
    assert (e.command_id, e.reason) == (first, "superseded")
    assert s.pending_commands() == {176: second}


def test_commands_before_any_vehicle_are_a_caller_mistake():
    s = MavlinkSession()
    with pytest.raises(SessionError, match="no vehicle"):
        s.arm(now_s=0.0)
    with pytest.raises(SessionError, match="no vehicle"):
        s.send_velocity_ned([1.0, 0.0, 0.0], now_s=0.0)


def test_param_set_waits_for_the_echo():
    s, peer, clock = connected_session()
    rid = s.set_param("MIS_TAKEOFF_ALT", 12.5, now_s=clock.now)
    (ps,) = sent_of(s, clock.now, "PARAM_SET")
    assert (ps.param_id, ps.param_value, ps.param_type) == ("MIS_TAKEOFF_ALT", 12.5, 9)
    retried = [m for _, m in clock.advance(s, 0.5, peer) if m.get_type() == "PARAM_SET"]
    assert len(retried) == 1
    s.receive_datagram(peer.pack(mavlink2.MAVLink_param_value_message(
        b"MIS_TAKEOFF_ALT", 12.5, 9, 500, 42)), VEHICLE, clock.now)
    resolved = [e for e in drain(s) if isinstance(e, ParamSetResolved)]
    assert resolved == [ParamSetResolved(rid, "MIS_TAKEOFF_ALT", 12.5, 12.5)]
    assert s.params["MIS_TAKEOFF_ALT"] == 12.5
    assert not [m for _, m in clock.advance(s, 3.0, peer) if m.get_type() == "PARAM_SET"]


def test_param_set_times_out_after_4_tries():
    s, peer, clock = connected_session()
    rid = s.set_param("MIS_TAKEOFF_ALT", 3.0, now_s=clock.now)
    sent_of(s, clock.now, "PARAM_SET")
    clock.advance(s, 2.5, peer)
    assert [e for e in drain(s) if isinstance(e, ParamSetTimedOut)] == [
        ParamSetTimedOut(rid, "MIS_TAKEOFF_ALT", 4)]


# ----------------------------------------------------------------------------- setpoints


def test_velocity_setpoint_decodes_back_to_the_same_values_and_mask():
    s, _peer, clock = connected_session()
    clock.now = 2.5
    s.send_velocity_ned([1.5, -2.25, 0.5], now_s=clock.now)
    s.send_velocity_ned(np.array([0.0, 3.0, -1.0]), yaw_rad=0.75, now_s=clock.now + 0.02)
    a, b = sent_of(s, clock.now, "SET_POSITION_TARGET_LOCAL_NED")
    assert (a.coordinate_frame, a.type_mask) == (1, TYPE_MASK_VELOCITY) == (1, 3527)
    assert (a.vx, a.vy, a.vz) == (1.5, -2.25, 0.5)
    assert (a.target_system, a.target_component) == (1, 1)
    assert a.time_boot_ms == 2500 and b.time_boot_ms == 2520
    assert (b.type_mask, (b.vx, b.vy, b.vz)) == (TYPE_MASK_VELOCITY_YAW, (0.0, 3.0, -1.0))
    assert TYPE_MASK_VELOCITY_YAW == 2503
    assert b.yaw == pytest.approx(0.75, abs=1e-7)
    assert s.last_setpoint_s == pytest.approx(2.52)


@pytest.mark.parametrize("bad", [[math.nan, 0, 0], [0, math.inf, 0], [1, 2], "abc"])
def test_bad_setpoints_raise(bad):
    s, _peer, clock = connected_session()
    with pytest.raises(ValueError):
        s.send_velocity_ned(bad, now_s=clock.now)


def test_statustext_out_short_and_chunked():
    s, _peer, clock = connected_session()
    s.send_statustext("parnav: hold", 4, now_s=clock.now)
    s.send_statustext("x" * 120, 6, now_s=clock.now)
    texts = sent_of(s, clock.now, "STATUSTEXT")
    assert (texts[0].severity, texts[0].text, texts[0].chunk_seq) == (4, "parnav: hold", 0)
    chunks = texts[1:]
    assert "".join(t.text for t in chunks) == "x" * 120
    assert [t.chunk_seq for t in chunks] == [0, 1, 2] and len({t.id for t in chunks}) == 1
    with pytest.raises(ValueError):
        s.send_statustext("bad", 9, now_s=clock.now)


def test_statustext_in_is_an_event():
    s, peer, _ = connected_session()
    s.receive_datagram(peer.pack(mavlink2.MAVLink_statustext_message(3, b"EKF ok", 0, 0)),
                       VEHICLE, 0.1)
    assert [e for e in drain(s) if isinstance(e, StatusText)] == [StatusText(3, "EKF ok", 1, 1)]


# ----------------------------------------------------------------------------- heartbeat loss


def test_heartbeat_lost_after_3_s_and_regained():
    s, peer, clock = connected_session()
    assert s.get_timer() == pytest.approx(1.0)
    clock.advance(s, 2.95)
    assert s.connected and not [e for e in drain(s) if isinstance(e, HeartbeatLost)]
    clock.advance(s, 0.05)
    (lost,) = [e for e in drain(s) if isinstance(e, HeartbeatLost)]
    assert lost.system == 1 and lost.silent_s == pytest.approx(3.0)
    st_ = s.status(clock.now)
    assert not st_.connected and st_.since_heartbeat_s == pytest.approx(3.0)
    clock.advance(s, 2.0)
    s.receive_datagram(peer.heartbeat(), VEHICLE, clock.now)
    assert [e for e in drain(s) if isinstance(e, VehicleConnected)] == [
        VehicleConnected(1, 1, "px4", True)]
    assert s.connected


def test_steady_heartbeats_keep_the_vehicle():
    s, peer, clock = connected_session()
    for _ in range(10):
        clock.advance(s, 0.9)
        s.receive_datagram(peer.heartbeat(), VEHICLE, clock.now)
    assert s.connected and not [e for e in drain(s) if isinstance(e, HeartbeatLost)]


# ----------------------------------------------------------------------------- telemetry


def test_local_position_becomes_telemetry_in_ned_with_arrival_time():
    s, peer, _ = connected_session()
    s.receive_datagram(peer.local_position((10.5, -3.25, -30.0), (1.0, 0.5, -0.25), 777),
                       VEHICLE, 4.25)
    (ev,) = [e for e in drain(s) if isinstance(e, VehicleTelemetryUpdated)]
    t = ev.telemetry
    assert t.arrival_s == 4.25 and t.time_boot_ms == 777
    np.testing.assert_array_equal(t.p_ned_m, [10.5, -3.25, -30.0])
    np.testing.assert_array_equal(t.v_ned_m_s, [1.0, 0.5, -0.25])
    assert s.telemetry is t
    with pytest.raises(ValueError):
        t.p_ned_m[0] = 0.0  # records are frozen, arrays too


@pytest.mark.parametrize(("p", "v"), [
    ((math.nan, 0, 0), (0, 0, 0)),
    ((0, 0, 0), (0, math.inf, 0)),
    ((0, 0, -math.inf), (0, 0, 0)),
    ((5e6, 0, 0), (0, 0, 0)),
    ((0, 0, 0), (900.0, 0, 0)),
])
def test_nan_or_impossible_telemetry_is_counted_as_invalid_values(p, v):
    s, peer, _ = connected_session()
    s.receive_datagram(peer.local_position(p, v), VEHICLE, 1.0)
    assert s.telemetry is None
    assert s.counters()["rejected"]["invalid_values"] == 1
    (rej,) = [e for e in drain(s) if isinstance(e, MessageRejected)]
    assert (rej.reason, rej.msg_type) == ("invalid_values", "LOCAL_POSITION_NED")


def test_landed_state():
    s, peer, _ = connected_session()
    s.receive_datagram(peer.pack(mavlink2.MAVLink_extended_sys_state_message(0, 1)),
                       VEHICLE, 0.1)
    s.receive_datagram(peer.pack(mavlink2.MAVLink_extended_sys_state_message(0, 2)),
                       VEHICLE, 0.2)
    s.receive_datagram(peer.pack(mavlink2.MAVLink_extended_sys_state_message(0, 9)),
                       VEHICLE, 0.3)
    changes = [e for e in drain(s) if isinstance(e, LandedStateChanged)]
    assert changes == [LandedStateChanged(None, "on_ground"),
                       LandedStateChanged("on_ground", "in_air")]
    assert s.landed_state == "in_air"
    assert s.counters()["rejected"]["invalid_values"] == 1


# ----------------------------------------------------------------------------- hostile input


def _good(peer: Peer) -> bytes:
    return peer.local_position((1.0, 2.0, -3.0), (0.0, 0.0, 0.0))


def test_bit_flipped_frame_is_malformed_not_raised():
    s, peer, _ = connected_session()
    for i in range(12, 30):  # every payload / CRC byte
        data = bytearray(_good(peer))
        data[i % len(data)] ^= 0x10
        s.receive_datagram(bytes(data), VEHICLE, 1.0)
    assert s.counters()["rejected"]["malformed"] == 18
    assert s.telemetry is None


def test_truncated_frame_is_malformed_and_does_not_poison_the_next():
    s, peer, _ = connected_session()
    data = _good(peer)
    s.receive_datagram(data[:-3], VEHICLE, 1.0)
    s.receive_datagram(data[:5], VEHICLE, 1.1)
    assert s.counters()["rejected"]["malformed"] == 2
    s.receive_datagram(_good(peer), VEHICLE, 1.2)
    assert s.telemetry is not None and s.telemetry.arrival_s == 1.2


def test_unknown_message_id_and_garbage_are_malformed():
    s, _peer, _ = connected_session()
    # a well-framed MAVLink 2 packet with a message id no dialect has
    header = bytes([0xFD, 2, 0, 0, 0, 1, 1, 0xEE, 0xEE, 0x0E])
    s.receive_datagram(header + b"\x01\x02" + b"\x00\x00", VEHICLE, 1.0)
    s.receive_datagram(b"\x00\x01garbage\xff" * 20, VEHICLE, 1.1)
    s.receive_datagram(b"", VEHICLE, 1.2)  # an empty datagram carries nothing
    assert s.counters()["rejected"]["malformed"] == 2
    assert [e.reason for e in drain(s) if isinstance(e, MessageRejected)] == ["malformed"] * 2


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 10))
def test_random_bytes_never_raise(data, cut):
    s, peer, _ = connected_session()
    s.receive_datagram(data, VEHICLE, 1.0)
    before = s.counters()
    s.receive_datagram(_good(peer)[cut:], VEHICLE, 1.1)  # parsed on its own, whatever came
    after = s.counters()
    assert set(after["rejected"]) == set(REJECT_REASONS)
    if cut == 0:
        assert after["received"] == before["received"] + 1
        assert s.telemetry is not None and s.telemetry.arrival_s == 1.1
    else:
        assert after["rejected"]["malformed"] == before["rejected"]["malformed"] + 1


def test_counters_have_the_cli_keys():
    s = MavlinkSession()
    assert s.counters() == {"received": 0, "rejected": {
        "malformed": 0, "unsigned": 0, "bad_signature": 0, "replayed": 0,
        "invalid_values": 0, "gated": 0}, "implausible": 0}


# ----------------------------------------------------------------------------- timesync


def test_timesync_round_trip_and_loss():
    """Once a vehicle is known, a TIMESYNC request goes out every second; a reply
    (tc1 != 0, our ts1) gives the round trip, the largest of the last ten is reported;
    unanswered requests become the one-way loss; requests from the vehicle and replies
    to requests never sent are not round trips."""
    s, peer, clock = connected_session()
    assert s.link_rtt_s is None and s.link_loss is None
    rtts = [0.12, 0.40, 0.25]
    for rtt in rtts:
        clock.now += 1.0
        (req,) = sent_of(s, clock.now, "TIMESYNC")
        assert req.tc1 == 0
        clock.now += rtt
        s.receive_datagram(peer.pack(mavlink2.MAVLink_timesync_message(123, req.ts1)),
                           VEHICLE, clock.now)
    assert s.link_rtt_s == pytest.approx(0.40)
    # a vehicle's own request (tc1 = 0) and a reply to nothing we sent: no round trip
    s.receive_datagram(peer.pack(mavlink2.MAVLink_timesync_message(0, 5)), VEHICLE, clock.now)
    s.receive_datagram(peer.pack(mavlink2.MAVLink_timesync_message(9, 77)), VEHICLE, clock.now)
    assert s.link_rtt_s == pytest.approx(0.40)
    # ten requests, the odd ones answered: half the round trips lost
    for i in range(10):
        clock.now += 1.0
        (req,) = sent_of(s, clock.now, "TIMESYNC")
        if i % 2:
            s.receive_datagram(peer.pack(mavlink2.MAVLink_timesync_message(1, req.ts1)),
                               VEHICLE, clock.now + 0.1)
    clock.now += 5.0
    sent_of(s, clock.now, "TIMESYNC")  # expires the unanswered ones
    answered = 3 + 5
    lost = 5 + 1  # and the first request, sent on connection, never answered
    round_trip = lost / (answered + lost)
    assert s.link_loss == pytest.approx(1 - math.sqrt(1 - round_trip))


def test_vehicle_position_with_an_old_timestamp_is_not_used():
    s, peer, _ = connected_session()
    s.receive_datagram(peer.local_position([1, 2, -3], [0, 0, 0], t_ms=2000), VEHICLE, 1.0)
    s.receive_datagram(peer.local_position([9, 9, -9], [0, 0, 0], t_ms=1990), VEHICLE, 1.1)
    s.receive_datagram(peer.local_position([8, 8, -8], [0, 0, 0], t_ms=2000), VEHICLE, 1.2)
    assert s.telemetry.time_boot_ms == 2000
    np.testing.assert_allclose(s.telemetry.p_ned_m, [1, 2, -3])
    assert s.counters()["rejected"]["invalid_values"] == 1
    assert s.counters()["rejected"]["gated"] == 1
    s.receive_datagram(peer.local_position([4, 4, -4], [0, 0, 0], t_ms=2020), VEHICLE, 1.3)
    np.testing.assert_allclose(s.telemetry.p_ned_m, [4, 4, -4])


def test_timesync_replies_later_than_the_limit_count_as_lost():
    """On a very slow link every reply comes after RTT_MAX_S: no round trip is
    reported, but the requests count as lost (the daemon then assumes the worst)."""
    from companion.mavlink.timesync import RTT_MAX_S

    s, peer, clock = connected_session()
    for _ in range(8):
        clock.now += 1.0
        (req,) = sent_of(s, clock.now, "TIMESYNC")
        s.receive_datagram(peer.pack(mavlink2.MAVLink_timesync_message(7, req.ts1)),
                           VEHICLE, clock.now + RTT_MAX_S + 0.4)
    assert s.link_rtt_s is None
    assert s.link_loss is not None and s.link_loss > 0.9
