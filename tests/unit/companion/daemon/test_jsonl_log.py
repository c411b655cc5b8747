"""The flight log degrades, never the flight (issue 14): a full disk (/dev/full), a
size bound, a free-space floor, and a write cut short by the file-size limit leave a
file of complete lines with the summary last, counted and told once."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from companion.daemon.jsonl_log import SUMMARY_RESERVE_BYTES, JsonlLog

RECORD = {"t": 0.0, "p_V": [1.0, 2.0, 3.0], "pad": "x" * 200}


def _lines(path: Path) -> list[dict]:
    data = path.read_bytes()
    assert data == b"" or data.endswith(b"\n"), data[-80:]
    return [json.loads(line) for line in data.splitlines()]


def test_a_full_disk_is_counted_and_told_once_and_never_raises(tmp_path):
    path = tmp_path / "flight.jsonl"
    path.symlink_to("/dev/full")  # every write: OSError ENOSPC
    told: list[str] = []
    log = JsonlLog(path, on_degraded=told.append)
    for i in range(200):
        assert log.write({**RECORD, "k": i}, now_s=0.1 * i) is False
    assert log.write_summary({"summary": {}}, now_s=30.0) is False
    log.close()
    c = log.counters()
    # a failed write pauses writing for RETRY_INTERVAL_S: about one try a second
    assert 15 <= c["log_errors"] <= 25, c
    assert c["log_dropped"] == 201 and c["log_bytes"] == 0
    assert len(told) == 1 and "log write failed" in told[0], told


def test_the_size_bound_keeps_room_for_the_summary(tmp_path):
    path = tmp_path / "flight.jsonl"
    max_bytes = SUMMARY_RESERVE_BYTES + 4096
    told: list[str] = []
    log = JsonlLog(path, max_bytes=max_bytes, on_degraded=told.append)
    written = sum(log.write({**RECORD, "k": i}, now_s=0.01 * i) for i in range(100))
    assert 0 < written < 100
    assert log.write_summary({"summary": {"outcome": "intercepted"}}, now_s=2.0)
    log.close()
    lines = _lines(path)
    assert len(lines) == written + 1 and lines[-1] == {"summary": {"outcome": "intercepted"}}
    assert path.stat().st_size <= max_bytes
    assert log.counters()["log_dropped"] == 100 - written
    assert told == [f"log: size bound {max_bytes} B reached"]


def test_below_the_free_space_floor_nothing_but_the_summary_is_written(tmp_path):
    path = tmp_path / "flight.jsonl"
    floor = shutil.disk_usage(tmp_path).free + 2**40  # more than this disk has free
    told: list[str] = []
    log = JsonlLog(path, min_free_bytes=floor, on_degraded=told.append)
    assert not any(log.write({**RECORD, "k": i}, now_s=0.01 * i) for i in range(50))
    assert log.write_summary({"summary": {}}, now_s=1.0)
    log.close()
    assert _lines(path) == [{"summary": {}}]
    assert log.counters()["log_dropped"] == 50 and told == ["log: disk nearly full, logging paused"]


def test_the_floor_is_read_at_a_bounded_rate_and_lifts(tmp_path):
    log = JsonlLog(tmp_path / "flight.jsonl", min_free_bytes=2**62)
    assert not log.write(RECORD, now_s=0.0)
    log.min_free_bytes = 0  # room again: seen at the next check, not before
    assert not log.write(RECORD, now_s=0.5)
    assert log.write(RECORD, now_s=1.0)
    log.close()


_CUT_SHORT = textwrap.dedent("""
    import json, resource, sys
    from companion.daemon.jsonl_log import JsonlLog
    told = []
    log = JsonlLog(sys.argv[1], on_degraded=told.append)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1000, 1000))  # writes past 1000 B fail
    for i in range(20):
        log.write({"k": i, "pad": "x" * 150}, now_s=2.0 * i)  # one try every time
    log.write_summary({"summary": {"outcome": "intercepted"}}, now_s=100.0)
    log.close()
    print(json.dumps({**log.counters(), "told": told}))
""")


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_FSIZE semantics of Linux")
def test_a_write_cut_short_leaves_only_complete_lines(tmp_path):
    """The file-size limit makes the kernel write a line in part (a short write) and
    then refuse: the partial line is cut before the next write and at close."""
    path = tmp_path / "flight.jsonl"
    out = subprocess.run([sys.executable, "-c", _CUT_SHORT, str(path)], capture_output=True,
                         text=True, timeout=60, check=True, cwd=Path(__file__).parents[4],
                         env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[4])})
    c = json.loads(out.stdout)
    assert c["log_errors"] >= 1 and len(c["told"]) == 1, c
    lines = _lines(path)  # every line parses, the file ends with a newline
    # the partial sixth line was cut, and the summary (short) still fitted, last
    assert lines[-1] == {"summary": {"outcome": "intercepted"}}
    assert [r["k"] for r in lines[:-1]] == list(range(5))
    assert path.stat().st_size == c["log_bytes"] <= 1000
