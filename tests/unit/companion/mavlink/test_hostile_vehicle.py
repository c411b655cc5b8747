"""Hostile traffic on the vehicle link (issue 14): impostors of system 1, zero and
wrapped stamps, impossible position jumps, spoofed heartbeats, and what the session
tells the shell to log. Sans-I/O: bytes in, state and counters out."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.session import MavlinkSession
from companion.mavlink.signing import Signer
from companion.mavlink.stamp_order import UINT32_MS, StampOrder

VEHICLE = ("127.0.0.1", 14540)
IMPOSTOR = ("127.0.0.1", 40000)
PX4 = mavlink2.MAV_AUTOPILOT_PX4
CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
PX4_OFFBOARD = 6 << 16
PX4_HOLD = 50593792
PX4_POSCTL = 3 << 16
KEY = bytes(range(32))


class Peer:
    def __init__(self, system: int = 1, component: int = 1, signer: Signer | None = None,
                 ) -> None:
        self.tx = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
        self.signer = signer
        if signer is not None:
            signer.attach(self.tx)

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        if self.signer is not None:
            self.signer.before_pack(self.tx)
        data = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        return bytes(data)

    def heartbeat(self, custom_mode: int = PX4_OFFBOARD) -> bytes:
        return self.pack(mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, PX4, CUSTOM | ARMED, custom_mode,
            mavlink2.MAV_STATE_ACTIVE, 3))

    def position(self, p, t_ms: int) -> bytes:
        return self.pack(mavlink2.MAVLink_local_position_ned_message(t_ms, *p, 0.0, 0.0, 0.0))

    def ack(self, command: int) -> bytes:
        return self.pack(mavlink2.MAVLink_command_ack_message(
            command, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, 245, 191))


def flying(custom_mode: int = PX4_OFFBOARD) -> tuple[MavlinkSession, Peer]:
    """A session connected to vehicle 1/1 in ``custom_mode``, its position stream
    running (t = 0 .. 2 s at 50 Hz, stamps 10 000 .. 12 000 ms, slowly moving)."""
    s, peer = MavlinkSession(), Peer()
    s.receive_datagram(peer.heartbeat(custom_mode), VEHICLE, 0.0)
    for i in range(101):
        t = 0.02 * i
        s.receive_datagram(peer.position((5.0 * t, 0.0, -30.0), 10_000 + 20 * i), VEHICLE, t)
    return s, peer


def north(s: MavlinkSession) -> float:
    assert s.telemetry is not None
    return float(s.telemetry.p_ned_m[0])


def test_an_impostor_of_system_1_on_another_component_is_gated() -> None:
    s, _ = flying()
    impostor = Peer(system=1, component=2)
    s.receive_datagram(impostor.position((1000.0, 0.0, -30.0), 12_020), IMPOSTOR, 2.02)
    s.receive_datagram(impostor.heartbeat(PX4_HOLD), IMPOSTOR, 2.03)
    s.receive_datagram(impostor.heartbeat(PX4_HOLD), IMPOSTOR, 3.03)
    assert north(s) < 11.0 and s.mode == "offboard"
    assert s.counters()["rejected"]["gated"] == 3


def test_zero_stamped_positions_of_an_impostor_do_not_move_the_vehicle() -> None:
    """The reported attack: system 1 / component 1, time_boot_ms = 0, 1.2 km away."""
    s, _ = flying()
    impostor = Peer()
    for k in range(18):
        s.receive_datagram(impostor.position((1200.0, 0.0, -30.0), 0), IMPOSTOR,
                           2.0 + 0.05 * k)
    assert north(s) < 11.0
    assert s.telemetry is not None and s.telemetry.time_boot_ms == 12_000
    counters = s.counters()
    assert counters["implausible"] == 18  # the jump is refused before the stamp
    assert counters["rejected"]["invalid_values"] == 18


def test_a_zero_stamp_is_no_free_pass_even_near_the_old_position() -> None:
    s, _ = flying()
    s.receive_datagram(Peer().position((10.5, 0.0, -30.0), 0), IMPOSTOR, 2.01)
    assert s.telemetry is not None and s.telemetry.time_boot_ms == 12_000
    assert s.counters()["rejected"]["invalid_values"] == 1


def test_a_wrapped_stamp_half_the_range_ahead_is_refused() -> None:
    s, peer = flying()
    ahead = (12_000 + UINT32_MS // 2 - 1) % UINT32_MS  # "newer" modulo 2^32
    s.receive_datagram(Peer().position((10.2, 0.0, -30.0), ahead), IMPOSTOR, 2.01)
    assert s.telemetry is not None and s.telemetry.time_boot_ms == 12_000
    assert s.counters()["rejected"]["invalid_values"] == 1
    # the genuine stream goes on as if nothing happened
    s.receive_datagram(peer.position((10.1, 0.0, -30.0), 12_020), VEHICLE, 2.02)
    assert s.telemetry.time_boot_ms == 12_020


def test_the_49_day_wrap_and_a_reboot_are_still_accepted() -> None:
    order = StampOrder(UINT32_MS, max_lead_ms=2000, zero_unstamped=False)
    assert order.check(UINT32_MS - 10, 0.0) is None
    assert order.check(10, 0.02) is None  # the genuine wrap: a 20 ms step
    order = StampOrder(UINT32_MS, max_lead_ms=2000, zero_unstamped=False)
    assert order.check(3_600_000, 0.0) is None  # an hour after boot
    # a reboot: a new clock from a small stamp, five consistent samples in a row
    results = [order.check(500 + 20 * i, 1.0 + 0.02 * i) for i in range(5)]
    assert results[:4] == ["timestamp went backwards"] * 4 and results[4] is None
    assert order.last_ms == 580


def test_an_impossible_jump_is_refused_and_counted_then_the_vehicle_recovers() -> None:
    s, peer = flying()
    s.receive_datagram(peer.position((400.0, 0.0, -30.0), 12_020), VEHICLE, 2.02)
    assert north(s) < 11.0 and s.counters()["implausible"] == 1
    # a real estimator jump of 100 m is accepted once time allows it (60 m/s + 25 m)
    s.receive_datagram(peer.position((110.0, 0.0, -30.0), 13_500), VEHICLE, 3.5)
    assert north(s) == 110.0


def test_one_spoofed_heartbeat_does_not_change_the_mode() -> None:
    s, peer = flying()
    s.receive_datagram(Peer().heartbeat(PX4_HOLD), IMPOSTOR, 2.3)
    assert s.status(2.3).mode == "offboard"
    s.receive_datagram(peer.heartbeat(PX4_OFFBOARD), VEHICLE, 3.0)  # the genuine one
    s.receive_datagram(Peer().heartbeat(PX4_HOLD), IMPOSTOR, 3.3)
    s.receive_datagram(Peer().heartbeat(PX4_HOLD), IMPOSTOR, 3.31)  # a burst of two
    assert s.status(3.4).mode == "offboard"


def test_a_mode_seen_in_two_heartbeats_is_taken() -> None:
    s, peer = flying()
    s.receive_datagram(peer.heartbeat(PX4_POSCTL), VEHICLE, 1.0)
    assert s.mode == "offboard"
    s.receive_datagram(peer.heartbeat(PX4_POSCTL), VEHICLE, 2.0)
    assert s.mode == "POSCTL"


def test_a_requested_and_acknowledged_mode_is_taken_at_once() -> None:
    s, peer = flying()
    s.set_mode("hold", now_s=2.0)
    s.receive_datagram(peer.ack(mavlink2.MAV_CMD_DO_SET_MODE), VEHICLE, 2.05)
    s.receive_datagram(peer.heartbeat(PX4_HOLD), VEHICLE, 2.1)
    assert s.mode == "hold"
    # the heartbeat may come before the ACK: the ACK then confirms it
    s.set_mode("offboard", now_s=2.2)
    s.receive_datagram(peer.heartbeat(PX4_OFFBOARD), VEHICLE, 2.3)
    assert s.mode == "hold"
    s.receive_datagram(peer.ack(mavlink2.MAV_CMD_DO_SET_MODE), VEHICLE, 2.35)
    assert s.mode == "offboard"


def test_only_accepted_packets_are_handed_back_for_the_log() -> None:
    signer = Signer(KEY)
    s = MavlinkSession(signer=signer)
    genuine = Peer(signer=Signer(KEY, link_id=3))
    hb = genuine.heartbeat()
    assert s.receive_datagram(hb, VEHICLE, 0.0) == [hb]
    flood = b"\xfd" + bytes(60_000)  # garbage
    assert s.receive_datagram(flood, IMPOSTOR, 0.1) == []
    assert s.receive_datagram(hb * 1000, IMPOSTOR, 0.1) == []  # 60 kB, refused unparsed
    assert s.counters()["rejected"]["malformed"] == 2
    unsigned = Peer().position((0.0, 0.0, -30.0), 1000)
    assert s.receive_datagram(unsigned * 100, IMPOSTOR, 0.2) == []
    assert s.counters()["rejected"]["unsigned"] == 100
    pos = genuine.position((0.0, 0.0, -30.0), 1000)
    assert s.receive_datagram(pos + pos, VEHICLE, 0.3) == [pos]  # the repeat is gated
    np.testing.assert_allclose(s.telemetry.p_ned_m if s.telemetry else [], [0, 0, -30])


def requests_sent(s: MavlinkSession, now_s: float) -> list[float]:
    """p1 of the MAV_CMD_REQUEST_MESSAGE commands the session sends now."""
    rx = mavlink2.MAVLink(None)
    out = []
    for data, _ in s.datagrams_to_send(now_s):
        for m in rx.parse_buffer(data) or []:
            if m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
                out.append(m.param1)
    return out


def test_a_pilots_mode_is_confirmed_by_the_answer_to_a_heartbeat_request() -> None:
    s, peer = flying()
    requests_sent(s, 2.0)
    s.receive_datagram(peer.heartbeat(PX4_POSCTL), VEHICLE, 2.0)
    assert requests_sent(s, 2.0) == [float(mavlink2.MAVLINK_MSG_ID_HEARTBEAT)]
    assert s.mode == "offboard"
    s.receive_datagram(peer.ack(mavlink2.MAV_CMD_REQUEST_MESSAGE), VEHICLE, 2.01)
    s.receive_datagram(peer.heartbeat(PX4_POSCTL), VEHICLE, 2.02)  # the requested one
    assert s.mode == "POSCTL"


def test_the_autopilots_answer_cancels_a_burst_of_spoofed_heartbeats() -> None:
    s, peer = flying()
    requests_sent(s, 2.0)
    for k in range(5):  # a burst, all before the autopilot answers
        s.receive_datagram(Peer().heartbeat(PX4_HOLD), IMPOSTOR, 2.0 + 0.001 * k)
    assert requests_sent(s, 2.01) == [0.0]  # one request for the burst
    assert s.mode == "offboard"
    s.receive_datagram(peer.ack(mavlink2.MAV_CMD_REQUEST_MESSAGE), VEHICLE, 2.02)
    s.receive_datagram(peer.heartbeat(PX4_OFFBOARD), VEHICLE, 2.03)  # the truth
    s.receive_datagram(Peer().heartbeat(PX4_HOLD), IMPOSTOR, 2.04)
    s.receive_datagram(Peer().heartbeat(PX4_HOLD), IMPOSTOR, 2.05)
    assert s.mode == "offboard"


def test_a_clock_that_jumped_ahead_is_adopted_after_a_second_of_consistent_samples() -> None:
    order = StampOrder(UINT32_MS, max_lead_ms=2000, zero_unstamped=False)
    assert order.check(10_000, 0.0) is None
    # 5 s ahead of what the arrival clock allows, then running on consistently
    results = [order.check(15_020 + 20 * i, 0.02 + 0.02 * i) for i in range(60)]
    assert results[0] == "timestamp jumped ahead"
    adopted = results.index(None)
    assert 49 <= adopted <= 51  # after RESTART_SPAN_S (1 s) of them, not before
    assert all(r is None for r in results[adopted:]) and order.last_ms == 15_020 + 20 * 59


def test_a_burst_ahead_between_genuine_samples_never_moves_the_reference() -> None:
    order = StampOrder(UINT32_MS, max_lead_ms=2000, zero_unstamped=False)
    for k in range(200):  # 4 s of a genuine 50 Hz stream, a forged burst after each
        t = 0.02 * k
        assert order.check(10_000 + 20 * k, t) is None
        for j in range(10):
            assert order.check(900_000 + 200 * k + j, t + 0.001 * j) is not None
    assert order.last_ms == 10_000 + 20 * 199


def test_a_spoofed_disarmed_heartbeat_is_not_taken_and_does_not_divert_replies() -> None:
    s, peer = flying()
    hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, PX4, CUSTOM,
                                            PX4_OFFBOARD, mavlink2.MAV_STATE_ACTIVE, 3)
    s.receive_datagram(Peer().pack(hb), IMPOSTOR, 2.1)  # disarmed, from elsewhere
    assert s.armed and s.vehicle_addr == VEHICLE
    s.send_velocity_ned([0.0, 0.0, 0.0], now_s=2.12)
    assert {addr for _, addr in s.datagrams_to_send(2.12)} == {VEHICLE}
    # the companion's own disarm, acknowledged: taken at the first heartbeat
    s.disarm(now_s=2.2)
    s.receive_datagram(peer.ack(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM), VEHICLE, 2.25)
    s.receive_datagram(peer.pack(hb), VEHICLE, 2.3)
    assert not s.armed
