"""The asyncio shell around a sans-I/O MAVLink core: one UDP socket, one timer.

This is the only place with sockets for the pymavlink backend (docs/spec/style-anchors.md
§1): a :class:`UdpShell` (asyncio ``DatagramProtocol``) feeds a core
(:class:`~companion.mavlink.session.MavlinkSession` or
:class:`~companion.mavlink.target_session.TargetSession`), sends what it hands back
and arms one ``loop.call_at`` timer at ``core.get_timer()``. It uses the loop's
monotonic ``loop.time()`` only.

URLs (MAVSDK style, docs/spec/mavlink-notes.md "Identities and ports"): ``udpin://HOST:PORT``
binds and replies to the vehicle's address (before a vehicle was heard: to the last
sender); ``udpout://HOST:PORT`` sends to that address from an ephemeral port. With a
``tlog_path`` every packet the core accepted (authenticated on a signed link, past the
session's validation on any link) and every datagram sent is logged
(:class:`~companion.link.tlog.TlogWriter`, bounded in size and by a free-space floor);
refused traffic is never written, only counted by the core (``rejected``), so an
unauthenticated flood cannot fill the log's disk. A tlog that stopped (full disk,
write error, size bound) never stops the link: :meth:`UdpShell.counters` reports
``tlog_errors`` and ``tlog_dropped``. Only a sender whose datagram the core accepted
becomes the reply address of a ``udpin`` link before the vehicle was heard.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, cast

from companion.link.interface import LinkError, parse_udp_url
from companion.link.tlog import TlogWriter
from companion.mavlink.events import Event
from companion.mavlink.protocol import Addr

__all__ = ["SansIoCore", "UdpShell"]


class SansIoCore(Protocol):
    """The verbs the shell drives (docs/spec/style-anchors.md §1)."""

    def receive_datagram(self, data: bytes, addr: Addr | None, now_s: float,
                         ) -> list[bytes]: ...
    def datagrams_to_send(self, now_s: float) -> list[tuple[bytes, Addr | None]]: ...
    def get_timer(self) -> float: ...
    def next_event(self) -> Event | None: ...


class UdpShell(asyncio.DatagramProtocol):
    """Feed a sans-I/O core from one UDP socket; send its output; one timer."""

    def __init__(self, core_factory: Callable[[float], SansIoCore], url: str,
                 on_events: Callable[[Event], None], tlog_path: str | Path | None,
                 *, tlog_max_bytes: int | None = None,
                 on_tlog_stopped: Callable[[str], None] | None = None) -> None:
        """``tlog_max_bytes``: the tlog's size bound (None: the
        :data:`~companion.link.tlog.TLOG_MAX_BYTES` default); ``on_tlog_stopped(why)``
        is called once, from :meth:`service`, when the tlog stops."""
        self.url = parse_udp_url(url)
        self._core_factory = core_factory
        self._on_event = on_events
        self._tlog_path = tlog_path
        self._tlog_max_bytes = tlog_max_bytes
        self._on_tlog_stopped = on_tlog_stopped
        self._tlog_stop_told = False
        self.core: SansIoCore | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._tlog: TlogWriter | None = None
        self._last_sender: Addr | None = None
        self._remote: Addr | None = ((self.url.host, self.url.port)
                                     if self.url.mode == "udpout" else None)
        self.datagrams_sent = 0
        self.datagrams_unsent = 0  # nobody to send to yet (udpin before any peer)
        self.send_errors = 0
        self.closed = False

    async def open(self) -> None:
        if self._transport is not None:
            return
        if self.closed:
            raise LinkError("CLOSED", "open()")
        loop = asyncio.get_running_loop()
        self._loop = loop
        if self.url.mode == "udpin":
            local = (self.url.host, self.url.port)
        else:  # an ephemeral port on the interface that reaches the remote
            local = ("127.0.0.1" if self.url.host.startswith("127.") else "0.0.0.0", 0)
        try:
            await loop.create_datagram_endpoint(lambda: self, local_addr=local)
        except OSError as exc:
            raise LinkError("BIND_ERROR", "open()", f"{self.url}: {exc}") from exc
        self.core = self._core_factory(loop.time())
        if self._tlog_path is not None:
            bound = {} if self._tlog_max_bytes is None else {"max_bytes": self._tlog_max_bytes}
            self._tlog = TlogWriter(self._tlog_path, loop.time(), **bound)
        self.service()

    @property
    def local_address(self) -> tuple[str, int]:
        if self._transport is None:
            raise LinkError("CLOSED", "local_address", "the socket is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return str(host), int(port)

    def now(self) -> float:
        if self._loop is None:
            raise LinkError("CLOSED", "now()", "the socket is not open")
        return self._loop.time()

    # asyncio.DatagramProtocol
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # CPython 3.11's selector datagram transport does not subclass DatagramTransport
        self._transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        if self.core is None or self.closed:
            return
        now = self.now()
        accepted = self.core.receive_datagram(data, addr, now)
        if accepted:
            self._last_sender = addr
            if self._tlog is not None:
                for packet in accepted:
                    self._tlog.write(packet, now)
        self.service()

    def error_received(self, exc: Exception) -> None:
        self.send_errors += 1  # e.g. ICMP port unreachable while the peer is not up yet

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None

    def service(self) -> float:
        """Send what the core has, hand its events over, re-arm the timer; returns now."""
        now = self.now()
        if self.core is None or self.closed:
            return now
        for data, addr in self.core.datagrams_to_send(now):
            dest = addr or self._remote or self._last_sender
            if dest is None or self._transport is None:
                self.datagrams_unsent += 1
                continue
            # the core only hands back addresses this shell gave it: asyncio's tuples
            self._transport.sendto(data, cast(tuple[Any, ...], dest))
            self.datagrams_sent += 1
            if self._tlog is not None:
                self._tlog.write(data, now)
        while (event := self.core.next_event()) is not None:
            self._on_event(event)
        if self._tlog is not None:
            self._tlog.maybe_flush(now)
            if self._tlog.stopped is not None and not self._tlog_stop_told:
                self._tlog_stop_told = True
                if self._on_tlog_stopped is not None:
                    self._on_tlog_stopped(self._tlog.stopped)
        if self._timer is not None:
            self._timer.cancel()
        assert self._loop is not None
        self._timer = self._loop.call_at(max(self.core.get_timer(), now + 1e-3), self.service)
        return now

    def counters(self) -> dict[str, int]:
        """``tlog_errors`` / ``tlog_dropped`` (zero without a tlog)."""
        if self._tlog is None:
            return {"tlog_errors": 0, "tlog_dropped": 0}
        return self._tlog.counters()

    @property
    def tlog(self) -> TlogWriter | None:
        return self._tlog

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._transport is not None:
            self._transport.close()
        if self._tlog is not None:
            self._tlog.close()
        close_core = getattr(self.core, "close", None)
        if close_core is not None:
            close_core()  # persists the signing timestamp
