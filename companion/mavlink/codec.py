"""The MAVLink 2 codec of a sans-I/O session: parse one datagram, pack one message.

pymavlink's generated ``MAVLink`` class is used only to parse and to pack, never with
a file or socket (docs/spec/style-anchors.md §1). Under signing
(docs/spec/mavlink-notes.md "Message signing") every packed message is signed and
:meth:`MavlinkCodec.authenticate` checks each parsed one with its
:class:`companion.mavlink.signing.Signer`.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.events import LinkCounters
from companion.mavlink.signing import Signer

__all__ = ["MAX_DATAGRAM_BYTES", "MavlinkCodec"]

# A MAVLink 2 packet is at most 280 bytes (293 signed); autopilots, routers and the
# harness send one (at most a few) per datagram. A longer datagram is malformed and is
# refused whole without parsing: pure-Python parsing costs ~4 us a byte, so a 60 kB
# datagram would cost a quarter of a second of the flight loop (bounded work per datagram).
MAX_DATAGRAM_BYTES = 8192


class MavlinkCodec:
    """pymavlink's generated ``MAVLink`` class used only to parse and to pack.

    Parsing uses ``robust_parsing`` (bad bytes become BAD_DATA, never an exception).
    Each UDP datagram is parsed on its own: bytes a datagram leaves unparsed (a
    truncated packet) are dropped with it, so they cannot corrupt the next datagram.
    Packing does what ``MAVLink.send`` does without its ``file``: pack, bump ``seq``.
    With a ``signer``, packing signs and :meth:`authenticate` checks each parsed packet.
    A datagram longer than :data:`MAX_DATAGRAM_BYTES` is refused whole, unparsed.
    """

    def __init__(self, system_id: int, component_id: int, signer: Signer | None = None,
                 ) -> None:
        if not (1 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError(f"bad MAVLink identity {system_id}/{component_id}")
        self.system_id = system_id
        self.component_id = component_id
        self._tx = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx = self._new_parser()
        self.counters = LinkCounters()
        self.signer = signer
        if signer is not None:
            signer.attach(self._tx)

    def authenticate(self, m: mavlink2.MAVLink_message) -> str | None:
        """The ``rejected`` reason of a parsed message under signing, None if good."""
        if self.signer is None:
            return None
        return self.signer.check(m.get_msgbuf())

    def close(self) -> None:
        """Persist the signing timestamp (if signing)."""
        if self.signer is not None:
            self.signer.close()

    @staticmethod
    def _new_parser() -> mavlink2.MAVLink:
        rx = mavlink2.MAVLink(None)
        rx.robust_parsing = True
        return rx

    def decode(self, data: bytes) -> tuple[list[mavlink2.MAVLink_message], str | None]:
        """Messages of one datagram, and why part of it was malformed (None if clean)."""
        bad: str | None = None
        if len(data) > MAX_DATAGRAM_BYTES:
            return [], f"datagram of {len(data)} bytes (at most {MAX_DATAGRAM_BYTES})"
        try:
            found = self._rx.parse_buffer(bytes(data)) or []
        except Exception as exc:  # hostile input never raises (docs/spec/style-anchors.md §1)
            found, bad = [], f"parser error: {exc}"
        good = []
        for m in found:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                bad = bad or str(m.reason)
            elif isinstance(m, mavlink2.MAVLink_unknown):
                bad = bad or f"unknown message {m.get_type()}"
            else:
                good.append(m)
        if self._rx.buf_len() > 0:
            bad = bad or "truncated packet"
        if bad is not None:
            self._rx = self._new_parser()
        return good, bad

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        if self.signer is not None:
            self.signer.before_pack(self._tx)
        buf = msg.pack(self._tx)
        self._tx.seq = (self._tx.seq + 1) % 256
        return bytes(buf)

