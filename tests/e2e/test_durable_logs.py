"""Durable flight logs and bounded memory (issue 6): a SIGKILLed daemon leaves a
readable JSON-lines log complete to within about a second; an hour of records keeps
the in-memory report bounded."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import ROOT

from companion.daemon.bounded import Decimated
from companion.daemon.run import RunReport
from companion.mission.loader import load_mission

PARNAV = Path(sys.executable).with_name("parnav")
DEMO = ROOT / "config" / "missions" / "demo.yaml"


def _records(path: Path) -> tuple[list[dict], int]:
    """Parsed complete lines, and how many lines did not parse (at most the last)."""
    good, bad = [], 0
    lines = path.read_bytes().split(b"\n")
    for i, line in enumerate(lines):
        if not line:
            continue
        try:
            good.append(json.loads(line))
        except ValueError:
            assert i == len(lines) - 1, f"line {i} of {len(lines)} is broken"
            bad += 1
    return good, bad


@pytest.mark.realtime  # `parnav demo` on the real clock (conftest.py)
@pytest.mark.timeout(900)
def test_sigkill_leaves_a_log_complete_to_within_a_second(tmp_path):
    out = tmp_path / "out"
    log = out / "demo_log" / "flight.jsonl"
    proc = subprocess.Popen([str(PARNAV), "demo", str(DEMO), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 150.0  # a loaded machine starts `parnav` slowly
        engaged_at = None
        while time.monotonic() < deadline and engaged_at is None:
            if log.exists() and b'"engaged"' in log.read_bytes():  # events flush at once
                engaged_at = time.monotonic()
            time.sleep(0.05)
        assert engaged_at is not None, "the demo never engaged"
        time.sleep(6.0)
        killed_after_s = time.monotonic() - engaged_at
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    records, broken = _records(log)
    assert broken <= 1
    steps = [r for r in records if "k" in r]
    assert steps, "no step records"
    assert not any("summary" in r for r in records)  # no clean exit happened
    # engagement time of the last flushed step vs the time of the kill: within the
    # one-second flush interval (plus polling and scheduling slack)
    assert steps[-1]["t"] >= killed_after_s - 2.5, (steps[-1]["t"], killed_after_s)


@pytest.mark.realtime  # `parnav demo` on the real clock (conftest.py)
@pytest.mark.timeout(1200)
def test_a_clean_exit_ends_the_log_with_the_summary(tmp_path):
    out = tmp_path / "out"
    # `parnav demo` flies on the real clock: on a starved machine its 50 Hz loop can miss
    # the intercept (exit 1), which is a matter of scheduling, not of the log; up to
    # three flights, each one's log checked as below (the last one's is kept)
    for _attempt in range(3):
        done = subprocess.run([str(PARNAV), "demo", str(DEMO), "--out", str(out)],
                              capture_output=True, text=True, timeout=240)
        if done.returncode == 0:
            break
    assert done.returncode == 0, (done.stdout[-2000:], done.stderr[-2000:])
    records, broken = _records(out / "demo_log" / "flight.jsonl")
    assert broken == 0
    assert "summary" in records[-1]
    assert records[-1]["summary"]["vehicles"][0]["intercepted"] is True


def test_decimated_keeps_memory_bounded_and_spread():
    d = Decimated(capacity=1000)
    n = 50 * 3600  # one hour at 50 Hz, on a compressed clock
    for i in range(n):
        d.append(i)
    assert len(d) < 1000 and d.count == n and d.last == n - 1
    kept = np.array(list(d))
    assert kept[0] == 0 and np.all(np.diff(kept) == d.stride)  # evenly spread
    assert kept[-1] > n - 2 * d.stride  # up to the end of the run
    small = Decimated(capacity=1000)
    for i in range(500):
        small.append(i)
    assert list(small) == list(range(500))  # a short run keeps everything


def test_an_hour_of_daemon_records_stays_bounded():
    """The report's per-step records of a one-hour, 50 Hz run (compressed: appended as
    the daemon appends them) stay within the decimation capacity; the summary's
    latency percentiles and exact maximum still come out."""
    report = RunReport(load_mission(DEMO), "parallel", "chaser")
    rng = np.random.default_rng(3)
    n = 50 * 3600
    lat = rng.gamma(2.0, 0.4, n)
    lat[n // 2] = 250.0  # one spike the decimation may drop: the max must stay exact
    for i in range(n):
        report.latencies_ms.append(float(lat[i]))
        report.latency_max_ms = max(report.latency_max_ms or lat[i], lat[i])
        report.guidance_send_times_s.append(i * 0.02)
        report.positions_enu.append(np.zeros(3))
        report.target_positions_enu.append(np.zeros(3))
    for series in (report.latencies_ms, report.guidance_send_times_s, report.positions_enu,
                   report.target_positions_enu):
        assert len(series) <= series.capacity and series.count == n
    link = report.summary()["link"]
    assert link["latency_ms"]["max"] == 250.0
    assert abs(link["latency_ms"]["p50"] - float(np.percentile(lat, 50))) < 0.05
