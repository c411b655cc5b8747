"""``parnav campaign`` as a process (docs/campaigns.md): signals, memory, workers.

Each test starts the console script on a small noisy mission and watches it from the
outside, through ``/proc``: which child processes it has, how much memory it holds.

* SIGTERM (to the process) or SIGINT (to its process group, as Ctrl-C in a terminal)
  after its first runs: it exits with 143 / 130, no worker of it is left, and stdout
  holds the partial ``--json`` summary of the runs it finished.
* ``--runs 1000000000``: its resident memory stays bounded while it runs (a hard
  address-space limit turns an unbounded allocation into a quick failure instead of
  a machine out of memory); past the documented maximum it is refused with exit 2.
* ``--workers 40`` on this machine starts at most its CPUs' worth of workers.

Every wait is bounded; the assertions are on outcomes (exit codes, pids, JSON), with
time bounds generous enough for a loaded two-core machine.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import jsonschema
import pytest
from helpers.paths import SCHEMAS

pytestmark = pytest.mark.timeout(300)

PARNAV = Path(sys.executable).with_name("parnav")
SCHEMA = json.loads((SCHEMAS / "campaign.schema.json").read_text())
CPUS = len(os.sched_getaffinity(0))
# an address-space ceiling for the child: far above what a bounded campaign needs,
# far below the machine's memory (today's code asked for 24 GB)
AS_LIMIT = 3 << 30
RSS_BOUND_KB = 600 * 1024  # VmRSS of a campaign in bounded memory, with margin

NOISY = """\
name: short_noisy
sample_time: 0.05
max_time: 20
vehicles:
  - name: chaser
    position: [0, 0, 30]
    speed: 14
    limits: {v_min: 0.5, v_max: 14, M1: 1.0, M2: 1.2}
    guidance: {law: parallel}
target:
  position: [40, 30, 35]
  speed: 6
  heading: "-0.6 + 0.8*sin(0.25*t)"
  measurement:
    rate_hz: 20
    position_sigma: 3.0
    velocity_sigma: 1.0
    seed: 11
"""


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))


class Campaign:
    """A ``parnav campaign`` child in its own session; stderr read by a thread."""

    def __init__(self, tmp_path: Path, *args: str) -> None:
        mission = tmp_path / "m.yaml"
        mission.write_text(NOISY)
        self.proc = subprocess.Popen(
            [str(PARNAV), "campaign", str(mission), *args], stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, start_new_session=True,
            preexec_fn=_limit_memory)
        self.err: list[str] = []
        self.out: list[str] = []
        self.seen: dict[int, int] = {}  # every descendant seen: pid -> start time
        assert self.proc.stdout is not None and self.proc.stderr is not None
        self._readers = [threading.Thread(target=self._read, args=(f, into), daemon=True)
                         for f, into in ((self.proc.stdout, self.out),
                                         (self.proc.stderr, self.err))]
        for reader in self._readers:
            reader.start()

    @staticmethod
    def _read(f, into: list[str]) -> None:
        while chunk := f.read(1):
            into.append(chunk)

    @property
    def stderr(self) -> str:
        return "".join(self.err)

    def runs_done(self) -> int:
        """The progress bar's count of finished runs (tqdm: ``N/TOTAL``)."""
        counts = re.findall(r"(\d+)/\d+ \[", self.stderr)
        return int(counts[-1]) if counts else 0

    def wait_until(self, cond: Callable[[], bool], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            assert self.proc.poll() is None, f"exited {self.proc.returncode}: {self.stderr}"
            assert time.monotonic() < deadline, f"not reached in {timeout_s} s: {self.stderr}"
            time.sleep(0.05)

    def finish(self, timeout_s: float) -> tuple[int, str]:
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"still running {timeout_s} s after the signal") from None
        for reader in self._readers:
            reader.join(timeout=10)
        return self.proc.returncode, "".join(self.out)

    def children(self) -> list[int]:
        """The live descendants now (remembered, to clean up orphans later)."""
        pids = descendants(self.proc.pid)
        for pid in pids:
            if (st := _stat(pid)) is not None:
                self.seen.setdefault(pid, st[2])
        return pids

    def kill(self) -> None:
        """SIGKILL the campaign and every descendant it ever had that still runs (the
        same pid and start time: orphans are re-parented, so not found by a scan)."""
        self.children()
        if self.proc.poll() is None:
            self.proc.kill()
        for pid, start in self.seen.items():
            st = _stat(pid)
            if st is not None and st[2] == start:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        self.proc.wait(timeout=30)


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, start time) of a live process from /proc/<pid>/stat; None if gone
    or a zombie."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()
    state, ppid, start = fields[0], int(fields[1]), int(fields[19])
    return None if state in ("Z", "X") else (state, ppid, start)


