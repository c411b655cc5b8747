"""The vehicle link and target source a mission's ``link`` block asks for.

Chooses the backend (:mod:`companion.link.pymavlink_backend` or
:mod:`companion.link.mavsdk_backend`) behind the :class:`~companion.link.interface.VehicleLink`
interface; the daemon only ever sees the interface.

:func:`parse_link_url` is the one parser of link URLs: the CLI calls it at parse time
(exit 2 naming the flag, ``docs/spec/cli.md``) and both factories call it before a backend
is built, so a URL the CLI accepts is one every backend accepts. The accepted forms are the
rows of :data:`URL_SCHEMES`; a new transport (serial, TCP: issue 17) is one more row.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from companion.link.interface import BACKENDS, TargetSource, UdpUrl, VehicleLink
from companion.link.pymavlink_backend import PymavlinkTargetSource, PymavlinkVehicleLink
from companion.mavlink.signing import Signer
from companion.mission.model import LinkSpec

__all__ = ["URL_SCHEMES", "LinkUrl", "LinkUrlError", "UrlScheme", "create_target_source",
           "create_vehicle_link", "parse_link_url"]

LinkUrl = UdpUrl  # issue 17: a union with the serial and TCP forms


class LinkUrlError(ValueError):
    """A link URL no backend accepts: its message says what is wrong and the accepted forms."""


@dataclass(frozen=True)
class UrlScheme:
    """One accepted URL form: ``form`` for messages, ``parse(rest)`` for what follows ``://``
    (raises :class:`LinkUrlError` with the reason, without the URL)."""

    form: str
    parse: Callable[[str], LinkUrl]


_HOST_PORT = re.compile(r"^([^:/\s]*):([0-9]+)$")
_HOSTNAME = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)(\.(?!-)[A-Za-z0-9-]{1,63}(?<!-))*$")
MAX_PORT = 65535


def _host(text: str) -> str:
    """An IPv4 address (dotted quad) or a DNS name; ``localhost`` is ``127.0.0.1``."""
    if text == "localhost":
        return "127.0.0.1"
    if re.fullmatch(r"[0-9.]+", text):
        try:
            return str(ipaddress.IPv4Address(text))
        except ValueError:
            raise LinkUrlError(f"host {text!r} is not an IPv4 address") from None
    if len(text) > 253 or not _HOSTNAME.match(text):
        raise LinkUrlError(f"host {text!r} is not an IPv4 address or a host name")
    return text


def _udp(mode: str) -> Callable[[str], LinkUrl]:
    def parse(rest: str) -> LinkUrl:
        m = _HOST_PORT.match(rest)
        if m is None:
            raise LinkUrlError("expected HOST:PORT after the scheme")
        host_text, port_text = m.groups()
        if len(port_text) > 5:
            raise LinkUrlError(f"port {port_text} has more than 5 digits")
        if int(port_text) > MAX_PORT:
            raise LinkUrlError(f"port {port_text} is out of range (0-{MAX_PORT})")
        port = int(port_text)
        if mode == "udpout" and port == 0:
            raise LinkUrlError("port 0: udpout needs the peer's port (1-65535)")
        if not host_text:
            if mode == "udpout":
                raise LinkUrlError("udpout needs the peer's host")
            host_text = "0.0.0.0"  # udpin: listen on every interface
        return UdpUrl(mode, _host(host_text), port)

    return parse


# scheme -> form and parser; udpin binds HOST:PORT (empty host: every interface, port 0: a
# free port), udpout sends to HOST:PORT first (docs/spec/cli.md, docs/spec/mavlink-notes.md)
URL_SCHEMES: dict[str, UrlScheme] = {
    "udpin": UrlScheme("udpin://HOST:PORT", _udp("udpin")),
    "udpout": UrlScheme("udpout://HOST:PORT", _udp("udpout")),
}


def parse_link_url(url: str) -> LinkUrl:
    """The link URL ``url`` as a backend takes it; raises :class:`LinkUrlError` naming the
    URL and what is wrong (malformed, unknown scheme, bad host, port out of range)."""
    forms = ", ".join(s.form for s in URL_SCHEMES.values())
    if not isinstance(url, str) or "://" not in url:
        raise LinkUrlError(f"{url!r}: expected {forms}")
    scheme, rest = url.split("://", 1)
    entry = URL_SCHEMES.get(scheme)
    if entry is None:
        raise LinkUrlError(f"{url!r}: unknown scheme {scheme!r}; expected {forms}")
    try:
        return entry.parse(rest)
    except LinkUrlError as exc:
        raise LinkUrlError(f"{url!r}: {exc}") from None


def create_vehicle_link(link: LinkSpec, *, backend: str | None = None,
                        url: str | None = None, tlog_path: str | Path | None = None,
                        system_id: int = 245, signer: Signer | None = None) -> VehicleLink:
    """The vehicle link a mission's ``link`` block asks for (``backend`` overrides it).

    ``signer`` (:func:`companion.mavlink.signing.link_signers`) signs the link; a mission with
    a ``link.signing_key`` needs one, and the MAVSDK backend cannot sign here. The URL
    (``url`` or the mission's) goes through :func:`parse_link_url` first."""
    name = backend or link.backend
    parse_link_url(url or link.vehicle_url)
    if link.signing_key is not None and signer is None:
        raise ValueError("the mission has link.signing_key: pass a signer "
                         "(companion.mavlink.signing.link_signers)")
    if name == "pymavlink":
        return PymavlinkVehicleLink(url or link.vehicle_url, system_id=system_id,
                                    tlog_path=tlog_path, signer=signer)
    if signer is not None:
        raise ValueError(f"MAVLink signing is not supported with the {name!r} backend; "
                         "use pymavlink")
    if name == "mavsdk":
        # mavsdk loads its C library on import: only when this backend is asked for
        from companion.link.mavsdk_backend import MavsdkVehicleLink

        return MavsdkVehicleLink(url or link.vehicle_url, system_id=system_id)
    raise ValueError(f"unknown link backend {name!r}; expected one of {BACKENDS}")


def create_target_source(link: LinkSpec, *, url: str | None = None,
                         tlog_path: str | Path | None = None,
                         system_id: int = 245, signer: Signer | None = None,
                         peer_system_ids: Sequence[int] = ()) -> TargetSource:
    """The target telemetry source of a mission's ``link`` block (always pymavlink);
    ``signer`` as for :func:`create_vehicle_link`."""
    parse_link_url(url or link.target_url)
    if link.signing_key is not None and signer is None:
        raise ValueError("the mission has link.signing_key: pass a signer "
                         "(companion.mavlink.signing.link_signers)")
    return PymavlinkTargetSource(url or link.target_url, origin=link.origin,
                                 target_system_id=link.target_system_id,
                                 system_id=system_id, tlog_path=tlog_path, signer=signer,
                                 peer_system_ids=peer_system_ids)
