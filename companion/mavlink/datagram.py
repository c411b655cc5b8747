"""What every sans-I/O session does with datagrams, whatever it listens to.

:class:`DatagramSession` decodes each datagram with its
:class:`~companion.mavlink.codec.MavlinkCodec`, authenticates every message under
signing, counts and reports what it refuses (docs/spec/style-anchors.md §1: a peer's
fault becomes a :class:`~companion.mavlink.events.MessageRejected` event plus a
``rejected`` counter of docs/spec/cli.md and never raises) and hands the rest to its
subclass. :class:`EventQueue` is the bounded queue its events wait in.

:meth:`DatagramSession.receive_datagram` returns the raw bytes of the packets it
accepted (authenticated under signing, and counted in ``received`` by a handler: past
every validation gate), so that the shell logs only those (docs/spec/mavlink-notes.md
"Message signing": an unauthenticated flood must not reach the disk).
"""

from __future__ import annotations

from collections import deque

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.codec import MavlinkCodec
from companion.mavlink.events import Event, MessageRejected
from companion.mavlink.protocol import Addr

__all__ = ["MAX_EVENTS", "DatagramSession", "EventQueue"]

MAX_EVENTS = 10_000  # bounded event queue; the oldest are dropped if nobody reads


class EventQueue:
    """Bounded FIFO of events; when full, the oldest is dropped and counted."""

    def __init__(self) -> None:
        self._q: deque[Event] = deque(maxlen=MAX_EVENTS)
        self.dropped = 0

    def put(self, event: Event) -> None:
        if len(self._q) == self._q.maxlen:
            self.dropped += 1
        self._q.append(event)

    def get(self) -> Event | None:
        return self._q.popleft() if self._q else None


class DatagramSession:
    """What every session does with datagrams, whatever it listens to: decode with its
    :class:`MavlinkCodec`, authenticate under signing, count and report what it
    refuses, and hand the rest to the subclass's ``_dispatch(m, addr, now_s)``.
    Subclasses set ``self._codec`` and ``self._events``."""

    _codec: MavlinkCodec
    _events: EventQueue

    def receive_datagram(self, data: bytes, addr: Addr | None, now_s: float) -> list[bytes]:
        """Feed one UDP datagram; the raw bytes of the packets it accepted (empty when
        it refused them all). Never raises on its content."""
        messages, bad = self._codec.decode(data)
        if bad is not None:
            self._reject("malformed", bad)
        accepted: list[bytes] = []
        for m in messages:
            reason = self._codec.authenticate(m)
            if reason is not None:
                self._reject(reason, "signing", m)
                continue
            before = self._codec.counters.received
            self._dispatch(m, addr, now_s)
            if self._codec.counters.received > before:  # a handler took it
                accepted.append(bytes(m.get_msgbuf()))
        return accepted

    def close(self) -> None:
        """Persist the signing timestamp; the session must not be used afterwards."""
        self._codec.close()

    def next_event(self) -> Event | None:
        return self._events.get()

    def counters(self) -> dict[str, object]:
        """docs/spec/cli.md ``link`` counters: ``received`` and ``rejected{...}``."""
        return self._codec.counters.as_dict()

    def _dispatch(self, m: mavlink2.MAVLink_message, addr: Addr | None, now_s: float) -> None:
        raise NotImplementedError

    def _reject(self, reason: str, detail: str = "", m: mavlink2.MAVLink_message | None = None,
                ) -> None:
        self._codec.counters.rejected[reason] += 1
        if m is None:
            self._events.put(MessageRejected(reason, detail))
        else:
            self._events.put(MessageRejected(reason, detail, m.get_type(), m.get_srcSystem(),
                                             m.get_srcComponent()))
