"""Every command-line value is refused at parse time with exit 2 naming the flag, before
anything reaches a vehicle (docs/spec/cli.md "Bounds of the command-line values")."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers.paths import MISSIONS

from companion.cli.common import json_text
from companion.cli.main import main
from companion.cli.run import run_exit_status
from companion.daemon.report import RunReport
from companion.link.factory import LinkUrlError, parse_link_url
from companion.mission.loader import load_mission

DEMO = str(MISSIONS / "demo.yaml")
KEY = "ab" * 32


def cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``parnav ARGV`` in this process: (exit status, stdout, stderr)."""
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own exit
        rc = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def vehicle_socket() -> Iterator[socket.socket]:
    """A UDP socket on loopback where the vehicle would be (``--vehicle udpout://...``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        yield s


def assert_nothing_sent(s: socket.socket) -> None:
    with pytest.raises(BlockingIOError):
        data = s.recv(65536)
        pytest.fail(f"the vehicle received a datagram: {data[:40]!r}")


def run_argv(s: socket.socket, *extra: str) -> list[str]:
    port = s.getsockname()[1]
    return ["run", DEMO, "--vehicle", f"udpout://127.0.0.1:{port}",
            "--target", "udpin://127.0.0.1:0", "--connect-timeout", "1", *extra]


BAD_URLS = ["tcp://127.0.0.1:5760", "udp://:14540", "udpin://127.0.0.1:70000",
            "udpout://127.0.0.1:0", "udpout://:14540", "udpin://127.0.0.1", "garbage",
            "udpin://999.0.0.1:14540", "udpout://bad_host:14540", ""]


@pytest.mark.parametrize("url", BAD_URLS)
def test_parse_link_url_refuses(url: str) -> None:
    with pytest.raises(LinkUrlError):
        parse_link_url(url)


def test_parse_link_url_forms() -> None:
    assert str(parse_link_url("udpin://:14550")) == "udpin://0.0.0.0:14550"
    assert str(parse_link_url("udpout://localhost:14560")) == "udpout://127.0.0.1:14560"
    assert str(parse_link_url("udpin://127.0.0.1:0")) == "udpin://127.0.0.1:0"
    assert str(parse_link_url("udpout://vehicle.local:14540")) == "udpout://vehicle.local:14540"


@pytest.mark.parametrize("url", BAD_URLS)
@pytest.mark.parametrize("flag", ["--vehicle", "--target"])
def test_run_bad_url_exits_2_naming_the_flag(url: str, flag: str, capsys,
                                             vehicle_socket: socket.socket) -> None:
    argv = [*run_argv(vehicle_socket), flag, url]  # the last --vehicle / --target wins
    rc, _, err = cli(argv, capsys)
    assert rc == 2 and f"argument {flag}:" in err, err
    assert_nothing_sent(vehicle_socket)


@pytest.mark.parametrize("flag", ["--vehicle-url", "--target-url"])
@pytest.mark.parametrize("url", ["tcp://127.0.0.1:5760", "udpout://127.0.0.1:99999"])
def test_sitl_bad_url_exits_2_naming_the_flag(flag: str, url: str, capsys) -> None:
    rc, _, err = cli(["sitl", DEMO, flag, url], capsys)
    assert rc == 2 and f"argument {flag}:" in err, err


@pytest.mark.parametrize("value", ["-5", "0", "nan", "inf", "1e6", "2", "fast"])
def test_run_bad_rate_exits_2_before_connecting(value: str, capsys,
                                                vehicle_socket: socket.socket) -> None:
    rc, _, err = cli(run_argv(vehicle_socket, "--rate", value), capsys)
    assert rc == 2 and "argument --rate:" in err, err
    assert_nothing_sent(vehicle_socket)


@pytest.mark.parametrize("value", ["nan", "-50", "1e6", "0", "inf"])
def test_run_bad_takeoff_exits_2_before_connecting(value: str, capsys,
                                                   vehicle_socket: socket.socket) -> None:
    rc, _, err = cli(run_argv(vehicle_socket, "--takeoff", value), capsys)
    assert rc == 2 and "argument --takeoff:" in err, err
    assert_nothing_sent(vehicle_socket)


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "1e9"])
def test_run_bad_connect_timeout_exits_2(value: str, capsys,
                                         vehicle_socket: socket.socket) -> None:
    rc, _, err = cli(run_argv(vehicle_socket, "--connect-timeout", value), capsys)
    assert rc == 2 and "argument --connect-timeout:" in err, err
    assert_nothing_sent(vehicle_socket)


def _bad_dirs(tmp_path: Path) -> list[str]:
    regular = tmp_path / "regular"
    regular.write_text("x")
    return [str(regular), str(regular / "log"), "/proc/parnav-log"]


def test_run_bad_log_dir_exits_2(tmp_path: Path, capsys,
                                 vehicle_socket: socket.socket) -> None:
    for path in _bad_dirs(tmp_path):
        rc, _, err = cli(run_argv(vehicle_socket, "--log", path), capsys)
        assert rc == 2 and "argument --log:" in err, (path, err)
    assert_nothing_sent(vehicle_socket)


def test_run_log_dir_is_created_and_left_clean(tmp_path: Path, capsys,
                                               vehicle_socket: socket.socket) -> None:
    log = tmp_path / "a" / "b"
    # a valid --log with a bad --rate: the directory was probed (created, probe removed)
    rc, _, err = cli(run_argv(vehicle_socket, "--log", str(log), "--rate", "0"), capsys)
    assert rc == 2 and "argument --rate:" in err
    assert log.is_dir() and list(log.iterdir()) == []


def test_demo_bad_out_dir_exits_2(tmp_path: Path, capsys) -> None:
    for path in _bad_dirs(tmp_path):
        rc, _, err = cli(["demo", "--out", path], capsys)
        assert rc == 2 and "argument --out:" in err, (path, err)


def test_simulate_and_compare_bad_output_files_exit_2(tmp_path: Path, capsys) -> None:
    regular = tmp_path / "regular"
    regular.write_text("x")
    for argv, flag in ((["simulate", DEMO, "--log", str(tmp_path)], "--log"),
                       (["simulate", DEMO, "--log", str(regular / "x.csv")], "--log"),
                       (["simulate", DEMO, "--plot", str(regular / "x.png")], "--plot"),
                       (["compare", DEMO, "--plot", "/proc/parnav/x.png"], "--plot")):
        rc, _, err = cli(argv, capsys)
        assert rc == 2 and f"argument {flag}:" in err, (argv, err)


@pytest.mark.parametrize(("flag", "value"), [("--latency-ms", "1e9"), ("--jitter-ms", "inf"),
                                             ("--seed", str(2**64)), ("--seed", "-1"),
                                             ("--target-dropout", "0:1e12"),
                                             ("--loss", "nan")])
def test_sitl_bad_fault_values_exit_2(flag: str, value: str, capsys) -> None:
    rc, _, err = cli(["sitl", DEMO, flag, value], capsys)
    assert rc == 2 and f"argument {flag}:" in err, err


def _signed_mission(tmp_path: Path, vehicle: str = "") -> Path:
    text = (MISSIONS / "demo.yaml").read_text()
    text += f"link:\n  signing_key: {KEY}\n" + (f"  vehicle: {vehicle!r}\n" if vehicle else "")
    path = tmp_path / "signed.yaml"
    path.write_text(text)
    path.chmod(0o600)
    return path


@pytest.mark.parametrize("state", ["garbage\n", f"{2**48 - 10}\n", "directory"])
def test_run_bad_signing_state_exits_2_before_connecting(state: str, tmp_path: Path, capsys,
                                                         vehicle_socket: socket.socket) -> None:
    mission = _signed_mission(tmp_path)
    path = tmp_path / "signing_ts"
    if state == "directory":
        path.mkdir()
    else:
        path.write_text(state)
    argv = run_argv(vehicle_socket, "--signing-state", str(path))
    argv[1] = str(mission)
    rc, _, err = cli(argv, capsys)
    assert rc == 2 and "--signing-state" in err and str(path) in err, err
    assert_nothing_sent(vehicle_socket)


def test_sitl_bad_signing_state_exits_2(tmp_path: Path, capsys) -> None:
    path = tmp_path / "signing_ts"
    path.write_text("not a number")
    rc, _, err = cli(["sitl", str(_signed_mission(tmp_path)), "--signing-state", str(path)],
                     capsys)
    assert rc == 2 and "--signing-state" in err, err


def test_run_bad_mission_url_exits_2(tmp_path: Path, capsys) -> None:
    mission = _signed_mission(tmp_path, vehicle="tcp://127.0.0.1:5760")
    rc, _, err = cli(["run", str(mission), "--connect-timeout", "1",
                      "--target", "udpin://127.0.0.1:0"], capsys)
    assert rc == 2 and "link.vehicle" in err, err


def test_simulate_json_is_strict_json(tmp_path: Path, capsys) -> None:
    # speed: 1e308 once gave exit 0 with NaN/Infinity on stdout; now refused, or null
    text = (MISSIONS / "demo.yaml").read_text().replace(": 14", ": 1e308")  # speed, v_max
    mission = tmp_path / "fast.yaml"
    mission.write_text(text)
    rc, out, err = cli(["simulate", str(mission), "--json"], capsys)
    assert rc in (0, 2), err
    if rc == 0:
        json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in --json output"))
    else:
        assert "speed" in err and out == ""


def _world_readable_signed(tmp_path: Path) -> Path:
    mission = _signed_mission(tmp_path)
    mission.chmod(0o644)
    return mission


@pytest.mark.parametrize("command", ["validate", "simulate", "compare"])
def test_mission_warnings_are_printed_and_strict_refuses(command: str, tmp_path: Path,
                                                         capsys) -> None:
    mission = str(_world_readable_signed(tmp_path))
    extra = ["--laws", "parallel"] if command == "compare" else []
    rc, _, err = cli([command, mission, *extra], capsys)
    assert rc == 0 and "warning: link.signing_key:" in err, err
    rc, out, err = cli([command, mission, "--strict", "--json", *extra], capsys)
    assert rc == 2 and "warning: link.signing_key:" in err and "--strict" in err, err
    assert out == ""


@pytest.mark.parametrize("command", ["run", "sitl", "demo"])
def test_strict_refuses_before_any_socket(command: str, tmp_path: Path, capsys,
                                          vehicle_socket: socket.socket) -> None:
    mission = str(_world_readable_signed(tmp_path))
    argv = {"run": run_argv(vehicle_socket, "--signing-state", str(tmp_path / "ts")),
            "sitl": ["sitl", DEMO, "--signing-state", str(tmp_path / "ts")],
            "demo": ["demo", DEMO, "--out", str(tmp_path / "out")]}[command]
    argv[1] = mission
    rc, _, err = cli([*argv, "--strict"], capsys)
    assert rc == 2 and "warning: link.signing_key:" in err and "--strict" in err, err
    assert_nothing_sent(vehicle_socket)


def test_validate_prints_the_flight_budget(capsys) -> None:
    rc, out, _ = cli(["validate", DEMO, "--json"], capsys)
    budget = json.loads(out)["budget"]
    assert rc == 0 and budget["steps"] == 1800 and budget["vehicles"] == 1
    assert {"measurements", "map_cells_max", "memory_bytes", "log_bytes",
            "limits"} <= set(budget)
    rc, out, _ = cli(["validate", DEMO], capsys)
    assert out.splitlines()[0] == "ok" and "budget: 1,800 steps" in out


@pytest.mark.parametrize(("outcome", "status"), [
    ("error", 1), ("takeoff_failed", 1), ("vehicle_link_lost", 1), ("offboard_refused", 1),
    ("intercepted", 0), ("max_time", 0), ("stopped_by_signal", 0), ("pilot_override:POSCTL", 0),
    ("no_target", 0)])
def test_run_exit_status_of_each_outcome(outcome: str, status: int) -> None:
    report = RunReport(load_mission(MISSIONS / "demo.yaml"), "parallel", "chaser")
    report.outcome = outcome
    if outcome == "error":
        report.error = "RuntimeError: boom"
        assert json.loads(json_text(report.summary()))["error"] == "RuntimeError: boom"
    assert run_exit_status(report) == status


def test_run_signed_mission_with_mavsdk_exits_2(tmp_path: Path, capsys,
                                                vehicle_socket: socket.socket) -> None:
    argv = run_argv(vehicle_socket, "--backend", "mavsdk")
    argv[1] = str(_signed_mission(tmp_path))
    rc, _, err = cli(argv, capsys)
    assert rc == 2 and "--backend mavsdk" in err, err
    assert_nothing_sent(vehicle_socket)


@pytest.mark.parametrize("name", ["flight.jsonl", "flight.tlog"])
def test_run_log_file_in_place_exits_2(name: str, tmp_path: Path, capsys,
                                       vehicle_socket: socket.socket) -> None:
    (tmp_path / "log" / name).mkdir(parents=True)  # a directory where the log file goes
    rc, _, err = cli(run_argv(vehicle_socket, "--log", str(tmp_path / "log")), capsys)
    assert rc == 2 and "--log" in err and name in err, err
    assert_nothing_sent(vehicle_socket)


def test_demo_bad_default_signing_state_exits_2(tmp_path: Path, capsys,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))  # the default state file is under ~
    state = tmp_path / ".local" / "state" / "parnav" / "signing_ts"
    state.parent.mkdir(parents=True)
    state.write_text("garbage")
    rc, _, err = cli(["demo", str(_signed_mission(tmp_path)), "--out", str(tmp_path / "out")],
                     capsys)
    assert rc == 2 and "signing state" in err and str(state) in err, err
