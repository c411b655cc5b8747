"""One MAVLink link of the SITL harness (:class:`Wire`): its UDP socket, parser and packer
and the faults of each direction, with MAVLink 2 signing (``docs/spec/mavlink-notes.md``).

Incoming datagrams are parsed with pymavlink's ``MAVLink.parse_buffer``
(``robust_parsing``, one parser per link, reset after a datagram that ends inside a
frame so one truncated packet cannot swallow the next). With a signing key the parser
is a :class:`SigningParser`, which checks a signature before it trusts the packet's
timestamp.
"""

from __future__ import annotations

import hashlib
import hmac
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_harness.faults import FaultConfig, FaultInjector, mavlink_message_id
from sitl_harness.signing_clock import UNITS_PER_S, SigningClock, signing_now
from sitl_harness.udp import Endpoint, UdpLink

MAX_BEHIND_S = 60  # a signed packet more than a minute behind our clock: replayed


class SigningParser(mavlink.MAVLink):
    """pymavlink's parser with its signature check replaced by one that verifies the
    signature *before* a stream's timestamp moves.

    pymavlink's own ``check_signature`` stores the packet's timestamp first, so one
    forged packet with a high timestamp would make the harness refuse the genuine
    stream from then on. Here: the 48-bit signature must match
    (``sha256(key + frame up to the timestamp)``), then the timestamp must be newer
    than the stream's (link id, system, component) last and not more than a minute
    behind the local clock. Each refusal's reason is queued in ``refusals``.
    """

    def __init__(self) -> None:
        super().__init__(None, 0, 0)
        self.refusals: list[str] = []

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        frame = bytes(msgbuf)
        digest = hashlib.sha256(key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, frame[-6:]):
            self.refusals.append("bad_signature")
            return False
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream)
        too_old = timestamp + MAX_BEHIND_S * UNITS_PER_S < signing_now(time.time())
        if too_old or (last is not None and timestamp <= last):
            self.refusals.append("replayed")
            return False
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True


def is_signature_reject(msg: mavlink.MAVLink_message) -> bool:
    """A BAD_DATA the parser made of a packet whose signature it refused."""
    return msg.get_type() == "BAD_DATA" and "signature" in str(getattr(msg, "reason", ""))


class Wire:
    """One link: socket, parser, packer and the faults of each direction.

    With a signing key the packer signs (timestamps from the harness's
    :class:`~sitl_harness.signing_clock.SigningClock`, set before every packet) and the
    parser (pymavlink's, with :class:`SigningParser`'s check; no unsigned packet is
    accepted) refuses what does not authenticate: it arrives as BAD_DATA and is
    counted in ``auth_rejected``, split by kind in ``auth_rejected_by`` (``unsigned``,
    ``bad_signature``, ``replayed``: the companion's ``rejected`` names).
    """

    def __init__(self, name: str, endpoint: Endpoint, system_id: int, component_id: int,
                 faults: FaultConfig, stream_base: int, signing_key: bytes | None = None,
                 clock: SigningClock | None = None) -> None:
        self.name = name
        self.endpoint = endpoint
        self.udp: UdpLink | None = None
        self._key = signing_key
        self.packer = mavlink.MAVLink(None, system_id, component_id)
        if signing_key is not None:
            self.packer.signing.secret_key = signing_key
            self.packer.signing.sign_outgoing = True
            self.packer.signing.link_id = 0
        self._clock = clock or SigningClock()
        self.auth_rejected = 0
        self.auth_rejected_by: dict[str, int] = {"unsigned": 0, "bad_signature": 0,
                                                 "replayed": 0}
        self.parser = self._new_parser()
        self.fault_out = FaultInjector(faults, stream_base, mavlink_message_id)
        self.fault_in = FaultInjector(faults, stream_base + 1, mavlink_message_id)
        self.datagrams_in = 0
        self.truncated = 0
        self.parse_errors = 0

    def _new_parser(self) -> mavlink.MAVLink:
        p = SigningParser() if self._key is not None else mavlink.MAVLink(None, 0, 0)
        p.robust_parsing = True
        if self._key is not None:
            p.signing.secret_key = self._key
            # new streams > 1 min behind our clock are refused
            p.signing.timestamp = signing_now(time.time())
            old = getattr(self, "parser", None)
            if old is not None:  # keep the streams' last timestamps across a reset
                p.signing.stream_timestamps = old.signing.stream_timestamps
        return p

    def parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        parser = self.parser
        msgs = self._parse(data)
        if self._key is not None:
            refusals = iter(getattr(parser, "refusals", ()))
            for m in msgs:
                if is_signature_reject(m):
                    frame = bytes(getattr(m, "data", b"") or b"")
                    signed = (len(frame) > 2 and frame[0] == mavlink.PROTOCOL_MARKER_V2
                              and frame[2] & mavlink.MAVLINK_IFLAG_SIGNED)
                    why = next(refusals, "bad_signature") if signed else "unsigned"
                    self.auth_rejected += 1
                    self.auth_rejected_by[why] += 1
            if isinstance(parser, SigningParser):
                parser.refusals.clear()
        return msgs

    def _parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        self.datagrams_in += 1
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception:  # pymavlink can still raise on odd input; never let it out
            self.parse_errors += 1
            self.parser = self._new_parser()
            return [mavlink.MAVLink_bad_data(bytearray(data), "parser error")]
        if self.parser.buf_len() > 0:  # datagram ended inside a frame
            self.truncated += 1
            self.parser = self._new_parser()
            msgs.append(mavlink.MAVLink_bad_data(bytearray(), "truncated datagram"))
        return msgs

    def pack(self, msg: mavlink.MAVLink_message, as_system: int | None = None) -> bytes:
        if self._key is not None:
            self.packer.signing.timestamp = self._clock.next()
        own = self.packer.srcSystem
        if as_system is not None:
            self.packer.srcSystem = as_system
        try:
            buf = msg.pack(self.packer)
        finally:
            self.packer.srcSystem = own
        self.packer.seq = (self.packer.seq + 1) % 256
        return buf
