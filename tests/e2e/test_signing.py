"""MAVLink 2 signing (docs/spec/mavlink-notes.md "Message signing"): forged, replayed and unsigned
packets are counted and never used; a signed engagement still intercepts; timestamps
survive a restart; the key never leaks into an output. Real UDP on 127.0.0.1."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from pathlib import Path

import pytest
from helpers.short_engagement import SHORT as SHORT_BASE
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_clock import run_virtual

from companion.cli.run import demo_engagement
from companion.link.interface import LinkTimeout
from companion.link.pymavlink_backend import PymavlinkTargetSource, PymavlinkVehicleLink
from companion.mavlink.session import MavlinkSession
from companion.mavlink.signing import Signer, SigningTimestamps, signing_time
from companion.mavlink.target_session import TargetSession
from companion.mission.loader import parse_mission_text
from companion.mission.model import LinkSpec

# every flight here runs on the lock-step clock (tests/e2e/virtual_clock.py): harness,
# companion and the forging peer share one loop, whatever the machine's load
pytestmark = pytest.mark.timeout(600)  # wall time: a loaded machine runs it slowly
KEY_HEX = "5a" * 8 + "c3" * 8 + "17e9" * 8
KEY = bytes.fromhex(KEY_HEX)
WRONG_KEY = bytes(range(32))

SHORT = SHORT_BASE.replace("name: short\n", "name: short_signed\n") + """link:
  signing_key: "%s"
