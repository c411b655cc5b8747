"""The run summary carries every link counter the links keep (issue 14): the own-vehicle
plausibility gate's ``implausible`` and the tlog's errors and drops, added up over the
vehicle and the target links, beside the flight log's own."""

from __future__ import annotations

from helpers.paths import ROOT

from companion.daemon.report import RunReport
from companion.daemon.run import _merge_counters
from companion.mission.loader import load_mission


def test_the_summary_adds_up_the_links_implausible_and_tlog_counters():
    vehicle = {"received": 10, "rejected": {"invalid_values": 3}, "implausible": 2,
               "tlog_errors": 1, "tlog_dropped": 40}
    target = {"received": 5, "rejected": {"unsigned": 7}, "tlog_dropped": 2}
    report = RunReport(load_mission(ROOT / "config/missions/demo.yaml"), "parallel", "chaser")
    report.counters = _merge_counters(vehicle, target)
    report.counters.update({"log_errors": 1, "log_dropped": 9})
    link = report.summary()["link"]
    assert link["received"] == 15
    assert link["rejected"]["invalid_values"] == 3 and link["rejected"]["unsigned"] == 7
    assert link["implausible"] == 2
    assert link["tlog"] == {"errors": 1, "dropped": 42}
    assert report.summary()["log"] == {"errors": 1, "dropped": 9}
