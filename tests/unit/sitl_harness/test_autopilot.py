"""The sans-I/O autopilot core on a virtual clock (no sockets); docs/spec/mavlink-notes.md rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.sitl import NAN, Rig, make_autopilot
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.frames import ned_to_enu
from guidance.geodesy import GeodeticOrigin
from guidance.limits import RateLimits
from sitl_harness.autopilot import (
    ACCEPTED,
    DENIED,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    AutopilotConfig,
    SimulatedAutopilot,
)
from sitl_harness.models.vehicle import VehicleState

DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
LAND = mavlink.MAV_CMD_NAV_LAND
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
PX4_CUSTOM = {"OFFBOARD": 393216, "LOITER": 50593792, "TAKEOFF": 33816576,
              "LAND": 100925440}  # docs/spec/mavlink-notes.md "Modes"
APM_CUSTOM = {"GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17}
MASK_VEL, MASK_VEL_YAW, MASK_POS = 3527, 2503, 3576
MASK_VEL_YAW_RATE = 3527 - 2048


def stream(rig: Rig, seconds: float, rate_hz: float = 20.0, **sp) -> None:
    rig.run(seconds, each=lambda r: r.setpoint(**sp), every_s=1.0 / rate_hz)


def to_offboard(rig: Rig, **sp) -> None:
    """Stream 1.2 s of setpoints, then switch: OFFBOARD (PX4) or GUIDED (ArduPilot)."""
    if rig.ap.dialect == "px4":
        stream(rig, 1.2, **sp)
        assert rig.command(DO_SET_MODE, CUSTOM, 6, 0) == ACCEPTED
    else:
        assert rig.command(DO_SET_MODE, CUSTOM, 4) == ACCEPTED
        rig.setpoint(**sp)


def last(rig: Rig, kind: str):
    msgs = rig.of_type(kind)
    assert msgs, kind
    return msgs[-1]


# ------------------------------------------------------------------ heartbeat and modes
@pytest.mark.parametrize(("dialect", "autopilot", "hold"), [
    ("px4", mavlink.MAV_AUTOPILOT_PX4, PX4_CUSTOM["LOITER"]),
    ("ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, APM_CUSTOM["LOITER"]),
])
def test_heartbeat_encoding_per_dialect(rig_factory, dialect, autopilot, hold):
    air = rig_factory(dialect, "air")
    hb = last(air, "HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode) == (mavlink.MAV_TYPE_QUADROTOR, autopilot, hold)
    assert hb.base_mode & CUSTOM and hb.base_mode & ARMED
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    assert air.ap.mode == "LOITER" and air.ap.armed
    ground = rig_factory(dialect, "ground")
    hb = last(ground, "HEARTBEAT")
    assert hb.base_mode & CUSTOM and not hb.base_mode & ARMED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert ground.ap.position_enu[2] == 0.0 and ground.ap.landed_state == "on_ground"


def test_heartbeat_at_1_hz_and_at_once_after_an_arm(rig_factory):
    rig = rig_factory("px4", "ground")
    rig.run(10.0)
    assert len(rig.of_type("HEARTBEAT")) in (10, 11)
    rig.run(0.35)
    replies = [m.get_type() for m in [*rig.send(mavlink.MAVLink_command_long_message(
        1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))]]
    assert replies == ["COMMAND_ACK", "HEARTBEAT"]
    assert last(rig, "HEARTBEAT").base_mode & ARMED
    t = rig.now
    rig.run(0.99)
    assert not rig.of_type("HEARTBEAT", since=t)  # the next periodic one is 1 s later
    rig.run(0.02)
    assert len(rig.of_type("HEARTBEAT", since=t)) == 1


@pytest.mark.parametrize(("name", "main", "sub"), [("LAND", 4, 6), ("TAKEOFF", 4, 2),
                                                   ("LOITER", 4, 3), ("OFFBOARD", 6, 0)])
def test_px4_mode_encodings(rig_factory, name, main, sub):
    rig = rig_factory("px4", "air")
    if name == "LOITER":
        assert rig.command(DO_SET_MODE, CUSTOM, 4, 6) == ACCEPTED  # leave hold first
    if name == "OFFBOARD":
        stream(rig, 1.2)
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, main, sub) == ACCEPTED
    assert rig.ap.mode == name
    assert last(rig, "HEARTBEAT").custom_mode == PX4_CUSTOM[name]


@pytest.mark.parametrize("name", list(APM_CUSTOM))
def test_ardupilot_mode_encodings(rig_factory, name):
    rig = rig_factory("ardupilot", "air")
    if name == "LOITER":
        assert rig.command(DO_SET_MODE, CUSTOM, 17) == ACCEPTED
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, APM_CUSTOM[name]) == ACCEPTED
    assert rig.ap.mode == name
    assert last(rig, "HEARTBEAT").custom_mode == APM_CUSTOM[name]


def test_mode_requests_that_cannot_be_honoured(rig_factory):
    rig = rig_factory("px4", "air")
    assert rig.command(DO_SET_MODE, CUSTOM, 3, 0) == DENIED  # POSCTL: known, not simulated
    assert rig.command(DO_SET_MODE, CUSTOM, 42, 0) == UNSUPPORTED  # no such PX4 mode
    assert rig.command(DO_SET_MODE, 0, 4, 6) == UNSUPPORTED  # base mode only
    apm = rig_factory("ardupilot", "air")
    assert apm.command(DO_SET_MODE, CUSTOM, 0) == DENIED  # STABILIZE
    assert apm.command(DO_SET_MODE, CUSTOM, 99) == UNSUPPORTED
    assert rig.ap.mode == "LOITER" and apm.ap.mode == "LOITER"


def test_ardupilot_set_mode_message_is_acknowledged(rig_factory):
    rig = rig_factory("ardupilot", "air")
    replies = rig.send(mavlink.MAVLink_set_mode_message(1, CUSTOM, 4))
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(mavlink.MAVLINK_MSG_ID_SET_MODE, ACCEPTED)]
    assert rig.ap.mode == "GUIDED"


# ------------------------------------------------------------------ arm, take-off, land
def test_px4_arm_takeoff_to_mis_takeoff_alt_then_land_and_auto_disarm(rig_factory):
    rig = rig_factory("px4", "ground")
    replies = rig.send(mavlink.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 4.0, 9))
    echo = [m for m in replies if m.get_type() == "PARAM_VALUE"]
    assert [(e.param_id, e.param_value) for e in echo] == [("MIS_TAKEOFF_ALT", 4.0)]
    assert rig.command(TAKEOFF, *[NAN] * 7) == DENIED  # not armed yet
    assert rig.command(ARM, 1) == ACCEPTED and rig.ap.armed
    assert rig.command(TAKEOFF, *[NAN] * 7) == ACCEPTED
    assert rig.ap.mode == "TAKEOFF"
    rig.run(1.5)
    assert rig.ap.landed_state == "takeoff"
    assert rig.ap.velocity_enu[2] == pytest.approx(1.5, rel=0.02)  # MPC_TKO_SPEED
    rig.run_until(lambda ap: ap.mode == "LOITER", 10.0)
    assert rig.ap.position_enu[2] == pytest.approx(4.0, abs=0.15)
    rig.run(1.0)
    assert last(rig, "EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    assert rig.command(ARM, 0) == DENIED  # not landed
    assert rig.command(LAND) == ACCEPTED and rig.ap.mode == "LAND"
    rig.run(2.0)
    assert rig.ap.velocity_enu[2] == pytest.approx(-0.7, rel=0.02)  # MPC_LAND_SPEED
    assert rig.ap.landed_state == "landing"
    t_ground = rig.run_until(lambda ap: ap.landed_state == "on_ground", 10.0)
    t_disarm = rig.run_until(lambda ap: not ap.armed, 5.0)
    assert t_disarm - t_ground == pytest.approx(2.0, abs=0.05)  # COM_DISARM_LAND
    assert rig.ap.position_enu[2] == 0.0
    assert not last(rig, "HEARTBEAT").base_mode & ARMED


def test_ardupilot_takeoff_needs_guided_and_uses_param7(rig_factory):
    rig = rig_factory("ardupilot", "ground")
    assert rig.command(ARM, 1) == ACCEPTED
    assert rig.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == DENIED  # in LOITER
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 4) == ACCEPTED
    assert rig.command(TAKEOFF, 0, 0, 0, 0, 0, 0, NAN) == DENIED  # no altitude
    assert rig.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == ACCEPTED
    rig.run_until(lambda ap: ap.landed_state == "in_air", 10.0)
    assert rig.ap.position_enu[2] == pytest.approx(3.0, abs=0.15)
    assert rig.ap.mode == "GUIDED"


def test_forced_disarm_in_the_air_drops_the_vehicle(rig_factory):
    rig = rig_factory("px4", "air")
    assert rig.command(ARM, 0) == DENIED
    assert any(b"not landed" in m.text.encode() for m in rig.of_type("STATUSTEXT"))
    assert rig.command(ARM, 0, 21196) == ACCEPTED
    rig.run(1.0)
    assert rig.ap.velocity_enu[2] == pytest.approx(-9.80665, rel=0.01)
    rig.run_until(lambda ap: ap.landed_state == "on_ground", 5.0)


def test_rtl_returns_home_and_lands(rig_factory):
    rig = rig_factory("ardupilot", "air", p=(30.0, 40.0, 20.0))
    to_offboard(rig, p_ned=(60.0, 50.0, -20.0), mask=MASK_POS)
    rig.run(12.0)
    assert rig.ap.position_enu == pytest.approx([50.0, 60.0, 20.0], abs=0.2)
    assert rig.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ACCEPTED
    rig.run_until(lambda ap: not ap.armed, 60.0)
    assert rig.ap.position_enu == pytest.approx([30.0, 40.0, 0.0], abs=1.0)


# ------------------------------------------------------------------ command retries
def test_a_retried_arm_is_acknowledged_each_time_and_acted_on_once(rig_factory):
    rig = rig_factory("px4", "ground")
    results = []
    for _ in range(4):  # a client's retries, 0.5 s apart (docs/spec/mavlink-notes.md "Modes")
        results.append(rig.command(ARM, 1))
        rig.run(0.5)
    assert results == [ACCEPTED] * 4
    c = rig.ap.counters
    assert c["commands_deduplicated"] == 3 and c["state_changes"] == 1
    assert c["commands_acked"] == 4


def test_a_new_command_between_retries_is_not_a_retry(rig_factory):
    rig = rig_factory("px4", "ground")
    assert rig.command(ARM, 1) == ACCEPTED
    rig.run(0.3)
    assert rig.command(ARM, 0) == ACCEPTED and not rig.ap.armed
    rig.run(0.3)
    assert rig.command(ARM, 0) == ACCEPTED  # retry of the disarm: not acted on again
    rig.run(0.3)
    assert rig.command(ARM, 1) == ACCEPTED and rig.ap.armed  # same params as 0.9 s ago
    c = rig.ap.counters
    assert c["state_changes"] == 3 and c["commands_deduplicated"] == 1


def test_the_same_request_after_an_autonomous_change_acts_again(rig_factory):
    rig = Rig(make_autopilot("px4", "air", retry_window_s=10.0))
    stream(rig, 1.2)
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == ACCEPTED
    rig.run(1.2)  # no setpoints: failsafe to hold
    assert rig.ap.mode == "LOITER"
    stream(rig, 1.2)
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == ACCEPTED
    assert rig.ap.mode == "OFFBOARD" and rig.ap.counters["commands_deduplicated"] == 0


def test_a_rejected_command_is_evaluated_again_on_retry(rig_factory):
    rig = rig_factory("px4", "air")
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == TEMPORARILY_REJECTED
    stream(rig, 1.2)
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == ACCEPTED
    assert rig.ap.mode == "OFFBOARD"


def test_every_command_long_gets_one_ack_and_unknown_ones_unsupported(rig_factory):
    rig = rig_factory("px4", "air")
    assert rig.command(mavlink.MAV_CMD_DO_SET_ROI_LOCATION, 1, 2, 3) == UNSUPPORTED
    assert rig.command(ARM, 0.5) == DENIED  # neither arm nor disarm
    assert rig.command(ARM, 1, target=(7, 1)) is None  # another system's command
    assert rig.ap.counters["not_for_us"] == 1
    assert rig.ap.counters["commands_acked"] == 2


def test_command_int_is_accepted_like_command_long(rig_factory):
    rig = rig_factory("ardupilot", "ground")
    assert rig.command(ARM, 1) == ACCEPTED
    replies = rig.send(mavlink.MAVLink_command_int_message(
        1, 1, 0, DO_SET_MODE, 0, 0, CUSTOM | ARMED, 4, 0, 0, 0, 0, 0.0))
    assert [m.result for m in replies if m.get_type() == "COMMAND_ACK"] == [ACCEPTED]
    replies = rig.send(mavlink.MAVLink_command_int_message(
        1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0, 2.0))
    assert [m.result for m in replies if m.get_type() == "COMMAND_ACK"] == [ACCEPTED]
    rig.run_until(lambda ap: ap.landed_state == "in_air", 10.0)
    assert rig.ap.position_enu[2] == pytest.approx(2.0, abs=0.15)


# ------------------------------------------------------------------ offboard rules
def test_px4_refuses_offboard_without_a_setpoint_stream(rig_factory):
    rig = rig_factory("px4", "air")
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == TEMPORARILY_REJECTED
    assert rig.of_type("STATUSTEXT")
    stream(rig, 0.5)  # too short
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == TEMPORARILY_REJECTED
    stream(rig, 3.0, rate_hz=1.0)  # too slow (docs/spec/mavlink-notes.md: more than 2 Hz)
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == TEMPORARILY_REJECTED
    stream(rig, 1.2)
    rig.run(0.6)  # ... and stopped again
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == TEMPORARILY_REJECTED
    assert rig.ap.mode == "LOITER" and rig.ap.engaged_at_s is None
    stream(rig, 1.2)
    t = rig.now
    replies = rig.send(mavlink.MAVLink_command_long_message(
        1, 1, DO_SET_MODE, 0, CUSTOM | ARMED, 6, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in replies] == ["COMMAND_ACK", "HEARTBEAT"]
    assert replies[0].result == ACCEPTED and replies[1].custom_mode == PX4_CUSTOM["OFFBOARD"]
    assert rig.ap.engaged_at_s == t


def test_px4_accepts_offboard_after_a_fast_stream(rig_factory):
    rig = rig_factory("px4", "air", wire=False)
    stream(rig, 1.0, rate_hz=100.0)
    assert rig.command(DO_SET_MODE, CUSTOM | ARMED, 6, 0) == ACCEPTED


def test_px4_leaves_offboard_for_hold_after_1_s_without_setpoints(rig_factory):
    rig = rig_factory("px4", "air")
    to_offboard(rig, v_ned=(3.0, 0.0, 0.0))
    stream(rig, 2.0, v_ned=(3.0, 0.0, 0.0))
    t_last = rig.now
    rig.run(0.95)
    assert rig.ap.mode == "OFFBOARD"
    rig.run(0.1)
    assert rig.ap.mode == "LOITER"
    texts = [m.text for m in rig.of_type("STATUSTEXT", since=t_last)]
    assert any("offboard" in t.lower() for t in texts)
    assert last(rig, "HEARTBEAT").custom_mode == PX4_CUSTOM["LOITER"]
    rig.run(3.0)
    assert np.linalg.norm(rig.ap.velocity_enu) < 0.01  # hold brakes to zero
    assert rig.ap.counters["offboard_loss_failsafes"] == 1


def test_ardupilot_guided_stops_after_guid_timeout_and_stays_guided(rig_factory):
    rig = rig_factory("ardupilot", "air")
    rig.setpoint(v_ned=(3.0, 0.0, 0.0))
    assert rig.ap.counters["setpoints_ignored"] == 1  # not in GUIDED yet
    rig.run(1.0)
    assert np.linalg.norm(rig.ap.velocity_enu) < 1e-6
    to_offboard(rig, v_ned=(3.0, 0.0, 0.0))  # one setpoint, then silence
    t0 = rig.now
    rig.run(2.95)
    assert rig.ap.velocity_ned[0] == pytest.approx(3.0, rel=1e-3)
    rig.run(0.1)
    assert rig.ap.velocity_ned[0] < 2.9  # braking after GUID_TIMEOUT (3 s)
    rig.run(2.5)
    assert np.linalg.norm(rig.ap.velocity_enu) < 0.01
    assert rig.ap.mode == "GUIDED" and rig.ap.counters["guided_timeouts"] == 1
    assert rig.ap.engaged_at_s == t0


# ------------------------------------------------------------------ following setpoints
@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_velocity_setpoint_followed_with_the_time_constant(rig_factory, dialect):
    tau, v = 0.3, 2.0
    rig = rig_factory(dialect, "air")
    to_offboard(rig, v_ned=(v, 0.0, 0.0))
    p0, t0 = rig.ap.position_ned, rig.now
    stream(rig, 2.0, v_ned=(v, 0.0, 0.0))
    T = rig.now - t0
    expected_v = v * (1 - math.exp(-T / tau))  # first order, 6.7 m/s^2 < 8 at first
    expected_x = v * (T - tau * (1 - math.exp(-T / tau)))
    assert rig.ap.velocity_ned == pytest.approx([expected_v, 0, 0], abs=1e-6)
    assert rig.ap.position_ned - p0 == pytest.approx([expected_x, 0, 0], abs=2e-3)
    assert last(rig, "LOCAL_POSITION_NED").vx == pytest.approx(expected_v, abs=1e-3)


def test_acceleration_limit_and_mission_speed_limit(rig_factory):
    rig = rig_factory("px4", "air")
    to_offboard(rig, v_ned=(10.0, 0.0, 0.0))
    stream(rig, 0.5, v_ned=(10.0, 0.0, 0.0))
    assert rig.ap.velocity_ned[0] == pytest.approx(4.0, abs=0.02)  # 8 m/s^2 for 0.5 s
    slow = rig_factory("px4", "air", limits=RateLimits(0.0, 3.0))
    to_offboard(slow, v_ned=(0.0, 5.0, 0.0))
    stream(slow, 5.0, v_ned=(0.0, 5.0, 0.0))
    assert np.linalg.norm(slow.ap.velocity_enu) == pytest.approx(3.0, rel=1e-3)


def test_mask_2503_yaw_is_honoured_and_3527_faces_the_velocity(rig_factory):
    east = (0.0, 2.0, 0.0)
    rig = rig_factory("px4", "air", heading=math.pi / 2)  # ENU north: NED yaw 0
    assert rig.ap.yaw_rad == pytest.approx(0.0, abs=1e-12)
    to_offboard(rig, v_ned=east, yaw=-0.5, mask=MASK_VEL_YAW)
    stream(rig, 2.0, v_ned=east, yaw=-0.5, mask=MASK_VEL_YAW)
    assert last(rig, "ATTITUDE").yaw == pytest.approx(-0.5, abs=1e-6)
    stream(rig, 2.0, v_ned=east, mask=MASK_VEL)  # yaw ignored: face the velocity
    assert last(rig, "ATTITUDE").yaw == pytest.approx(math.pi / 2, abs=1e-6)
    yaw0 = rig.ap.yaw_rad
    stream(rig, 1.0, v_ned=east, yaw_rate=0.5, mask=MASK_VEL_YAW_RATE)
    assert rig.ap.yaw_rad - yaw0 == pytest.approx(0.5, abs=0.03)


def test_position_and_body_frame_setpoints(rig_factory):
    rig = rig_factory("px4", "air")
    target = (10.0, -5.0, -25.0)
    to_offboard(rig, p_ned=target, mask=MASK_POS)
    stream(rig, 20.0, p_ned=target, mask=MASK_POS)
    assert rig.ap.position_enu == pytest.approx(ned_to_enu(np.array(target)), abs=0.05)
    body = rig_factory("px4", "air", heading=0.0)  # ENU east: NED yaw pi/2
    to_offboard(body, v_ned=(2.0, 0.0, 0.0), frame=mavlink.MAV_FRAME_BODY_NED)
    stream(body, 2.0, v_ned=(2.0, 0.0, 0.0), frame=mavlink.MAV_FRAME_BODY_NED)
    v = body.ap.velocity_enu  # forward is east
    assert v[0] > 1.8 and abs(v[1]) < 1e-6


@pytest.mark.parametrize(("kw", "why"), [
    ({"mask": 3527 | 8}, "part of the velocity vector"),
    ({"mask": 7 + 56 + 1024 + 2048}, "acceleration only"),
    ({"frame": mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}, "global frame"),
    ({"v_ned": (NAN, 0.0, 0.0)}, "NaN velocity"),
    ({"mask": MASK_POS, "frame": mavlink.MAV_FRAME_BODY_NED}, "body-frame position"),
    ({"mask": MASK_VEL_YAW, "yaw": math.inf}, "infinite yaw"),
])
def test_setpoints_that_cannot_be_honoured_are_rejected(rig_factory, kw, why):
    rig = rig_factory("px4", "air")
    rig.setpoint(**kw)
    c = rig.ap.counters
    assert c["setpoints_rejected"] == 1 and c["setpoints_received"] == 0, why
    assert c["rejected"] == 1


# ------------------------------------------------------------------ telemetry
def test_telemetry_rates_and_set_message_interval(rig_factory):
    rig = rig_factory("px4", "air", wire=False)
    t = rig.now
    rig.run(2.0)
    assert len(rig.of_type("LOCAL_POSITION_NED", since=t)) >= 100  # >= 50 Hz
    lpn = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 100_000) == ACCEPTED
    t = rig.now
    rig.run(2.0)
    assert len(rig.of_type("LOCAL_POSITION_NED", since=t)) in (20, 21)
    assert rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, -1) == ACCEPTED
    t = rig.now
    rig.run(1.0)
    assert not rig.of_type("LOCAL_POSITION_NED", since=t)
    assert rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 0) == ACCEPTED
    assert rig.ap.message_interval_s(lpn) == 0.02
    assert rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == UNSUPPORTED
    replies = rig.send(mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, lpn, 0, 0, 0, 0, 0, 0))
    mi = [m for m in replies if m.get_type() == "MESSAGE_INTERVAL"]
    assert mi and mi[0].interval_us == 20_000


@pytest.mark.parametrize(("msg_id", "kind"), [
    (mavlink.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION"),
    (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION"),
    (mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, "GPS_GLOBAL_ORIGIN"),
])
def test_request_message_is_acknowledged_and_answered(rig_factory, msg_id, kind):
    rig = rig_factory("px4", "air")
    replies = rig.send(mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in replies] == ["COMMAND_ACK", kind]
    assert replies[0].result == ACCEPTED
    retry = rig.send(mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 1, msg_id, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in retry] == ["COMMAND_ACK", kind]  # a read: answered again
    assert rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999) == UNSUPPORTED


def test_telemetry_is_consistent_with_the_state(rig_factory):
    origin = GeodeticOrigin(47.397742, 8.545594, 488.0)
    rig = rig_factory("px4", "air", p=(30.0, 40.0, 20.0), heading=math.pi / 2)
    to_offboard(rig, v_ned=(4.0, 0.0, 0.0))
    rig.run(0.2, each=lambda r: r.setpoint(v_ned=(4.0, 0.0, 0.0)), every_s=0.05)
    lpn, gpi = last(rig, "LOCAL_POSITION_NED"), last(rig, "GLOBAL_POSITION_INT")
    assert lpn.time_boot_ms == gpi.time_boot_ms
    ned = origin.geodetic_to_ned(gpi.lat / 1e7, gpi.lon / 1e7, gpi.alt / 1000)
    assert ned == pytest.approx([lpn.x, lpn.y, lpn.z], abs=0.02)
    assert gpi.relative_alt == pytest.approx(20000, abs=2)
    home = last(rig, "HOME_POSITION")
    assert (home.x, home.y, home.z) == pytest.approx((40.0, 30.0, 0.0))
    assert home.altitude == 488000
    att = last(rig, "ATTITUDE")
    assert att.pitch < -0.05 and abs(att.roll) < 1e-3  # accelerating forward: nose down
    assert last(rig, "SYS_STATUS").onboard_control_sensors_health & (1 << 28)
    assert last(rig, "EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    origin_msg = last(rig, "GPS_GLOBAL_ORIGIN")
    assert (origin_msg.latitude, origin_msg.longitude) == (473977420, 85455940)
    assert last(rig, "GPS_RAW_INT").fix_type == 3
    assert last(rig, "VFR_HUD").groundspeed == pytest.approx(rig.ap.velocity_ned[0], abs=0.05)


def test_parameters_list_read_and_set(rig_factory):
    rig = rig_factory("px4", "air")
    values = rig.send(mavlink.MAVLink_param_request_list_message(1, 1))
    names = [m.param_id for m in values]
    assert "MIS_TAKEOFF_ALT" in names and "COM_OF_LOSS_T" in names
    assert [m.param_index for m in values] == list(range(len(values)))
    assert {m.param_count for m in values} == {len(values)}
    one = rig.send(mavlink.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1))
    assert [(m.param_id, m.param_value) for m in one] == [("COM_OF_LOSS_T", 1.0)]
    bad = rig.send(mavlink.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", -5.0, 9))
    assert [m.param_value for m in bad] == [2.5]  # refused: the old value is echoed
    assert rig.send(mavlink.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, 9)) == []
    assert rig.ap.counters["params_rejected"] == 1


def test_com_of_loss_t_is_live(rig_factory):
    rig = rig_factory("px4", "air")
    rig.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.3, 9))
    to_offboard(rig)
    rig.run(0.25)
    assert rig.ap.mode == "OFFBOARD"
    rig.run(0.1)
    assert rig.ap.mode == "LOITER"


def test_ping_and_timesync_are_answered(rig_factory):
    rig = rig_factory("px4", "air")
    rig.run(0.5)
    [pong] = rig.send(mavlink.MAVLink_ping_message(123456, 42, 0, 0))
    assert (pong.time_usec, pong.seq, pong.target_system, pong.target_component) == (
        123456, 42, 245, 190)
    assert rig.send(mavlink.MAVLink_ping_message(1, 2, 245, 190)) == []  # a reply: no answer
    [ts] = rig.send(mavlink.MAVLink_timesync_message(0, 777))
    assert ts.ts1 == 777 and ts.tc1 == 500_000_000


# ------------------------------------------------------------------ robustness
def test_malformed_and_unknown_input_is_counted_never_raised(rig_factory):
    rig = rig_factory("px4", "air")
    gen = np.random.default_rng(7)
    for _ in range(200):
        rig.ap.receive(mavlink.MAVLink_bad_data(bytearray(gen.bytes(20)), "test"), rig.now)
    rig.ap.receive(object(), rig.now)  # not a MAVLink message at all
    rig.send(mavlink.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    c = rig.ap.counters
    assert c["malformed"] == 201 and c["ignored"] == 1 and c["rejected"] == 201


def test_fuzzed_fields_of_handled_messages_never_raise(rig_factory):
    rig = rig_factory("px4", "air", wire=False)
    gen = np.random.default_rng(2024)
    specials = [NAN, math.inf, -math.inf, 0.0, -1.0, 1e30, 21196.0, 176.0]

    def f():
        return float(gen.choice(specials)) if gen.random() < 0.5 else float(gen.normal(0, 100))

    def i(hi=255):
        return int(gen.integers(0, hi + 1))

    commands = [176, 400, 22, 21, 20, 511, 512, 510, 410, 520, 11]
    for _ in range(300):
        msgs = [
            mavlink.MAVLink_command_long_message(
                1, 1, int(gen.choice([*commands, i(65535)])), i(), *[f() for _ in range(7)]),
            mavlink.MAVLink_command_int_message(
                1, 1, i(20), i(65535), 0, 0, *[f() for _ in range(4)],
                int(gen.integers(-2**31, 2**31)), 0, f()),
            mavlink.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, i(21), i(65535), *[f() for _ in range(11)]),
            mavlink.MAVLink_set_mode_message(1, i(), int(gen.integers(0, 2**32))),
            mavlink.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", f(), i(10)),
            mavlink.MAVLink_param_request_read_message(1, 1, b"x", int(gen.integers(-5, 10))),
        ]
        for m in msgs:
            m._header = mavlink.MAVLink_header(m.id, srcSystem=245, srcComponent=190)
            rig.ap.receive(m, rig.now)
        rig.run(0.02)
    c = rig.ap.counters
    assert c["received"] == 1800 and c["handler_errors"] == 0
    assert c["commands_acked"] > 0 and c["setpoints_received"] + c["setpoints_rejected"] == 300


def test_on_step_hook_sees_every_physics_step():
    seen = []
    state = VehicleState.initial(np.array([0.0, 0.0, 10.0]), 1.0, 0.0, 0.0)
    ap = SimulatedAutopilot(state, AutopilotConfig(),
                            on_step=lambda t, a, b: seen.append((t, a, b)))
    ap.tick(0.0)
    ap.tick(0.1)
    assert len(seen) == 10
    assert all(seen[k][2] is seen[k + 1][1] for k in range(9))
    assert np.diff([t for t, _, _ in seen]) == pytest.approx(np.full(9, 0.01))


def test_tick_work_is_bounded_after_a_long_pause(rig_factory):
    ap = make_autopilot("px4", "air")
    ap.tick(0.0)
    out = ap.tick(100.0)
    assert ap.counters["physics_steps_skipped"] == 10_000 - 50
    assert len([m for m in out if m.get_type() == "LOCAL_POSITION_NED"]) == 1
    assert ap.sim_time_s == pytest.approx(100.0)
