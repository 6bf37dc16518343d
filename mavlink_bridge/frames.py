"""Frames, converted in one place: the paper's z-up scenario frame, NED, and geodetic.

* **Scenario frame** (the paper's, every algorithm's): x east, y north, z up, metres, origin
  at a :class:`Site`'s geodetic origin, raised by ``Site.z0_height`` so that the paper's
  ``z = 0`` starts are in the air.
* **NED**: north, east, down, metres (MAVLink's LOCAL_NED; each autopilot's own origin).
* **Geodetic**: latitude, longitude in degrees (WGS 84), altitude in metres above mean sea
  level as GLOBAL_POSITION_INT reports it (the ellipsoid/geoid difference is ignored: it is the
  same for every vehicle of a site, so distances between vehicles do not see it).

The geodetic maths is pymap3d's (``geodetic2ned`` / ``ned2geodetic``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

SITL_HOME = (-35.363261, 149.165230, 584.0)
"""ArduPilot SITL's default home (CMAC, Canberra): latitude, longitude (deg), altitude AMSL (m)."""


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """(x east, y north, z up) -> (north, east, down), for points or vectors ``(..., 3)``."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """(north, east, down) -> (x east, y north, z up), for points or vectors ``(..., 3)``."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


@dataclass(frozen=True)
class Site:
    """Where a scenario's frame sits in the world (a scenario file's ``[site]`` table).

    ``latitude``, ``longitude`` (deg) and ``altitude`` (m AMSL) are the ground point under the
    scenario's origin; ``z0_height`` (m) is how high above that ground the scenario's z = 0 is.
    """

    latitude: float = SITL_HOME[0]
    longitude: float = SITL_HOME[1]
    altitude: float = SITL_HOME[2]
    z0_height: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.latitude) and -90.0 < self.latitude < 90.0):
            raise ValueError(f"site latitude must be in (-90, 90) degrees, got {self.latitude}")
        if not (math.isfinite(self.longitude) and -180.0 <= self.longitude <= 180.0):
            raise ValueError(f"site longitude must be in [-180, 180] degrees, got {self.longitude}")
        if not math.isfinite(self.altitude) or not math.isfinite(self.z0_height):
            raise ValueError("site altitude and z0_height must be finite numbers of metres")

    def to_geodetic(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Scenario points ``(..., 3)`` -> (latitude deg, longitude deg, altitude m AMSL)."""
        xyz = np.asarray(xyz, dtype=float)
        ned = enu_to_ned(xyz)
        lat, lon, alt = pymap3d.ned2geodetic(
            ned[..., 0], ned[..., 1], ned[..., 2] - self.z0_height,
            self.latitude, self.longitude, self.altitude, deg=True,
        )
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)

    def from_geodetic(self, lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> np.ndarray:
        """(latitude deg, longitude deg, altitude m AMSL) -> scenario points ``(..., 3)``."""
        n, e, d = pymap3d.geodetic2ned(
            np.asarray(lat, dtype=float), np.asarray(lon, dtype=float), np.asarray(alt, dtype=float),
            self.latitude, self.longitude, self.altitude, deg=True,
        )
        ned = np.stack([np.asarray(n), np.asarray(e), np.asarray(d) + self.z0_height], axis=-1)
        return ned_to_enu(ned)

    def ground_to_geodetic(self, north: np.ndarray, east: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points on the site's ground plane, metres north/east of its origin -> geodetic."""
        lat, lon, alt = pymap3d.ned2geodetic(
            np.asarray(north, float), np.asarray(east, float), np.zeros_like(np.asarray(north, float)),
            self.latitude, self.longitude, self.altitude, deg=True,
        )
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def geodetic_offset_ned(lat: float, lon: float, alt: float, lat0: float, lon0: float, alt0: float) -> np.ndarray:
    """NED metres of a geodetic point from the geodetic origin ``(lat0, lon0, alt0)``."""
    return np.array(pymap3d.geodetic2ned(lat, lon, alt, lat0, lon0, alt0, deg=True), dtype=float)


def ned_offset_geodetic(ned: np.ndarray, lat0: float, lon0: float, alt0: float) -> tuple[float, float, float]:
    """Geodetic point ``ned`` metres from the origin ``(lat0, lon0, alt0)``."""
    n, e, d = (float(c) for c in np.asarray(ned, dtype=float))
    lat, lon, alt = pymap3d.ned2geodetic(n, e, d, lat0, lon0, alt0, deg=True)
    return float(lat), float(lon), float(alt)
