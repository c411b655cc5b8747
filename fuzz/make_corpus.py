"""Seed corpus for fuzz/fuzz_receive.py: valid frames of the messages the receive
paths handle, in the fuzz target's input layout (count byte, then length-prefixed)."""

from __future__ import annotations

import sys
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


def frames() -> list[bytes]:
    tx = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    vx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [
        (tx, mavlink2.MAVLink_follow_target_message(
            1000, 7, 473977420, 85455940, 520.0, [1, 2, 0], [0, 0, 0], [1, 0, 0, 0],
            [0, 0, 0], [1, 1, 1], 0)),
        (tx, mavlink2.MAVLink_global_position_int_message(
            1000, 473977420, 85455940, 520000, 30000, 100, 200, 0, 0)),
        (vx, mavlink2.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3)),
        (vx, mavlink2.MAVLink_local_position_ned_message(1000, 1, 2, -30, 1, 0, 0)),
        (vx, mavlink2.MAVLink_command_ack_message(176, 0, 0, 0, 255, 190)),
    ]
    return [bytes(m.pack(p)) for p, m in msgs]


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "fuzz/corpus")
    out.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames()):
        # the target reads: count in [1, 6] from the first byte(s), then sizes
        (out / f"frame{i}").write_bytes(bytes([0]) + len(f).to_bytes(2, "little") + f)


if __name__ == "__main__":
    main()
