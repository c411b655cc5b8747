"""TargetSession: FOLLOW_TARGET / GLOBAL_POSITION_INT -> ENU measurements.

Expected local positions are computed with pymap3d's ``geodetic2enu`` directly, a path
independent of the session's geodetic -> NED -> ENU conversion.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.events import MessageRejected, TargetMeasured
from companion.mavlink.target_session import TargetSession
from guidance.frames import enu_to_ned
from guidance.geodesy import GeodeticOrigin

ORIGIN = (47.397742, 8.545594, 488.0)
SOURCE = ("127.0.0.1", 14560)
NAN3 = [math.nan] * 3


class Target:
    def __init__(self, system: int = 2) -> None:
        self.tx = mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        data = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        return bytes(data)

    def follow_target(self, lat_e7: int, lon_e7: int, alt_m: float, *, caps: int = 0b111,
                      vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), cov=NAN3,
                      timestamp_ms: int = 1234) -> bytes:
        return self.pack(mavlink2.MAVLink_follow_target_message(
            timestamp_ms, caps, lat_e7, lon_e7, alt_m, list(vel), list(acc),
            [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], list(cov), 0))


def quantized_geodetic(p_enu: np.ndarray) -> tuple[int, int, float]:
    lat, lon, alt = GeodeticOrigin(*ORIGIN).ned_to_geodetic(enu_to_ned(p_enu))
    return round(lat * 1e7), round(lon * 1e7), float(np.float32(alt))


def measurements(s: TargetSession) -> list:
    out = []
    while (e := s.next_event()) is not None:
        if isinstance(e, TargetMeasured):
            out.append(e.measurement)
    return out


def session() -> TargetSession:
    return TargetSession(origin=ORIGIN, target_system_id=2)


def test_follow_target_round_trip_to_enu():
    s, tg = session(), Target()
    p_true = np.array([123.4, -56.7, 89.1])
    lat_e7, lon_e7, alt = quantized_geodetic(p_true)
    s.receive_datagram(tg.follow_target(lat_e7, lon_e7, alt, vel=(1.0, 2.0, -3.0),
                                        acc=(0.5, -0.25, 0.125), cov=(4.0, 9.0, 16.0),
                                        timestamp_ms=98765), SOURCE, 7.5)
    (m,) = measurements(s)
    expected = np.array(pymap3d.geodetic2enu(lat_e7 * 1e-7, lon_e7 * 1e-7, alt, *ORIGIN))
    np.testing.assert_allclose(m.p_enu_m, expected, atol=1e-3)
    # and the quantization of degE7 (~1.1 cm) is all that separates it from the truth
    np.testing.assert_allclose(m.p_enu_m, p_true, atol=0.02)
    np.testing.assert_allclose(m.v_enu_m_s, [2.0, 1.0, 3.0])  # NED (1, 2, -3) -> ENU
    np.testing.assert_allclose(m.a_enu_m_s2, [-0.25, 0.5, -0.125])
    np.testing.assert_allclose(m.position_var_m2, [9.0, 4.0, 16.0])  # axis order E, N, U
    assert (m.arrival_s, m.timestamp_ms, m.source_msg) == (7.5, 98765, "FOLLOW_TARGET")
    assert s.latest is m
    assert s.counters()["received"] == 1


def test_position_bit_clear_is_rejected():
    s, tg = session(), Target()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([10.0, 10.0, 10.0]))
    s.receive_datagram(tg.follow_target(lat_e7, lon_e7, alt, caps=0b110), SOURCE, 1.0)
    assert measurements(s) == [] and s.latest is None
    assert s.counters()["rejected"]["invalid_values"] == 1


def test_wrong_system_id_is_ignored_and_counted():
    s = session()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([10.0, 10.0, 10.0]))
    s.receive_datagram(Target(system=7).follow_target(lat_e7, lon_e7, alt), SOURCE, 1.0)
    assert measurements(s) == [] and s.latest is None
    assert s.counters()["rejected"]["gated"] == 1
    assert s.counters()["received"] == 0


def test_velocity_and_acceleration_only_when_their_bits_are_set():
    s, tg = session(), Target()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([0.0, 0.0, 20.0]))
    s.receive_datagram(tg.follow_target(lat_e7, lon_e7, alt, caps=0b001, vel=NAN3,
                                        acc=NAN3), SOURCE, 1.0)
    (m,) = measurements(s)
    assert m.v_enu_m_s is None and m.a_enu_m_s2 is None and m.position_var_m2 is None


@pytest.mark.parametrize("kwargs", [
    {"vel": (math.nan, 0.0, 0.0)},
    {"acc": (0.0, math.inf, 0.0)},
    {"alt_m": math.nan},
    {"lat_e7": 95 * 10**7},
    {"vel": (600.0, 0.0, 0.0)},
])
def test_nan_or_impossible_values_are_invalid(kwargs):
    s, tg = session(), Target()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([5.0, 5.0, 5.0]))
    args = {"lat_e7": lat_e7, "lon_e7": lon_e7, "alt_m": alt} | kwargs
    s.receive_datagram(tg.follow_target(**args), SOURCE, 1.0)
    assert measurements(s) == []
    assert s.counters()["rejected"]["invalid_values"] == 1


def test_an_impossible_acceleration_loses_only_that_field():
    """The paper's dithering targets report hundreds of m/s^2: the optional, unused
    acceleration is dropped and counted; position and velocity still reach guidance."""
    s, tg = session(), Target()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([5.0, 5.0, 5.0]))
    s.receive_datagram(tg.follow_target(lat_e7, lon_e7, alt, vel=(1.0, 2.0, 0.0),
                                        acc=(450.0, 0.0, 0.0)), SOURCE, 1.0)
    (m,) = measurements(s)
    assert m.a_enu_m_s2 is None and m.v_enu_m_s is not None
    assert s.fields_dropped == 1 and s.counters()["rejected"]["invalid_values"] == 0


def test_nonpositive_covariance_means_unknown_not_invalid():
    s, tg = session(), Target()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([5.0, 5.0, 5.0]))
    s.receive_datagram(tg.follow_target(lat_e7, lon_e7, alt, cov=(1.0, 0.0, 1.0)), SOURCE, 1.0)
    (m,) = measurements(s)
    assert m.position_var_m2 is None


def test_global_position_int_in_cm_per_s_ned():
    s, tg = session(), Target()
    lat_e7, lon_e7, _ = quantized_geodetic(np.array([-40.0, 75.0, 0.0]))
    alt_mm = 530_250  # 42.25 m above the origin
    s.receive_datagram(tg.pack(mavlink2.MAVLink_global_position_int_message(
        4321, lat_e7, lon_e7, alt_mm, 42_250, 150, -250, 100, 0)), SOURCE, 2.0)
    (m,) = measurements(s)
    expected = pymap3d.geodetic2enu(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3, *ORIGIN)
    np.testing.assert_allclose(m.p_enu_m, expected, atol=1e-3)
    np.testing.assert_allclose(m.v_enu_m_s, [-2.5, 1.5, -1.0])
    assert (m.timestamp_ms, m.source_msg, m.a_enu_m_s2) == (4321, "GLOBAL_POSITION_INT", None)


def test_malformed_target_packets_are_counted():
    s, tg = session(), Target()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([5.0, 5.0, 5.0]))
    data = bytearray(tg.follow_target(lat_e7, lon_e7, alt))
    data[20] ^= 0xFF
    s.receive_datagram(bytes(data), SOURCE, 1.0)
    s.receive_datagram(bytes(data[:-4]), SOURCE, 1.1)
    events = []
    while (e := s.next_event()) is not None:
        events.append(e)
    assert [(type(e), e.reason) for e in events] == [(MessageRejected, "malformed")] * 2
    assert s.latest is None
    assert s.counters()["rejected"]["malformed"] == 2


def test_heartbeat_goes_to_the_target_once_heard():
    s, tg = session(), Target()
    (first,) = s.datagrams_to_send(0.0)
    assert first[1] is None
    hb = mavlink2.MAVLink(None).parse_buffer(first[0])[0]
    assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.type) == (
        245, 191, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER)
    s.receive_datagram(tg.pack(mavlink2.MAVLink_heartbeat_message(
        27, 8, 0, 0, 4, 3)), SOURCE, 0.5)
    assert s.datagrams_to_send(0.9) == []
    (second,) = s.datagrams_to_send(1.0)
    assert second[1] == SOURCE
    assert s.get_timer() == pytest.approx(2.0)


def test_bad_target_system_id_is_a_caller_mistake():
    with pytest.raises(ValueError, match="target_system_id"):
        TargetSession(origin=ORIGIN, target_system_id=0)


def test_peer_vehicles_positions_are_kept_apart_from_the_target():
    """With peer_system_ids (a synchronous fleet), GLOBAL_POSITION_INT from a peer
    updates ``peers`` and is never a target measurement; a peer's impossible values
    are counted as invalid; a system that is neither target nor peer stays gated."""
    s = TargetSession(origin=ORIGIN, target_system_id=2, peer_system_ids=(3, 4))
    p = np.array([40.0, -25.0, 60.0])
    lat_e7, lon_e7, alt = quantized_geodetic(p)

    def gpi(system: int, lat: int = lat_e7) -> bytes:
        return Target(system).pack(mavlink2.MAVLink_global_position_int_message(
            5000, lat, lon_e7, int(alt * 1000), 0, 100, 200, -300, 0))

    s.receive_datagram(gpi(3), SOURCE, 2.0)
    assert measurements(s) == [] and s.latest is None
    peer = s.peers[3]
    np.testing.assert_allclose(peer.p_enu_m, p, atol=0.02)
    np.testing.assert_allclose(peer.v_enu_m_s, [2.0, 1.0, 3.0])  # NED cm/s -> ENU m/s
    assert peer.arrival_s == 2.0
    s.receive_datagram(gpi(4, lat=950_000_000), SOURCE, 2.1)  # latitude 95 deg: impossible
    assert 4 not in s.peers and s.counters()["rejected"]["invalid_values"] == 1
    s.receive_datagram(gpi(9), SOURCE, 2.2)
    assert 9 not in s.peers and s.counters()["rejected"]["gated"] == 1
    s.receive_datagram(gpi(2), SOURCE, 2.3)  # the target itself is still the target
    assert len(measurements(s)) == 1 and 2 not in s.peers


def test_a_repeated_or_older_timestamp_never_replaces_a_newer_measurement():
    """Duplicated / reordered datagrams carry old stamps: a repeat is gated, an older
    one invalid; neither becomes a measurement. Unstamped (0) messages pass; a flushed
    burst of stale datagrams is not a restart; a source that restarted (five rising
    stamps in a row, far behind) becomes the new reference."""
    s, tg = session(), Target()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([10.0, 10.0, 10.0]))

    def ft(stamp: int) -> bytes:
        return tg.follow_target(lat_e7, lon_e7, alt, timestamp_ms=stamp)

    s.receive_datagram(ft(50_000), SOURCE, 1.0)
    s.receive_datagram(ft(50_000), SOURCE, 1.1)  # duplicate
    s.receive_datagram(ft(49_900), SOURCE, 1.2)  # reordered
    assert [m.timestamp_ms for m in measurements(s)] == [50_000]
    rej = s.counters()["rejected"]
    assert (rej["gated"], rej["invalid_values"]) == (1, 1)
    s.receive_datagram(ft(50_100), SOURCE, 1.3)
    s.receive_datagram(ft(0), SOURCE, 1.4)  # unstamped
    assert [m.timestamp_ms for m in measurements(s)] == [50_100, 0]
    for i in range(8):  # a delayed burst of old samples, flushed at once: all refused
        s.receive_datagram(ft(49_200 + 100 * i), SOURCE, 1.5)
    assert measurements(s) == []
    for i in range(5):  # the source rebooted: its clock starts again
        s.receive_datagram(ft(10 + i), SOURCE, 2.0 + i)
    got = [m.timestamp_ms for m in measurements(s)]
    assert got == [14], got
    s.receive_datagram(ft(15), SOURCE, 8.0)
    assert [m.timestamp_ms for m in measurements(s)] == [15]


def test_time_boot_ms_wraps_forward_and_clocks_are_per_message():
    """GLOBAL_POSITION_INT's uint32 time_boot_ms wraps after 49.7 days: a step forward,
    not backwards. FOLLOW_TARGET's timestamp is another clock: interleaved, both kept."""
    from companion.mavlink.stamp_order import UINT32_MS, StampOrder

    order = StampOrder(UINT32_MS)
    stamps = [2**32 - 300, 2**32 - 200, 2**32 - 100, 60, 160, 260]
    assert [order.check(x) for x in stamps] == [None] * len(stamps)
    s, tg = session(), Target()
    lat_e7, lon_e7, alt = quantized_geodetic(np.array([10.0, 10.0, 10.0]))
    for i in range(5):
        s.receive_datagram(tg.follow_target(lat_e7, lon_e7, alt,
                                            timestamp_ms=1_700_000_000_000 + 100 * i),
                           SOURCE, 1.0 + i)
        s.receive_datagram(tg.pack(mavlink2.MAVLink_global_position_int_message(
            5000 + 100 * i, lat_e7, lon_e7, int(alt * 1000), 0, 0, 0, 0, 0)), SOURCE, 1.05 + i)
    kinds = [m.source_msg for m in measurements(s)]
    assert kinds.count("FOLLOW_TARGET") == 5 and kinds.count("GLOBAL_POSITION_INT") == 5