def descendants(pid: int) -> list[int]:
    """Every live descendant of ``pid`` (a scan of /proc: children, their children)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None:
            parents[int(entry.name)] = st[1]
    out: list[int] = []
    frontier = [pid]
    while frontier:
        here = frontier.pop()
        kids = [p for p, pp in parents.items() if pp == here]
        out += kids
        frontier += kids
    return out


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


@pytest.fixture
def campaigns():
    started: list[Campaign] = []
    yield started
    for c in started:  # never leave a campaign (or an orphaned worker) behind
        c.kill()


# how each case is stopped: the signal, sent to the process or to its process group
CASES = {
    "sigterm-pool": (signal.SIGTERM, False, ["--workers", "2", "--chunk", "4"]),
    "sigint-group-pool": (signal.SIGINT, True, ["--workers", "2", "--chunk", "1",
                                                "--no-lockstep"]),
    "sigterm-in-process": (signal.SIGTERM, False, ["--workers", "1"]),
    "sigint-in-process-one-by-one": (signal.SIGINT, False, ["--workers", "1",
                                                            "--no-lockstep"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_signal_stops_the_workers_and_prints_the_partial_summary(tmp_path, campaigns, case):
    signum, group, flags = CASES[case]
    c = Campaign(tmp_path, "--runs", "100000", "--json", *flags)
    campaigns.append(c)
    c.wait_until(lambda: c.runs_done() >= 1, 180)
    workers = int(flags[flags.index("--workers") + 1])
    if workers > 1:
        c.wait_until(lambda: len(c.children()) >= workers, 60)
    before = c.children()
    assert len(before) >= (workers if workers > 1 else 0)
    if group:
        os.killpg(c.proc.pid, signum)
    else:
        c.proc.send_signal(signum)
    rc, out = c.finish(30)  # the goal is 2 s; a loaded machine gets a margin
    assert rc == 128 + signum, c.stderr
    left = [pid for pid in before if (st := _stat(pid)) is not None and st[2] == c.seen[pid]]
    assert not left, f"workers still running after the campaign exited: {left}"
    summary = json.loads(out)  # exactly one JSON object on stdout
    jsonschema.Draft202012Validator(SCHEMA).validate(summary)
    assert summary["partial"] is True and summary["runs"] == 100000
    assert 1 <= summary["runs_done"] < 100000
    assert 0.0 <= summary["intercept_rate"] <= 1.0
    assert "Traceback" not in c.stderr and "partial" in c.stderr


def test_a_billion_runs_run_in_bounded_memory(tmp_path, campaigns):
    c = Campaign(tmp_path, "--runs", "1000000000", "--workers", "1", "--json")
    campaigns.append(c)
    c.wait_until(lambda: c.runs_done() >= 1, 180)
    first = c.runs_done()
    samples = []
    deadline = time.monotonic() + 8
    while time.monotonic() < deadline:
        assert c.proc.poll() is None, c.stderr
        samples.append(rss_kb(c.proc.pid))
        time.sleep(0.25)
    c.wait_until(lambda: c.runs_done() > first, 120)  # it is flying, not stuck
    assert max(samples) < RSS_BOUND_KB, samples
    c.proc.send_signal(signal.SIGTERM)
    rc, out = c.finish(30)
    assert rc == 143, c.stderr
    summary = json.loads(out)
    assert summary["partial"] is True and summary["runs"] == 1_000_000_000
    assert summary["runs_done"] >= first
    # percentiles come from every 1000th run past the exact bound (docs/campaigns.md)
    assert summary["percentile_sample"]["every"] == 1000


@pytest.mark.parametrize(("args", "named"), [
    (["--runs", "1000000001"], "--runs"),
    (["--runs", "600000000", "--sweep", "target.speed=4,7"], "--runs"),
    (["--runs", "100001", "--per-run", "--json"], "--per-run"),
    (["--runs", "10", "--chunk", "1000000"], "--chunk"),
    (["--runs", "10", "--workers", "0"], "--workers"),
    (["--runs", "10", "--workers", "many"], "--workers"),
    (["--runs", "10", "--workers", "100000", "--force"], "--workers"),
])
def test_past_the_bounds_is_refused_at_once(tmp_path, args, named):
    mission = tmp_path / "m.yaml"
    mission.write_text(NOISY)
    proc = subprocess.Popen([str(PARNAV), "campaign", str(mission), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_limit_memory)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:  # it is flying instead: stop it and its workers
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
        raise AssertionError(f"{args} was not refused: it ran for 120 s") from None
    proc = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    assert proc.returncode == 2, proc.stderr
    assert named in proc.stderr.strip().splitlines()[-1], proc.stderr  # the reason names it
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_workers_are_capped_to_the_machine(tmp_path, campaigns):
    c = Campaign(tmp_path, "--runs", "400", "--workers", "40", "--chunk", "1",
                 "--no-lockstep", "--json")
    campaigns.append(c)
    c.wait_until(lambda: c.runs_done() >= 1, 180)
    most = 0
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline:
        most = max(most, len(c.children()))
        time.sleep(0.05)
    assert 1 <= most <= CPUS, most
    assert "--workers 40" in c.stderr and "--force" in c.stderr  # the warning says so
    c.proc.send_signal(signal.SIGTERM)
    rc, _ = c.finish(30)
    assert rc == 143
