"""Sans-I/O MAVLink target publisher: the mission's target as seen by a tracker.

A separate MAVLink system (default system 2, component 1) with a 1 Hz heartbeat that
emits, at the measurement rate of ``target.measurement``, either FOLLOW_TARGET (#144,
the default) or GLOBAL_POSITION_INT (notes "Target telemetry" in
``docs/spec/mavlink-notes.md``). FOLLOW_TARGET carries: ``timestamp`` in ms since
the publisher started, ``est_capabilities`` = position | velocity | acceleration (bits
0, 1, 2), lat / lon in degE7 and ``alt`` in m AMSL from the local position through
:class:`guidance.geodesy.GeodeticOrigin`, ``vel`` / ``acc`` NED, ``position_cov`` (the
per-axis position variance, NED order), identity ``attitude_q``.

Engagement time: :meth:`TargetPublisher.start` begins publishing; the engagement clock
(t = 0 of the offline simulation) starts at once with ``target_start="now"``, or, with
``"offboard"`` (the default), when the shell calls :meth:`TargetPublisher.engage` with
the moment the autopilot first went to OFFBOARD / GUIDED. Until then the target waits
at its initial position, at rest (measured with its own noise stream). Afterwards it
flies ``TargetTrajectory.position(t)`` measured through
:class:`sitl_harness.models.measurement.MeasurementModel`: samples inside a mission
dropout or a ``--target-dropout`` window are not sent (the heartbeat goes on).

The degE7 fields quantise the horizontal position to about 1 cm (1e-7 deg of latitude
is 1.1 cm), so :attr:`TargetPublisher.last_sent_enu_m` gives the ENU point the sent
fields encode exactly, besides the measurement itself.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.frames import enu_to_ned, ned_to_enu
from guidance.geodesy import GeodeticOrigin
from sitl_harness.models.measurement import Measurement, MeasurementModel
from sitl_harness.models.target import TargetTrajectory

EST_POSITION, EST_VELOCITY, EST_ACCELERATION = 1, 2, 4
HOLD_STREAM = 1  # measurement noise stream of the target waiting before t = 0


@dataclass(frozen=True)
class TargetPublisherConfig:
    """The target system's identity, message kind, engagement start, geodetic origin,
    link dropouts and heartbeat."""

    system_id: int = 2
    component_id: int = 1
    message: str = "follow_target"  # "follow_target" | "global_position_int"
    target_start: str = "offboard"  # "offboard" | "now"
    origin: GeodeticOrigin = field(
        default_factory=lambda: GeodeticOrigin(47.397742, 8.545594, 488.0))
    dropouts_s: tuple[tuple[float, float], ...] = ()  # link windows, engagement seconds
    heartbeat_interval_s: float = 1.0
    mav_type: int = mavlink.MAV_TYPE_GENERIC  # a tracker, not a flight controller

    def __post_init__(self) -> None:
        if self.message not in ("follow_target", "global_position_int"):
            raise ValueError(f"message must be follow_target or global_position_int, "
                             f"got {self.message!r}")
        if self.target_start not in ("offboard", "now"):
            raise ValueError(f"target_start must be offboard or now, got {self.target_start!r}")
        if not self.heartbeat_interval_s > 0:
            raise ValueError("heartbeat_interval_s must be > 0")


class TargetPublisher:
    """The sans-I/O target system: :meth:`tick` returns the heartbeat and measurements due."""

    def __init__(self, trajectory: TargetTrajectory, measurement: MeasurementModel,
                 config: TargetPublisherConfig | None = None) -> None:
        self.config = config or TargetPublisherConfig()
        self.trajectory = trajectory
        self.measurement = measurement
        self._started_s: float | None = None
        self._engaged_s: float | None = None
        self._last_n: int | None = None
        self._last_hold_n = -1
        self._hb_due = 0.0
        self._outbox: list[Message] = []
        self._counters: Counter[str] = Counter()
        self.last_measurement: Measurement | None = None
        self.last_sent_enu_m: np.ndarray | None = None

    # ------------------------------------------------------------------ state
    @property
    def started_s(self) -> float | None:
        return self._started_s

    @property
    def engaged_at_s(self) -> float | None:
        return self._engaged_s

    def engagement_time(self, now_s: float) -> float | None:
        """Seconds since t = 0 of the engagement, ``None`` while the target waits."""
        return None if self._engaged_s is None else now_s - self._engaged_s

    @property
    def counters(self) -> dict[str, Any]:
        c = dict(self._counters)
        for key in ("sent_target", "dropout_skipped", "received", "heartbeats"):
            c.setdefault(key, 0)
        return c

    # ------------------------------------------------------------------ control
    def start(self, now_s: float) -> None:
        if self._started_s is None:
            self._started_s = self._hb_due = float(now_s)
            if self.config.target_start == "now":
                self.engage(now_s)

    def engage(self, at_s: float) -> None:
        """Start the engagement clock at ``at_s`` (the first call wins)."""
        if self._engaged_s is None:
            self._engaged_s = float(at_s)
            if self._started_s is None:
                self.start(at_s)

    def receive(self, msg: Message, now_s: float) -> None:
        """Messages from clients are only counted (a tracker takes no commands)."""
        self._counters["received"] += 1
        try:
            if msg.get_type() == "BAD_DATA":
                self._counters["malformed"] += 1
        except Exception:
            self._counters["malformed"] += 1

    def tick(self, now_s: float) -> list[Message]:
        """Heartbeat when due and the newest measurement not yet sent (bounded work)."""
        started = self._started_s
        if started is None:
            return []
        if now_s + 1e-9 >= self._hb_due:
            self._queue(mavlink.MAVLink_heartbeat_message(
                self.config.mav_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3))
            self._counters["heartbeats"] += 1
            self._hb_due += self.config.heartbeat_interval_s
            if self._hb_due <= now_s:  # late tick: no burst of heartbeats
                self._hb_due = now_s + self.config.heartbeat_interval_s
        engaged = self._engaged_s
        if engaged is None:
            self._tick_waiting(now_s, started)
        else:
            t = now_s - engaged  # engagement time
            if t >= 0.0:
                self._tick_engaged(t, engaged, started)
        out, self._outbox = self._outbox, []
        return out

    def _tick_waiting(self, now_s: float, started_s: float) -> None:
        n = self.measurement.index_at(now_s - started_s)
        if n <= self._last_hold_n:
            return
        self._last_hold_n = n
        t_sample = started_s + self.measurement.time_of(n)
        m = self.measurement.observe(n, math.nan, self.trajectory.p_at(0), np.zeros(3),
                                     stream=HOLD_STREAM)  # t_s NaN: before t = 0
        self._publish(m, np.zeros(3), t_sample, started_s)

    def _tick_engaged(self, t: float, engaged_s: float, started_s: float) -> None:
        n = self.measurement.index_at(t)
        if self._last_n is not None and n <= self._last_n:
            return
        self._last_n = n  # only the newest sample: a late tick never sends a burst
        t_n = self.measurement.time_of(n)
        if any(a <= t_n <= b for a, b in self.config.dropouts_s):
            self._counters["dropout_skipped"] += 1
            return
        m = self.measurement.measure(n)
        if m is None:
            self._counters["dropout_skipped"] += 1
            return
        self._publish(m, self._acceleration(t_n), engaged_s + t_n, started_s)

    def _acceleration(self, t_s: float) -> np.ndarray:
        """Mean acceleration around the step holding ``t_s`` (velocities are per step)."""
        Ts = self.trajectory.Ts
        k = max(math.floor(t_s / Ts + 1e-9), 0)
        if k == 0:
            return (self.trajectory.v_at(1) - self.trajectory.v_at(0)) / Ts
        return (self.trajectory.v_at(k + 1) - self.trajectory.v_at(k - 1)) / (2.0 * Ts)

    # ------------------------------------------------------------------ output
    def _publish(self, m: Measurement, a_enu: np.ndarray, t_sample_s: float,
                 started_s: float) -> None:
        o = self.config.origin
        lat, lon, alt = o.ned_to_geodetic(enu_to_ned(m.p_enu_m))
        lat_e7, lon_e7 = round(lat * 1e7), round(lon * 1e7)
        v_ned = enu_to_ned(m.v_enu_m_s)
        ms = max(round((t_sample_s - started_s) * 1000.0), 0)
        if self.config.message == "follow_target":
            cov_ned = np.abs(enu_to_ned(m.position_cov_diag_m2))  # a permutation of axes
            msg = mavlink.MAVLink_follow_target_message(
                ms, EST_POSITION | EST_VELOCITY | EST_ACCELERATION, lat_e7, lon_e7, alt,
                [float(x) for x in v_ned], [float(x) for x in enu_to_ned(a_enu)],
                [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [float(x) for x in cov_ned], 0)
            alt_sent = float(np.float32(alt))
        else:
            v_cm = [int(np.clip(round(float(x) * 100.0), -32767, 32767)) for x in v_ned]
            speed_h = math.hypot(v_ned[0], v_ned[1])
            hdg = (round(math.degrees(math.atan2(v_ned[1], v_ned[0])) * 100.0) % 36000
                   if speed_h > 0.1 else 65535)
            alt_mm = round(alt * 1000.0)
            msg = mavlink.MAVLink_global_position_int_message(
                ms & 0xFFFFFFFF, lat_e7, lon_e7, alt_mm,
                round(float(m.p_enu_m[2]) * 1000.0), *v_cm, hdg)
            alt_sent = alt_mm / 1000.0
        self._queue(msg)
        self._counters["sent_target"] += 1
        self.last_measurement = m
        self.last_sent_enu_m = ned_to_enu(o.geodetic_to_ned(lat_e7 / 1e7, lon_e7 / 1e7,
                                                             alt_sent))

    def _queue(self, msg: Message) -> None:
        self._outbox.append(msg)
