"""Geodetic <-> local conversion around a mission origin, with pymap3d.

The local frame of MAVLink (LOCAL_POSITION_NED) and of the mission (ENU, via
``guidance.frames``) is a tangent plane at ``origin = (lat_deg, lon_deg, alt_m)``
(WGS-84, altitude above the ellipsoid is taken as AMSL, as PX4 SITL does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d


@dataclass(frozen=True)
class GeodeticOrigin:
    lat_deg: float
    lon_deg: float
    alt_m: float

    def ned_to_geodetic(self, p_ned_m: np.ndarray) -> tuple[float, float, float]:
        """Local NED (m) -> (lat deg, lon deg, alt m)."""
        n, e, d = (float(x) for x in p_ned_m)
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, self.lat_deg, self.lon_deg, self.alt_m)
        return float(lat), float(lon), float(alt)

    def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        """(lat deg, lon deg, alt m) -> local NED (m)."""
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m,
                                       self.lat_deg, self.lon_deg, self.alt_m)
        return np.array([float(n), float(e), float(d)])
