"""atheris fuzz target: the companion's and the harness's MAVLink receive paths.

Each input is cut into datagrams (first byte = number of datagrams, then 2-byte
lengths) and fed to a vehicle session, a target session and the harness autopilot.
Any exception escaping them, a datagram that leaves no trace in the counters, or a
non-finite value reaching a measurement or the telemetry is a crash.

    make fuzz                      # 1e6 inputs (FUZZ_RUNS), seeded with valid frames
    .venv/bin/python fuzz/fuzz_receive.py -atheris_runs=100000
"""

from __future__ import annotations

import math
import sys

import atheris
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

with atheris.instrument_imports(include=["companion", "sitl_harness"]):
    from companion.mavlink.events import TargetMeasured
    from companion.mavlink.session import MavlinkSession
    from companion.mavlink.target_session import TargetSession
    from sitl_harness.autopilot import AutopilotConfig, SimulatedAutopilot
    from sitl_harness.models.vehicle import VehicleState

ORIGIN = (47.397742, 8.545594, 488.0)


def _accounted(c: dict) -> int:
    return int(c["received"]) + sum(int(v) for v in c["rejected"].values())


def split(data: bytes) -> list[bytes]:
    fdp = atheris.FuzzedDataProvider(data)
    n = fdp.ConsumeIntInRange(1, 6)
    out = []
    for _ in range(n):
        size = fdp.ConsumeIntInRange(0, 300)
        out.append(fdp.ConsumeBytes(size))
    return out


class _State:
    """Sessions live across inputs (as in a long-running daemon); rebuilt every 10000."""

    def __init__(self) -> None:
        self.vs = MavlinkSession(now_s=0.0)
        self.ts = TargetSession(origin=ORIGIN, target_system_id=2)
        self.ap = SimulatedAutopilot(
            VehicleState.initial(np.array([0.0, 0.0, 30.0]), 5.0, 0.0, 0.0), AutopilotConfig())
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.now = 0.0
        self.inputs = 0


STATE = _State()


def one_input(data: bytes) -> None:
    global STATE
    st = STATE
    st.inputs += 1
    if st.inputs >= 10_000:
        STATE = st = _State()
    grams = split(data)
    vs, ts, ap, parser = st.vs, st.ts, st.ap, st.parser
    for d in grams:
        st.now += 0.01
        now = st.now
        for s in (vs, ts):
            before = _accounted(s.counters())
            s.receive_datagram(d, ("127.0.0.1", 14540), now)
            if d and _accounted(s.counters()) == before:
                raise AssertionError(f"datagram left no trace: {d.hex()}")
        vs.handle_timer(now)
        vs.datagrams_to_send(now)
        while vs.next_event() is not None:
            pass
        try:
            msgs = parser.parse_buffer(d) or []
        except Exception:
            parser = st.parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            msgs = []
        if parser.buf_len() > 0:  # the harness drops what a datagram leaves unparsed
            parser = st.parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
        for m in msgs:
            ap.receive(m, now)
        ap.tick(now)
    while (e := ts.next_event()) is not None:
        if isinstance(e, TargetMeasured) and not np.all(np.isfinite(e.measurement.p_enu_m)):
            raise AssertionError("non-finite target position reached a measurement")
    if vs.telemetry is not None and not np.all(np.isfinite(vs.telemetry.p_ned_m)):
        raise AssertionError("non-finite telemetry")
    if ap.counters.get("handler_errors", 0):
        raise AssertionError("autopilot handler error")
    if not all(math.isfinite(float(x)) for x in ap.position_enu):
        raise AssertionError("autopilot state became non-finite")


def main() -> None:
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
