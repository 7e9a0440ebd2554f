"""Home position and conversions between local ENU, NED and WGS84 (extended by the export work)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class GeoOrigin:
    """The scenario's home: WGS84 latitude/longitude and altitude above mean sea level."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
