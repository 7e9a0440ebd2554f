"""Home-relative NED metres <-> WGS84, for telemetry and mission items.

pymap3d does the geodesy. Its heights are ellipsoidal; we only ever pass
heights that share the home's datum and read back differences, so AMSL in
means AMSL out.
"""

from __future__ import annotations

import pymap3d


def ned_to_global(
    home: tuple[float, float, float], north_m: float, east_m: float, down_m: float
) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_amsl_m) of a point given in metres from home."""
    lat, lon, alt = pymap3d.ned2geodetic(north_m, east_m, down_m, home[0], home[1], home[2])
    return float(lat), float(lon), float(alt)


def global_to_ned(
    home: tuple[float, float, float], lat_deg: float, lon_deg: float, alt_amsl_m: float
) -> tuple[float, float, float]:
    """(north_m, east_m, down_m) from home of a WGS84 point with AMSL altitude."""
    n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_amsl_m, home[0], home[1], home[2])
    return float(n), float(e), float(d)


def to_deg_e7(deg: float) -> int:
    return int(round(deg * 1e7))
