"""Sans-I/O decoding of target telemetry, on its own session and socket.

Follows docs/spec/mavlink-notes.md "Target telemetry":

* FOLLOW_TARGET (#144) from ``target_system_id``: rejected when ``est_capabilities``
  bit 0 (position) is clear; ``lat``/``lon`` (degE7) and ``alt`` (m AMSL) go to the
  local frame with :class:`guidance.geodesy.GeodeticOrigin` at ``link.origin`` and then
  to ENU with :func:`guidance.frames.ned_to_enu` (the only place frames meet);
  ``vel``/``acc`` (NED) are used when their bits (1, 2) are set; ``position_cov`` is
  kept as per-axis variances when all three are finite and > 0 (NaN there means
  "unknown", as usual in MAVLink, and does not reject the message).
* GLOBAL_POSITION_INT from that system id is the common alternative: ``vx, vy, vz``
  in cm/s NED, ``alt`` in mm AMSL, stamped with ``time_boot_ms``.

With ``peer_system_ids`` (synchronous arrival, several vehicles), GLOBAL_POSITION_INT
from those systems (the other pursuers, forwarded as a MAVLink router or a ground
station forwards a swarm's positions) updates :attr:`TargetSession.peers` instead:
position and velocity per peer, validated like the target's; never a measurement.

A message whose own timestamp (FOLLOW_TARGET ``timestamp``, GLOBAL_POSITION_INT
``time_boot_ms``) repeats or goes backwards (a duplicated or reordered datagram) never
replaces a newer one: a repeat counts as ``gated``, an older one as
``invalid_values`` (:class:`companion.mavlink.stamp_order.StampOrder`; 0 = unstamped passes; five
in a row from a restarted source reset the reference).

Messages from any other system id are ignored and counted as ``gated``; NaN, inf or
impossible values count as ``invalid_values``; broken packets as ``malformed``; with a
``signer`` (MAVLink 2 signing, :mod:`companion.mavlink.signing`) unsigned, badly signed and
replayed packets count as ``unsigned``, ``bad_signature`` and ``replayed`` and never
become a measurement. None of these raise. The session also sends our heartbeat at
1 Hz, so that a target source listening with ``udpin`` learns where we are.

Staleness by the sender's clock (signed links only): an authentic packet that a relay
held back arrives "fresh". Its signing timestamp is the sender's clock (10 us units since
2015-01-01 UTC, docs/spec/mavlink-notes.md "Message signing"); judged against our own
signing clock (the wall clock :class:`~companion.mavlink.signing.SigningTimestamps`
starts from), an age beyond :data:`SENDER_CLOCK_TOLERANCE_S` (0.5 s, the clock offset we
allow between two NTP- or GPS-disciplined machines) is taken off the measurement's
``arrival_s`` and kept in ``sender_age_s``; :attr:`TargetSession.aged` counts those
measurements. An 8 s old packet is therefore 8 s old for ``target_timeout``. Ages are at
most 60 s: older packets are refused as ``replayed`` already.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.codec import MavlinkCodec
from companion.mavlink.datagram import DatagramSession, EventQueue
from companion.mavlink.events import TargetMeasured, TargetMeasurement
from companion.mavlink.protocol import (
    COMPANION_COMPONENT_ID,
    DEFAULT_SYSTEM_ID,
    Addr,
    heartbeat_message,
    next_heartbeat_s,
)
from companion.mavlink.signing import Signer
from companion.mavlink.stamp_order import UINT32_MS, StampOrder, order_rejection
from companion.mavlink.validation import MAX_POSITION_M, MAX_SPEED_M_S, all_finite
from guidance.frames import ned_to_enu
from guidance.geodesy import GeodeticOrigin

__all__ = ["CAP_ACCELERATION", "CAP_POSITION", "CAP_VELOCITY", "SENDER_CLOCK_TOLERANCE_S",
           "TargetMeasurement", "TargetSession"]

CAP_POSITION = 1 << 0  # FOLLOW_TARGET est_capabilities bits (docs/spec/mavlink-notes.md)
CAP_VELOCITY = 1 << 1
CAP_ACCELERATION = 1 << 2
MAX_ACCEL_M_S2 = 200.0
PEER_COMPONENT_ID = 1  # a peer vehicle's position comes from its autopilot
SENDER_CLOCK_TOLERANCE_S = 0.5  # sender-clock age we allow before it counts (offset)

_NED_TO_ENU_AXES = [1, 0, 2]  # a per-axis variance only changes its order


class _Invalid(Exception):
    """Internal: the message carries values we cannot use."""


class TargetSession(DatagramSession):
    """Decode the target source's datagrams into :class:`TargetMeasurement` records.

    Same verbs as :class:`companion.mavlink.session.MavlinkSession`:
    ``receive_datagram(data, addr, now_s)``, ``datagrams_to_send(now_s)``,
    ``get_timer()``, ``handle_timer(now_s)``, ``next_event()``.
    """

    def __init__(self, *, origin: GeodeticOrigin | Sequence[float], target_system_id: int,
                 now_s: float = 0.0, system_id: int = DEFAULT_SYSTEM_ID,
                 component_id: int = COMPANION_COMPONENT_ID, signer: Signer | None = None,
                 peer_system_ids: Sequence[int] = ()) -> None:
        if not 1 <= target_system_id <= 255:
            raise ValueError(f"target_system_id must be 1..255, got {target_system_id}")
        self.origin = origin if isinstance(origin, GeodeticOrigin) else GeodeticOrigin(
            *(float(x) for x in origin))
        self.target_system_id = target_system_id
        self._codec = MavlinkCodec(system_id, component_id, signer)
        self._events = EventQueue()
        self._out: list[tuple[bytes, Addr | None]] = []
        self._next_heartbeat_s = float(now_s)
        self.target_addr: Addr | None = None
        self.latest: TargetMeasurement | None = None
        self.measurements = 0
        self.fields_dropped = 0  # impossible optional fields (acc) dropped, message kept
        self.aged = 0  # measurements older by their sender's signing clock than allowed
        self.peer_system_ids = frozenset(int(i) for i in peer_system_ids) - {target_system_id}
        self.peers: dict[int, TargetMeasurement] = {}  # latest state of each peer vehicle
        # each message type's own timestamps must move forward (FOLLOW_TARGET's uint64
        # timestamp and GLOBAL_POSITION_INT's uint32 time_boot_ms are different clocks)
        self._order = {"FOLLOW_TARGET": StampOrder(), "GLOBAL_POSITION_INT": StampOrder(UINT32_MS)}
        self._peer_order: dict[int, StampOrder] = {}

    # ------------------------------------------------------------------ verbs

    def datagrams_to_send(self, now_s: float) -> list[tuple[bytes, Addr | None]]:
        self.handle_timer(now_s)
        out, self._out = self._out, []
        return out

    def get_timer(self) -> float:
        return self._next_heartbeat_s

    def handle_timer(self, now_s: float) -> None:
        if now_s >= self._next_heartbeat_s:
            self._out.append((self._codec.pack(heartbeat_message()), self.target_addr))
            self._next_heartbeat_s = next_heartbeat_s(self._next_heartbeat_s, now_s)

    # ------------------------------------------------------------------ decoding

    def _dispatch(self, m: mavlink2.MAVLink_message, addr: Addr | None, now_s: float) -> None:
        if m.get_srcSystem() in self.peer_system_ids:
            self._on_peer(m, now_s)
            return
        if m.get_srcSystem() != self.target_system_id:
            self._reject("gated", f"not from target system {self.target_system_id}", m)
            return
        if addr is not None:
            self.target_addr = addr
        kind = m.get_type()
        try:
            if kind == "FOLLOW_TARGET":
                meas = self._from_follow_target(m, now_s)
            elif kind == "GLOBAL_POSITION_INT":
                meas = self._from_global_position_int(m, now_s)
            else:
                self._codec.counters.received += 1  # e.g. its heartbeat
                return
        except _Invalid as exc:
            self._reject("invalid_values", str(exc), m)
            return
        why = self._order[kind].check(meas.timestamp_ms)
        if why is not None:  # duplicated or reordered: never overwrite a newer measurement
            self._reject(order_rejection(why), f"{kind} {why}", m)
            return
        self._codec.counters.received += 1
        meas = self._aged(meas, m)
        self.latest = meas
        self.measurements += 1
        self._events.put(TargetMeasured(meas))

    def _aged(self, meas: TargetMeasurement, m: mavlink2.MAVLink_message,
              ) -> TargetMeasurement:
        """The measurement as old as its sender's signing clock says (module docstring)."""
        signer = self._codec.signer
        age = None if signer is None else signer.sender_age_s(m.get_msgbuf())
        if age is None or age <= SENDER_CLOCK_TOLERANCE_S:
            return meas
        excess = age - SENDER_CLOCK_TOLERANCE_S
        self.aged += 1
        return dataclasses.replace(meas, arrival_s=meas.arrival_s - excess,
                                   sender_age_s=excess)

    def _on_peer(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        if m.get_srcComponent() != PEER_COMPONENT_ID:
            self._reject("gated", "peer traffic not from its autopilot (component 1)", m)
            return
        if m.get_type() != "GLOBAL_POSITION_INT":
            self._codec.counters.received += 1  # e.g. its heartbeat
            return
        try:
            state = self._from_global_position_int(m, now_s)
        except _Invalid as exc:
            self._reject("invalid_values", str(exc), m)
            return
        why = self._peer_order.setdefault(m.get_srcSystem(), StampOrder(UINT32_MS)).check(
            state.timestamp_ms)
        if why is not None:
            self._reject(order_rejection(why), f"peer GLOBAL_POSITION_INT {why}", m)
            return
        self._codec.counters.received += 1
        self.peers[m.get_srcSystem()] = self._aged(state, m)

    def _local_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        if not (all_finite(lat_deg, lon_deg, alt_m) and abs(lat_deg) <= 90.0
                and abs(lon_deg) <= 180.0 and abs(alt_m) < MAX_POSITION_M):
            raise _Invalid(f"impossible position {lat_deg}, {lon_deg}, {alt_m}")
        p_enu = ned_to_enu(self.origin.geodetic_to_ned(lat_deg, lon_deg, alt_m))
        if not (np.all(np.isfinite(p_enu)) and np.linalg.norm(p_enu) <= MAX_POSITION_M):
            raise _Invalid("position too far from the mission origin")
        return p_enu

    def _from_follow_target(self, m: mavlink2.MAVLink_message, now_s: float,
                            ) -> TargetMeasurement:
        caps = int(m.est_capabilities)
        if not caps & CAP_POSITION:
            raise _Invalid("FOLLOW_TARGET without position (est_capabilities bit 0 clear)")
        p_enu = self._local_enu(m.lat * 1e-7, m.lon * 1e-7, float(m.alt))
        v_enu = _vector_enu(m.vel, MAX_SPEED_M_S, "vel") if caps & CAP_VELOCITY else None
        a_enu = None
        if caps & CAP_ACCELERATION:
            a_enu = _vector_enu(m.acc, math.inf, "acc")  # NaN / inf: the message is bad
            if np.linalg.norm(a_enu) > MAX_ACCEL_M_S2:
                # a finite but impossible acceleration (the paper's dithering targets
                # report hundreds of m/s^2) loses only that optional field, which
                # guidance does not use: counted, position and velocity kept
                self.fields_dropped += 1
                a_enu = None
        cov = np.asarray(m.position_cov, dtype=float)
        var = cov[_NED_TO_ENU_AXES] if np.all(np.isfinite(cov)) and np.all(cov > 0) else None
        return TargetMeasurement(now_s, int(m.timestamp), p_enu, v_enu, a_enu, var,
                                 "FOLLOW_TARGET")

    def _from_global_position_int(self, m: mavlink2.MAVLink_message, now_s: float,
                                  ) -> TargetMeasurement:
        p_enu = self._local_enu(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
        v_enu = _vector_enu(np.array([m.vx, m.vy, m.vz], dtype=float) * 0.01, MAX_SPEED_M_S,
                            "velocity")
        return TargetMeasurement(now_s, int(m.time_boot_ms), p_enu, v_enu, None, None,
                                 "GLOBAL_POSITION_INT")


def _vector_enu(v_ned: Sequence[float] | np.ndarray, bound: float, what: str) -> np.ndarray:
    v = np.asarray(v_ned, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise _Invalid(f"non-finite {what}")
    if np.linalg.norm(v) > bound:
        raise _Invalid(f"impossible {what} {v.tolist()}")
    return ned_to_enu(v)
