"""Where each simulated vehicle boots: its home (and EKF origin), from a line or a JSON file."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from mavlink_bridge.frames import SITL_HOME, ned_offset_geodetic


@dataclass(frozen=True)
class Home:
    """A vehicle's boot point: latitude, longitude (deg), altitude (m AMSL), heading (deg)."""

    latitude: float
    longitude: float
    altitude: float
    heading: float = 0.0

    def __post_init__(self) -> None:
        for name in ("latitude", "longitude", "altitude", "heading"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ValueError(f"home {name} must be a finite number, got {value!r}")
        if not -90.0 < self.latitude < 90.0:
            raise ValueError(f"home latitude must be in (-90, 90) degrees, got {self.latitude}")
        if not -180.0 <= self.longitude <= 180.0:
            raise ValueError(f"home longitude must be in [-180, 180] degrees, got {self.longitude}")


def as_home(value: "Home | dict | tuple | list") -> Home:
    """A :class:`Home` from a Home, a ``{"latitude", "longitude", "altitude", "heading"?}`` mapping
    (the homes file's entries) or a ``(lat, lon, alt[, heading])`` sequence."""
    if isinstance(value, Home):
        return value
    if isinstance(value, dict):
        return Home(value["latitude"], value["longitude"], value["altitude"], value.get("heading", 0.0))
    return Home(*value)


def homes_on_line(count: int, origin: tuple[float, float, float] = SITL_HOME, spacing: float = 5.0,
                  heading: float = 0.0) -> list[Home]:
    """``count`` homes on a line going east from ``origin`` (lat, lon, alt), ``spacing`` metres apart."""
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    if not (math.isfinite(spacing) and spacing >= 0.0):
        raise ValueError(f"spacing must be a non-negative number of metres, got {spacing}")
    lat0, lon0, alt0 = (float(v) for v in origin)
    Home(lat0, lon0, alt0)  # validates the origin
    out = []
    for i in range(count):
        lat, lon, _ = ned_offset_geodetic((0.0, i * spacing, 0.0), lat0, lon0, alt0)
        out.append(Home(lat, lon, alt0, heading))
    return out


def load_homes(path: str | Path) -> list[Home]:
    """Homes from a JSON list of ``{"latitude", "longitude", "altitude", "heading"?}`` objects."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read homes file {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"homes file {path} is not valid JSON: {exc.msg} at line {exc.lineno}") from None
    if not isinstance(data, list) or not data:
        raise ValueError(f"homes file {path} must hold a non-empty JSON list of objects")
    homes = []
    for k, item in enumerate(data):
        if not isinstance(item, dict):
            raise ValueError(f"homes file {path}: entry {k} is not an object")
        missing = [key for key in ("latitude", "longitude", "altitude") if key not in item]
        if missing:
            raise ValueError(f"homes file {path}: entry {k} lacks {', '.join(missing)}")
        unknown = sorted(set(item) - {"latitude", "longitude", "altitude", "heading"})
        if unknown:
            raise ValueError(f"homes file {path}: entry {k} has unknown keys {', '.join(unknown)}")
        try:
            homes.append(Home(item["latitude"], item["longitude"], item["altitude"], item.get("heading", 0.0)))
        except ValueError as exc:
            raise ValueError(f"homes file {path}: entry {k}: {exc}") from None
    return homes
