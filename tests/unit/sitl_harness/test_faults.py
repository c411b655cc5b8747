"""Seeded fault injection: loss, latency and jitter bounds, duplication, corruption."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_harness.faults import FaultConfig, FaultInjector, mavlink_message_id

N = 10_000


def packets(n: int = N) -> list[bytes]:
    mav = mavlink.MAVLink(None, 1, 1)
    out = []
    for i in range(n):
        out.append(mavlink.MAVLink_local_position_ned_message(i, 1.0, 2.0, 3.0, 0, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_a_perfect_link_delivers_everything_at_once():
    inj = FaultInjector(FaultConfig())
    assert inj.process(b"abc", 5.0) == [(5.0, b"abc")]


def test_loss_rate_for_a_seed_is_within_bounds_and_reproducible():
    cfg = FaultConfig(loss=0.2, seed=5)
    inj = FaultInjector(cfg)
    delivered = [inj.process(b"x", i * 0.01) for i in range(N)]
    lost = sum(1 for d in delivered if not d) / N
    assert 0.18 <= lost <= 0.22  # 0.2 +- 5 sigma (sigma = 0.004)
    again = FaultInjector(cfg)
    assert [again.process(b"x", i * 0.01) for i in range(N)] == delivered
    other = FaultInjector(cfg, stream=1)
    assert [other.process(b"x", i * 0.01) for i in range(N)] != delivered
    assert inj.counters.lost == round(lost * N) and inj.counters.packets == N


def test_the_fate_of_each_message_type_does_not_depend_on_interleaving():
    mav = mavlink.MAVLink(None, 1, 1)
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 4, 3).pack(mav)
    pos = packets(1)[0]
    assert (mavlink_message_id(hb), mavlink_message_id(pos)) == (0, 32)
    cfg = FaultConfig(loss=0.3, seed=8)
    gen = np.random.default_rng(1)

    def heartbeat_fates(n_between, classify=mavlink_message_id) -> list[bool]:
        inj = FaultInjector(cfg, classify=classify)
        fates = []
        for n in n_between:
            for _ in range(n):
                inj.process(pos, 0.0)
            fates.append(bool(inj.process(hb, 0.0)))
        return fates

    first, second = (list(gen.integers(0, 60, size=200)) for _ in range(2))
    a, b = heartbeat_fates(first), heartbeat_fates(second)
    assert a == b and 0.2 < 1 - np.mean(a) < 0.4
    # without classes, one stream: the telemetry in between changes the fates
    assert heartbeat_fates(first, None) != heartbeat_fates(second, None)


def test_latency_and_jitter_bounds():
    inj = FaultInjector(FaultConfig(latency_ms=50, jitter_ms=20, seed=1))
    delays = np.array([inj.process(b"x", 10.0)[0][0] - 10.0 for _ in range(N)])
    assert delays.min() >= 0.030 and delays.max() <= 0.070
    assert delays.mean() == pytest.approx(0.050, abs=0.001)
    assert delays.std() == pytest.approx(0.040 / np.sqrt(12), rel=0.05)  # uniform
    fixed = FaultInjector(FaultConfig(latency_ms=25))
    assert fixed.process(b"x", 1.0) == [(1.025, b"x")]
    never_negative = FaultInjector(FaultConfig(latency_ms=5, jitter_ms=20, seed=2))
    d = [never_negative.process(b"x", 0.0)[0][0] for _ in range(2000)]
    assert min(d) == 0.0 and max(d) <= 0.025


def test_duplicates_get_their_own_delay():
    inj = FaultInjector(FaultConfig(duplicate=0.3, latency_ms=10, jitter_ms=5, seed=9))
    out = [inj.process(b"x", 0.0) for _ in range(N)]
    dup = [o for o in out if len(o) == 2]
    assert 0.28 <= len(dup) / N <= 0.32
    assert any(o[0][0] != o[1][0] for o in dup)
    assert inj.counters.delivered == N + len(dup)


def test_corruption_flips_bytes_and_the_crc_catches_it():
    inj = FaultInjector(FaultConfig(corrupt=0.5, seed=3))
    corrupted = 0
    for pkt in packets(2000):
        [(_, data)] = inj.process(pkt, 0.0)
        assert len(data) == len(pkt)
        parser = mavlink.MAVLink(None, 0, 0)  # one parser per datagram, as the shell does
        parser.robust_parsing = True
        decoded = [m for m in parser.parse_buffer(data) or []
                   if m.get_type() == "LOCAL_POSITION_NED"]
        assert bool(decoded) == (data == pkt)  # a flipped byte never decodes
        corrupted += data != pkt
    assert 0.45 <= corrupted / 2000 <= 0.55
    assert inj.counters.corrupted == corrupted


@pytest.mark.parametrize("kw", [{"loss": 1.5}, {"duplicate": -0.1}, {"latency_ms": -1},
                                {"jitter_ms": float("nan")}, {"target_dropouts": ((5, 2),)}])
def test_invalid_configs_are_refused(kw):
    with pytest.raises(ValueError):
        FaultConfig(**kw)


def test_target_dropout_windows():
    cfg = FaultConfig(target_dropouts=((2.0, 3.0),))
    assert [cfg.in_target_dropout(t) for t in (1.9, 2.0, 2.5, 3.0, 3.1)] == [
        False, True, True, True, False]
    assert not cfg.link_faults