"""


def signed_mission():
    return parse_mission_text(SHORT % KEY_HEX, "short_signed.yaml")


def _packer(system_id: int, key: bytes | None, tmp: Path | None = None) -> tuple:
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
    signer = None
    if key is not None:
        signer = Signer(key, link_id=3, timestamps=SigningTimestamps(
            None if tmp is None else tmp / "peer_ts"))
        signer.attach(mav)
    return mav, signer


def _follow_target(mav, signer, i: int, lat_offset: int = 0) -> bytes:
    msg = mavlink2.MAVLink_follow_target_message(
        1000 + i, 1, 473977420 + lat_offset, 85455940, 500.0, [1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0)
    if signer is not None:
        signer.before_pack(mav)
    return bytes(msg.pack(mav))


async def _send_all(packets: list[bytes], addr, handled=None) -> None:
    """Send in batches of 20; with ``handled`` (how many the receiver has dealt with,
    counted from the call) wait for each batch, so that no datagram is lost."""
    base = handled() if handled is not None else 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for n, p in enumerate(packets):
            s.sendto(p, addr)
            if n % 20 == 19 or n == len(packets) - 1:
                if handled is None:
                    await asyncio.sleep(0.002)
                else:
                    await _until(lambda n=n: handled() - base >= n + 1)


async def _until(pred, timeout_s: float = 20.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not pred():
            await asyncio.sleep(0.01)


def test_forged_and_replayed_follow_target_never_accepted(tmp_path):
    async def main():
        link = LinkSpec(signing_key=KEY)
        signer = Signer(KEY, link_id=1, timestamps=SigningTimestamps(tmp_path / "ts"))
        src = PymavlinkTargetSource("udpin://127.0.0.1:0", link, signer=signer)
        await src.open()
        addr = src.local_address
        try:
            unsigned, _ = _packer(2, None)
            wrong, wrong_signer = _packer(2, WRONG_KEY)
            forged = [_follow_target(unsigned, None, i, 9999) for i in range(500)]
            forged += [_follow_target(wrong, wrong_signer, i, 9999) for i in range(500)]

            def rejected():
                return src.counters()["rejected"]

            def handled():
                c = src.counters()
                return int(c["received"]) + sum(c["rejected"].values())

            await _send_all(forged, addr, handled)

            await _until(lambda: rejected()["unsigned"] + rejected()["bad_signature"] >= 1000)
            assert src.latest_target() is None and src.session.measurements == 0

            good, good_signer = _packer(2, KEY, tmp_path)
            genuine = [_follow_target(good, good_signer, i) for i in range(1000)]
            await _send_all(genuine, addr, handled)
            await _until(lambda: src.session.measurements >= 1000)
            await _send_all(genuine, addr, handled)  # captured signed packets, sent again
            await _until(lambda: rejected()["replayed"] >= 1000)
            await asyncio.sleep(0.2)
            c = src.counters()
            assert src.session.measurements == 1000
            assert c["rejected"]["unsigned"] == 500
            assert c["rejected"]["bad_signature"] == 500
            assert c["rejected"]["replayed"] == 1000
            assert c["rejected"]["malformed"] == 0 and c["rejected"]["gated"] == 0
            assert c["received"] == 1000
            assert src.latest_target().timestamp_ms == 1000 + 999
        finally:
            await src.close()

    run_virtual(main())


def test_sans_io_signing_checks():
    """Each reason on its own, including a stale new stream (> 60 s behind)."""
    now = [1.7e9]
    session = TargetSession(origin=(47.397742, 8.545594, 488.0), target_system_id=2,
                            signer=Signer(KEY, link_id=1, wall_clock=lambda: now[0]))
    stale_clock = [now[0] - 70.0]
    stale, stale_signer = mavlink2.MAVLink(None, 2, 1), Signer(
        KEY, link_id=7, timestamps=SigningTimestamps(None, wall_clock=lambda: stale_clock[0]))
    stale_signer.attach(stale)
    session.receive_datagram(_follow_target(stale, stale_signer, 0), None, 0.0)
    good, good_signer = _packer(2, KEY)
    pkt = _follow_target(good, good_signer, 1)
    session.receive_datagram(pkt, None, 0.0)
    session.receive_datagram(pkt, None, 0.0)
    flipped = bytearray(pkt)
    flipped[-1] ^= 1
    session.receive_datagram(bytes(flipped), None, 0.0)
    c = session.counters()
    assert c["received"] == 1 and session.measurements == 1
    assert c["rejected"]["replayed"] == 2 and c["rejected"]["bad_signature"] == 1


def test_outgoing_packets_are_signed_and_verify():
    session = MavlinkSession(signer=Signer(KEY))
    (data, _), *_ = session.datagrams_to_send(0.0)
    assert data[2] & mavlink2.MAVLINK_IFLAG_SIGNED
    assert Signer(KEY, link_id=5).check(data) is None
    assert Signer(WRONG_KEY).check(data) == "bad_signature"


def test_timestamps_persist_across_a_restart(tmp_path):
    path = tmp_path / "state" / "signing_ts"
    frozen = [1.7e9]  # a clock that does not move: only persistence keeps order
    first = SigningTimestamps(path, wall_clock=lambda: frozen[0])
    s1 = MavlinkSession(signer=Signer(KEY, timestamps=first))
    for t in range(50):
        s1.send_statustext("x", now_s=float(t))
        s1.datagrams_to_send(float(t))
    s1.close()
    last = first.last
    assert last is not None and int(path.read_text()) >= last
    second = SigningTimestamps(path, wall_clock=lambda: frozen[0])
    s2 = MavlinkSession(signer=Signer(KEY, timestamps=second))
    (data, _), *_ = s2.datagrams_to_send(0.0)
    assert int.from_bytes(data[-12:-6], "little") > last
    # a crash (no close) cannot reuse one either: the periodic save reserves ahead
    third = SigningTimestamps(path, wall_clock=lambda: frozen[0])
    used = [third.next() for _ in range(10)]
    fourth = SigningTimestamps(path, wall_clock=lambda: frozen[0])
    assert fourth.next() > max(used)
    assert signing_time(frozen[0]) <= used[0]


def test_signed_engagement_intercepts(tmp_path):
    async def main():
        return await asyncio.wait_for(demo_engagement(
            signed_mission(), signing_state_path=tmp_path / "ts"), 120)

    report, harness = run_virtual(main())
    assert report.outcome == "intercepted" and report.intercepted
    link = report.summary()["link"]
    assert link["received"] > 100 and link["setpoints_sent"] > 50
    for reason in ("unsigned", "bad_signature", "replayed"):
        assert link["rejected"][reason] == 0
    for wire in harness["links"].values():
        assert wire["signed"] and wire["auth_rejected"] == 0
    assert int((tmp_path / "ts").read_text()) > signing_time(0.0)


def test_key_never_leaks(tmp_path, capfd):
    from companion.cli.main import main as cli_main

    mission_file = tmp_path / "m.yaml"
    mission_file.write_text(SHORT % KEY_HEX)
    log_dir = tmp_path / "log"

    async def engage():
        return await asyncio.wait_for(demo_engagement(
            signed_mission(), log_dir=log_dir, signing_state_path=tmp_path / "ts"), 120)

    report, harness = run_virtual(engage())
    assert report.intercepted
    mission = signed_mission()
    texts = [repr(mission), repr(mission.link), str(report.summary()), str(harness),
             repr(Signer(KEY))]
    assert cli_main(["validate", str(mission_file), "--json"]) == 0
    with contextlib.suppress(SystemExit):
        cli_main(["simulate", str(mission_file), "--json"])
    out, err = capfd.readouterr()
    texts += [out, err]
    blobs = [p.read_bytes() for p in log_dir.rglob("*") if p.is_file()]
    assert blobs
    needles_text = {KEY_HEX, KEY_HEX.upper(), str(KEY), str(list(KEY))}
    for text in texts:
        for needle in needles_text:
            assert needle not in text
    for blob in blobs:
        assert KEY not in blob and KEY_HEX.encode() not in blob
        assert KEY_HEX.upper().encode() not in blob


def test_no_authenticated_vehicle_sends_no_setpoint(tmp_path):
    log_dir = tmp_path / "log"

    async def main(**kw):
        return await asyncio.wait_for(demo_engagement(
            signed_mission(), log_dir=log_dir, signing_state_path=tmp_path / "ts",
            connect_timeout_s=3.0, **kw), 60)

    for kw, counter in (({"harness_unsigned": True}, "unsigned"),
                        ({"harness_signing_key": WRONG_KEY}, "bad_signature")):
        with pytest.raises(LinkTimeout) as err:
            run_virtual(main(**kw))
        text = str(err.value)
        assert "no authenticated heartbeat" in text
        assert KEY_HEX not in text
        n = int(text.split(": ")[-1].split(" unsigned")[0]) if counter == "unsigned" else int(
            text.split(" / ")[1].split(" badly")[0])
        assert n >= 2
        log = (log_dir / "flight.jsonl").read_text()
        assert "connect failed" in log and "no authenticated heartbeat" in log
        assert '"outcome":"connect_failed"' in log and '"setpoints_sent":0' in log


def test_vehicle_link_counts_unsigned_heartbeats():
    """The pymavlink vehicle link on its own: unsigned heartbeats never connect it."""
    async def main():
        link = PymavlinkVehicleLink("udpin://127.0.0.1:0", signer=Signer(KEY))
        await link.open()
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = mavlink2.MAVLink_heartbeat_message(2, 12, 1, 0, 4, 3).pack(mav)
        task = asyncio.create_task(link.connect(1.5))
        await _send_all([bytes(hb)] * 5, link.local_address)
        with pytest.raises(LinkTimeout, match="5 unsigned / 0 badly signed"):
            await task
        assert not link.status.connected
        await link.close()

    run_virtual(main())
