"""The target publisher: FOLLOW_TARGET fields, engagement clock, rate and dropouts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.mission.model import MeasurementSpec
from guidance.frames import ned_to_enu
from guidance.geodesy import GeodeticOrigin
from sitl_harness.models.measurement import MeasurementModel
from sitl_harness.models.target import TargetTrajectory
from sitl_harness.target_publisher import TargetPublisher, TargetPublisherConfig

ORIGIN = GeodeticOrigin(47.397742, 8.545594, 488.0)
# degE7 resolution: 1e-7 deg is 1.11 cm of latitude, 0.75 cm of longitude here
HALF_LSB_M = 0.5 * 1e-7 * math.pi / 180 * 6378137.0 * 1.01


def make(spec: MeasurementSpec | None = None,
         **cfg) -> tuple[TargetPublisher, TargetTrajectory]:
    spec = spec or MeasurementSpec(rate_hz=10)
    traj = TargetTrajectory(np.array([230.0, -140.0, 60.0]), 7.0, 0.05,
                            mu_fn=lambda k, t: 0.12 * np.sin(0.35 * t),
                            varpi_fn=lambda k, t: 2.2 + 0.5 * np.sin(0.3 * t))
    pub = TargetPublisher(traj, MeasurementModel(spec, traj),
                          TargetPublisherConfig(origin=ORIGIN, **cfg))
    return pub, traj


def wire(msgs):
    """Pack as system 2 and parse back: what a client receives."""
    mav, parser = mavlink.MAVLink(None, 2, 1), mavlink.MAVLink(None, 0, 0)
    out = []
    for m in msgs:
        out += parser.parse_buffer(m.pack(mav)) or []
        mav.seq = (mav.seq + 1) % 256
    return out


def run(pub: TargetPublisher, t0: float, t1: float, dt: float = 0.005):
    out = []
    for k in range(round((t1 - t0) / dt) + 1):
        now = t0 + k * dt
        out += [(now, m) for m in wire(pub.tick(now))]
    return out


def decode_enu(ft) -> np.ndarray:
    return ned_to_enu(ORIGIN.geodetic_to_ned(ft.lat / 1e7, ft.lon / 1e7, ft.alt))


def test_follow_target_fields_round_trip_to_local_enu():
    pub, _ = make(MeasurementSpec(rate_hz=10, position_sigma_m=0.7, velocity_sigma_m_s=0.2,
                                   seed=4), target_start="now")
    pub.start(0.0)
    msgs = [(t, m) for t, m in run(pub, 0.0, 5.0) if m.get_type() == "FOLLOW_TARGET"]
    assert len(msgs) == 51
    for t, ft in msgs:
        n = round(t * 10)
        meas = pub.measurement.measure(n)
        assert ft.est_capabilities == 0b111  # position, velocity, acceleration
        assert ft.timestamp == round(n * 100)
        enu = decode_enu(ft)
        # the sent fields decode to the measured point: exactly up to the degE7 grid ...
        assert abs(enu[2] - meas.p_enu_m[2]) < 1e-3
        assert np.abs(enu[:2] - meas.p_enu_m[:2]).max() < HALF_LSB_M
        assert ned_to_enu(np.array(ft.vel)) == pytest.approx(meas.v_enu_m_s, abs=1e-5)
        assert ft.position_cov == pytest.approx([0.49] * 3, rel=1e-6)
        assert list(ft.attitude_q) == [1.0, 0.0, 0.0, 0.0]
    # ... and within 1e-3 m of the point the publisher says it sent
    assert np.abs(decode_enu(msgs[-1][1]) - pub.last_sent_enu_m).max() < 1e-3
    assert msgs[-1][1].get_srcSystem() == 2


def test_acceleration_field_follows_the_manoeuvre():
    pub, _ = make(MeasurementSpec(rate_hz=20), target_start="now")
    pub.start(0.0)
    fts = [m for _, m in run(pub, 0.0, 10.0) if m.get_type() == "FOLLOW_TARGET"]
    acc = np.array([ned_to_enu(np.array(m.acc)) for m in fts])
    speed_change = np.array([np.dot(a, ned_to_enu(np.array(m.vel))) for a, m in
                             zip(acc, fts, strict=True)])
    assert np.abs(speed_change).max() < 0.05  # constant speed: a is normal to v
    assert np.linalg.norm(acc, axis=1).max() > 0.3  # but it turns


def test_target_waits_until_engaged_then_flies_from_t0():
    pub, traj = make()
    pub.start(0.0)
    before = [m for _, m in run(pub, 0.0, 3.0) if m.get_type() == "FOLLOW_TARGET"]
    assert len(before) >= 30 and pub.engaged_at_s is None
    for m in before:
        assert decode_enu(m) == pytest.approx(traj.p_at(0), abs=0.01)
        assert list(m.vel) == [0.0, 0.0, 0.0]
    pub.engage(3.2)
    pub.engage(9.0)  # the first call wins
    after = [(t, m) for t, m in run(pub, 3.2, 8.2) if m.get_type() == "FOLLOW_TARGET"]
    assert pub.engaged_at_s == 3.2
    _, m = after[-1]
    assert decode_enu(m) == pytest.approx(traj.position(5.0), abs=0.01)
    assert m.timestamp == 8200


def test_heartbeat_rate_and_identity():
    pub, _ = make(system_id=7)
    assert pub.tick(0.0) == []  # not started
    pub.start(0.0)
    hbs = [m for _, m in run(pub, 0.0, 10.0) if m.get_type() == "HEARTBEAT"]
    assert len(hbs) == 11
    assert hbs[0].autopilot == mavlink.MAV_AUTOPILOT_INVALID  # not a flight controller
    assert pub.config.system_id == 7  # the shell packs this system's messages with it


def test_mission_and_link_dropouts_silence_the_target_not_the_heartbeat():
    pub, _ = make(MeasurementSpec(rate_hz=10, dropouts_s=((1.0, 2.0),)), target_start="now",
                  dropouts_s=((4.0, 4.5),))
    pub.start(0.0)
    out = run(pub, 0.0, 6.0)
    ft_times = [round(t, 3) for t, m in out if m.get_type() == "FOLLOW_TARGET"]
    assert not [t for t in ft_times if 1.0 <= t <= 2.0 or 4.0 <= t <= 4.5]
    assert 0.9 in ft_times and 2.1 in ft_times and 3.9 in ft_times and 4.6 in ft_times
    assert [round(t) for t, m in out if m.get_type() == "HEARTBEAT"] == [0, 1, 2, 3, 4, 5, 6]
    assert pub.counters["dropout_skipped"] == 11 + 6


def test_global_position_int_option():
    pub, traj = make(message="global_position_int", target_start="now")
    pub.start(0.0)
    gp = [m for _, m in run(pub, 0.0, 2.0) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(gp) == 21
    enu = ned_to_enu(ORIGIN.geodetic_to_ned(gp[-1].lat / 1e7, gp[-1].lon / 1e7,
                                            gp[-1].alt / 1000))
    assert enu == pytest.approx(traj.position(2.0), abs=0.01)
    v = ned_to_enu(np.array([gp[-1].vx, gp[-1].vy, gp[-1].vz]) / 100)
    assert v == pytest.approx(traj.v_at(40), abs=0.01)


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="message"):
        TargetPublisherConfig(message="odometry")
    with pytest.raises(ValueError, match="target_start"):
        TargetPublisherConfig(target_start="later")
