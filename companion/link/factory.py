"""The vehicle link and target source a mission's ``link`` block asks for.

Chooses the backend (:mod:`companion.link.pymavlink_backend` or
:mod:`companion.link.mavsdk_backend`) behind the :class:`~companion.link.interface.VehicleLink`
interface; the daemon only ever sees the interface.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from companion.link.interface import BACKENDS, TargetSource, VehicleLink
from companion.link.pymavlink_backend import PymavlinkTargetSource, PymavlinkVehicleLink
from companion.mavlink.signing import Signer
from companion.mission.model import LinkSpec

__all__ = ["create_target_source", "create_vehicle_link"]


def create_vehicle_link(link: LinkSpec, *, backend: str | None = None,
                        url: str | None = None, tlog_path: str | Path | None = None,
                        system_id: int = 245, signer: Signer | None = None) -> VehicleLink:
    """The vehicle link a mission's ``link`` block asks for (``backend`` overrides it).

    ``signer`` (:func:`companion.mavlink.signing.link_signers`) signs the link; a mission with
    a ``link.signing_key`` needs one, and the MAVSDK backend cannot sign here."""
    name = backend or link.backend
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
    if link.signing_key is not None and signer is None:
        raise ValueError("the mission has link.signing_key: pass a signer "
                         "(companion.mavlink.signing.link_signers)")
    return PymavlinkTargetSource(url or link.target_url, origin=link.origin,
                                 target_system_id=link.target_system_id,
                                 system_id=system_id, tlog_path=tlog_path, signer=signer,
                                 peer_system_ids=peer_system_ids)
