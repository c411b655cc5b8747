"""MAVSDK-style UDP endpoints on loopback, as a small asyncio datagram wrapper.

- ``udpin://HOST:PORT``: bind ``HOST:PORT`` and listen; replies go to the last sender
  (nothing is sent before a first datagram arrives, as with MAVSDK and PX4).
- ``udpout://HOST:PORT``: bind an ephemeral loopback port and send to ``HOST:PORT``;
  replies arriving on that socket are received too.

Only ``127.0.0.1`` / ``localhost`` are accepted (and ``0.0.0.0`` as a ``udpin`` bind
address): the harness never talks to another machine. Port ``0`` with ``udpin`` binds
a free port (read it back from :attr:`UdpLink.local_address`).

Received datagrams go to a callback ``on_datagram(data, addr)`` or, without one, to a
bounded queue (:meth:`UdpLink.recv`); a full queue drops the newest datagram and
counts it, so a slow consumer cannot make memory grow.
"""

from __future__ import annotations

import asyncio
import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

LOOPBACK = "127.0.0.1"
_URL = re.compile(r"^(udpin|udpout)://([^:/\s]*):(\d{1,5})$")

Address = tuple[str, int]


class EndpointError(ValueError):
    """A URL the harness does not accept (bad form or not loopback)."""


@dataclass(frozen=True)
class Endpoint:
    mode: str  # "udpin" | "udpout"
    host: str  # numeric, loopback (or 0.0.0.0 for udpin)
    port: int

    @property
    def url(self) -> str:
        return f"{self.mode}://{self.host}:{self.port}"


def parse_url(url: str) -> Endpoint:
    """``udpin://HOST:PORT`` or ``udpout://HOST:PORT`` on loopback; raises EndpointError."""
    m = _URL.match(url.strip()) if isinstance(url, str) else None
    if not m:
        raise EndpointError(f"{url!r}: expected udpin://HOST:PORT or udpout://HOST:PORT")
    mode, host, port_text = m.groups()
    port = int(port_text)
    host = host or ("0.0.0.0" if mode == "udpin" else "")
    if host == "localhost":
        host = LOOPBACK
    allowed = {LOOPBACK, "0.0.0.0"} if mode == "udpin" else {LOOPBACK}
    if host not in allowed:
        raise EndpointError(f"{url!r}: only 127.0.0.1 / localhost"
                            f"{' (or 0.0.0.0)' if mode == 'udpin' else ''} is allowed")
    if not (0 <= port <= 65535) or (mode == "udpout" and port == 0):
        raise EndpointError(f"{url!r}: port out of range")
    return Endpoint(mode, host, port)


@dataclass
class LinkCounters:
    received: int = 0
    sent: int = 0
    queue_dropped: int = 0
    unsent_no_peer: int = 0  # udpin before any client spoke
    send_errors: int = 0


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self._link._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable
        self._link.counters.send_errors += 1


class UdpLink:
    """One open endpoint. Create with :meth:`open`; close with :meth:`close`."""

    def __init__(self, endpoint: Endpoint,
                 on_datagram: Callable[[bytes, Address], None] | None,
                 queue_size: int) -> None:
        self.endpoint = endpoint
        self.counters = LinkCounters()
        self._callback = on_datagram
        self._queue: deque[tuple[bytes, Address]] = deque()
        self._queue_size = max(1, int(queue_size))
        self._wakeup = asyncio.Event()
        self._transport: asyncio.DatagramTransport | None = None
        self._peer: Address | None = (
            (endpoint.host, endpoint.port) if endpoint.mode == "udpout" else None)

    @classmethod
    async def open(cls, endpoint: Endpoint | str,
                   on_datagram: Callable[[bytes, Address], None] | None = None,
                   queue_size: int = 1024) -> UdpLink:
        ep = parse_url(endpoint) if isinstance(endpoint, str) else endpoint
        link = cls(ep, on_datagram, queue_size)
        loop = asyncio.get_running_loop()
        local = (ep.host, ep.port) if ep.mode == "udpin" else (LOOPBACK, 0)
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(link), local_addr=local)
        link._transport = transport
        return link

    @property
    def local_address(self) -> Address:
        assert self._transport is not None
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def peer(self) -> Address | None:
        """Where :meth:`send` goes: the udpout target, or the last udpin sender."""
        return self._peer

    def send(self, data: bytes) -> bool:
        if self._transport is None or self._transport.is_closing():
            return False
        if self._peer is None:
            self.counters.unsent_no_peer += 1
            return False
        try:
            self._transport.sendto(data, self._peer)
        except OSError:
            self.counters.send_errors += 1
            return False
        self.counters.sent += 1
        return True

    async def recv(self, timeout_s: float) -> tuple[bytes, Address] | None:
        """Next queued datagram, or ``None`` after ``timeout_s`` (queue mode only)."""
        if not self._queue:
            self._wakeup.clear()
            try:
                await asyncio.wait_for(self._wakeup.wait(), timeout_s)
            except TimeoutError:
                return None
        return self._queue.popleft() if self._queue else None

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()

    def _on_datagram(self, data: bytes, addr: Address) -> None:
        self.counters.received += 1
        if self.endpoint.mode == "udpin":
            self._peer = (addr[0], addr[1])
        if self._callback is not None:
            self._callback(data, addr)
            return
        if len(self._queue) >= self._queue_size:
            self.counters.queue_dropped += 1
            return
        self._queue.append((data, addr))
        self._wakeup.set()
