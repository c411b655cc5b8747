"""The target telemetry source: a :class:`~companion.mavlink.target_session.TargetSession`
on its own socket, carried by the same asyncio shell as the vehicle link.

Both vehicle-link backends use it for the target (docs/spec/mavlink-notes.md "Target
telemetry"): :class:`PymavlinkTargetSource` implements
:class:`companion.link.interface.TargetSource`, keeps the latest measurement, wakes
``wait_target`` callers and feeds every ``measurements()`` consumer its own bounded
queue.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Sequence
from pathlib import Path

from companion.link.interface import LinkError, Pulse
from companion.link.udp_shell import UdpShell
from companion.mavlink.events import Event, LinkCounters, TargetMeasured, TargetMeasurement
from companion.mavlink.protocol import COMPANION_COMPONENT_ID, DEFAULT_SYSTEM_ID
from companion.mavlink.signing import Signer
from companion.mavlink.target_session import TargetSession
from companion.mission.model import LinkSpec
from guidance.geodesy import GeodeticOrigin

__all__ = ["PymavlinkTargetSource"]


class PymavlinkTargetSource:
    """:class:`companion.link.interface.TargetSource`: a :class:`TargetSession` on a socket."""

    def __init__(self, url: str, link: LinkSpec | None = None, *,
                 origin: GeodeticOrigin | Sequence[float] | None = None,
                 target_system_id: int | None = None, system_id: int = DEFAULT_SYSTEM_ID,
                 component_id: int = COMPANION_COMPONENT_ID,
                 tlog_path: str | Path | None = None, queue_size: int = 256,
                 signer: Signer | None = None, peer_system_ids: Sequence[int] = ()) -> None:
        """``origin`` and ``target_system_id`` default to those of ``link`` (a mission's
        ``link`` block); one of the two ways must give them. ``signer`` signs the link
        and requires signed target traffic; ``peer_system_ids``: the other vehicles
        whose positions arrive here (synchronous arrival, :meth:`peers`)."""
        if origin is None:
            origin = link.origin if link is not None else None
        if target_system_id is None:
            target_system_id = link.target_system_id if link is not None else None
        if origin is None or target_system_id is None:
            raise ValueError("give a LinkSpec or both origin and target_system_id")
        self._shell = UdpShell(
            lambda now: TargetSession(origin=origin, target_system_id=target_system_id,
                                      now_s=now, system_id=system_id,
                                      component_id=component_id, signer=signer,
                                      peer_system_ids=peer_system_ids),
            url, self._on_event, tlog_path)
        self._pulse = Pulse()
        self._latest: TargetMeasurement | None = None
        self._seq = 0
        self._queues: list[asyncio.Queue[TargetMeasurement | None]] = []
        self._queue_size = queue_size

    @property
    def session(self) -> TargetSession:
        core = self._shell.core
        if not isinstance(core, TargetSession):
            raise LinkError("CLOSED", "session", "call open() first")
        return core

    @property
    def local_address(self) -> tuple[str, int]:
        return self._shell.local_address

    async def open(self) -> None:
        """Bind the socket; measurements are collected from then on."""
        await self._shell.open()

    start = open  # the name companion.daemon.run uses

    def _on_event(self, event: Event) -> None:
        if isinstance(event, TargetMeasured):
            self._latest = event.measurement
            self._seq += 1
            self._broadcast(event.measurement)
            self._pulse.fire()

    def _broadcast(self, item: TargetMeasurement | None) -> None:
        for q in self._queues:
            if q.full():  # a slow consumer loses the oldest, never blocks us
                q.get_nowait()
            q.put_nowait(item)

    def latest_target(self) -> TargetMeasurement | None:
        return self._latest

    def peers(self) -> dict[int, TargetMeasurement]:
        """The latest state of each peer vehicle, by system id (arrival time included)."""
        core = self._shell.core
        return dict(core.peers) if isinstance(core, TargetSession) else {}

    async def wait_target(self, timeout_s: float) -> TargetMeasurement:
        """The next measurement after the call."""
        seq = self._seq
        await self._pulse.wait_until(lambda: self._seq != seq, timeout_s, "wait_target()",
                                     "target measurement")
        assert self._latest is not None
        return self._latest

    async def measurements(self) -> AsyncIterator[TargetMeasurement]:
        """Every measurement from now on (bounded queue, oldest dropped if slow).

        Ends when the source is closed. Waiting for the next item is not bounded
        here: bound it in the consumer (``asyncio.timeout`` around ``anext``).
        """
        q: asyncio.Queue[TargetMeasurement | None] = asyncio.Queue(self._queue_size)
        self._queues.append(q)
        try:
            while not self._shell.closed:
                item = await q.get()
                if item is None:
                    return
                yield item
        finally:
            with contextlib.suppress(ValueError):
                self._queues.remove(q)

    def counters(self) -> dict[str, object]:
        core = self._shell.core
        out = core.counters() if isinstance(core, TargetSession) else LinkCounters().as_dict()
        out.update(self._shell.counters())  # tlog_errors, tlog_dropped
        return out

    async def close(self) -> None:
        self._shell.close()
        self._broadcast(None)
        self._pulse.fire()
        await asyncio.sleep(0)
