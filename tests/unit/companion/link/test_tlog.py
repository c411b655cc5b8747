"""TlogWriter bounds (issue 14): a size bound, a free-space floor, and write errors
(``/dev/full`` returns ENOSPC without root) that are counted and never raise."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from companion.link.tlog import TLOG_MAX_BYTES, TLOG_MIN_FREE_BYTES, TlogWriter

PACKET = bytes(range(40))
FULL = Path("/dev/full")


def records(path: Path) -> list[bytes]:
    data, out = path.read_bytes(), []
    while data:
        (_stamp,) = struct.unpack(">Q", data[:8])
        out.append(data[8:8 + len(PACKET)])
        data = data[8 + len(PACKET):]
    return out


def test_the_defaults_are_bounded(tmp_path: Path) -> None:
    t = TlogWriter(tmp_path / "a.tlog", 0.0)
    assert (t.max_bytes, t.min_free_bytes) == (TLOG_MAX_BYTES, TLOG_MIN_FREE_BYTES)
    assert 0 < TLOG_MAX_BYTES <= 1 << 30
    t.close()


def test_the_size_bound_stops_writing_and_counts_the_rest(tmp_path: Path) -> None:
    path = tmp_path / "a.tlog"
    t = TlogWriter(path, 0.0, max_bytes=10 * (8 + len(PACKET)))
    for i in range(100):
        t.write(PACKET, 0.01 * i)
    t.close()
    assert path.stat().st_size == 10 * (8 + len(PACKET))
    assert records(path) == [PACKET] * 10
    assert t.dropped == 90 and t.errors == 0 and t.stopped is not None
    assert "size bound" in t.stopped
    assert t.counters() == {"tlog_errors": 0, "tlog_dropped": 90}


def test_the_free_space_floor_stops_writing(tmp_path: Path) -> None:
    path = tmp_path / "a.tlog"
    t = TlogWriter(path, 0.0, min_free_bytes=1 << 62)  # more than any disk has free
    t.write(PACKET, 0.0)
    t.write(PACKET, 5.0)
    t.close()
    assert path.stat().st_size == 0
    assert t.dropped == 2 and t.stopped is not None and "free space" in t.stopped


@pytest.mark.skipif(not FULL.exists(), reason="needs /dev/full")
def test_a_full_disk_is_counted_and_never_raises() -> None:
    t = TlogWriter(FULL, 0.0, min_free_bytes=0)
    for i in range(20_000):  # more than the write buffer: the write itself fails
        t.write(PACKET, 0.001 * i)
    t.flush(30.0)
    t.close()
    assert t.errors == 1 and t.stopped is not None and "write error" in t.stopped
    assert t.dropped > 0
    assert t.counters()["tlog_errors"] == 1


@pytest.mark.skipif(not FULL.exists(), reason="needs /dev/full")
def test_a_failing_flush_and_close_never_raise() -> None:
    t = TlogWriter(FULL, 0.0, min_free_bytes=0)
    t.write(PACKET, 0.0)  # buffered
    t.write(PACKET, 2.0)  # the periodic flush fails
    t.write(PACKET, 2.1)
    t.close()
    assert t.errors == 1 and t.dropped == 1
    u = TlogWriter(FULL, 0.0, min_free_bytes=0)
    u.write(PACKET, 0.0)
    u.close()  # the flush at close fails
    assert u.errors == 1 and u.stopped is not None


def test_bad_bounds_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        TlogWriter(tmp_path / "a.tlog", 0.0, max_bytes=0)
