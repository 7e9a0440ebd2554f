"""Home position and conversions between local ENU, NED and WGS84.

One internal frame: local ENU metres relative to the scenario's home
(x east, y north, z up). WGS84 (missions) and NED (offboard) exist only at
the edges, and only through this module.

Heights. The world model is a local level frame: ``z`` is the height above
home, which is exactly what a MAVLink mission in a relative-altitude frame
(``MAV_FRAME_GLOBAL_RELATIVE_ALT[_INT]``) flies. So ``rel_alt_m == z`` by
definition, and latitude/longitude are those of the point ``(e, n, 0)`` of
the tangent plane at home, computed with pymap3d on the WGS84 ellipsoid. A
vertical line in ENU is a vertical line on the map: climbing does not move
the waypoint (with the plain tangent-plane mapping it would move about
1.6 cm per 100 m of height at 10 km from home, and ``z = 0`` at 10 km would
be 7.8 m "above" home). pymap3d's heights are ellipsoidal; we never use them
as heights, only to find the level point (its ellipsoidal height is home's).
Home's AMSL altitude stands in for its ellipsoidal height: the geoid
separation changes horizontal positions by about ``N/R`` (1e-5, 10 cm at
10 km for N = 60 m), which is below GPS accuracy and cancels in a round trip.

degE7: ``round(deg * 1e7)`` as MISSION_ITEM_INT wants (1.1 cm), never
truncation (which biases every coordinate toward zero by up to 1.1 cm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

_LEVEL_ITERATIONS = 6  # fixed-point steps of the inverse; converges to < 1e-9 m in 3 at 100 km


@dataclass(frozen=True, kw_only=True)
class GeoOrigin:
    """The scenario's home: WGS84 latitude/longitude and altitude above mean sea level."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


def _as_points(enu) -> np.ndarray:
    pts = np.asarray(enu, dtype=float)
    if pts.ndim == 1:
        pts = pts.reshape(1, -1)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"expected ENU points of shape (N, 3), got {np.shape(enu)}")
    return pts


def enu_to_geodetic(origin: GeoOrigin, enu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local ENU metres -> WGS84.

    Parameters
    ----------
    origin : GeoOrigin
    enu : array (N, 3) or (3,)
        East, north, up in metres relative to home.

    Returns
    -------
    lat_deg, lon_deg, rel_alt_m : arrays (N,)
        Latitude and longitude of the level point under each ENU point, and
        the height above home (equal to the ENU ``z``).
    """
    pts = _as_points(enu)
    lat, lon, _ = pymap3d.enu2geodetic(
        pts[:, 0], pts[:, 1], np.zeros(len(pts)), origin.lat_deg, origin.lon_deg, origin.alt_amsl_m
    )
    return np.atleast_1d(np.asarray(lat, float)), np.atleast_1d(np.asarray(lon, float)), pts[:, 2].copy()


def geodetic_to_enu(origin: GeoOrigin, lat_deg, lon_deg, rel_alt_m) -> np.ndarray:
    """WGS84 latitude/longitude and height above home -> local ENU metres (N, 3).

    The exact inverse of :func:`enu_to_geodetic`: finds the point of the
    tangent plane (``up = 0``) with that latitude and longitude by moving
    along the local vertical (a fixed point iteration on the ellipsoidal
    height), then sets ``z = rel_alt_m``.
    """
    lat = np.atleast_1d(np.asarray(lat_deg, dtype=float))
    lon = np.atleast_1d(np.asarray(lon_deg, dtype=float))
    alt = np.atleast_1d(np.asarray(rel_alt_m, dtype=float))
    lat, lon, alt = np.broadcast_arrays(lat, lon, alt)
    h = np.full(lat.shape, float(origin.alt_amsl_m))
    for _ in range(_LEVEL_ITERATIONS):
        e, n, u = pymap3d.geodetic2enu(lat, lon, h, origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
        u = np.asarray(u, dtype=float)
        if np.all(np.abs(u) < 1e-10):
            break
        h = h - u  # the ENU up axis and the local vertical agree to ~d/R: one step gains ~1e-3
    return np.column_stack([np.asarray(e, float).ravel(), np.asarray(n, float).ravel(), alt.ravel()])


def enu_to_ned(enu) -> np.ndarray:
    """(east, north, up) -> (north, east, down): a pure axis swap, same shape."""
    p = np.asarray(enu, dtype=float)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


def ned_to_enu(ned) -> np.ndarray:
    """(north, east, down) -> (east, north, up): a pure axis swap, same shape."""
    p = np.asarray(ned, dtype=float)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


MEAN_EARTH_RADIUS_M = 6_371_008.8  # IUGG mean radius


def distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """The great-circle distance between two places on the mean Earth radius (m).

    pymap3d's haversine angle; within 0.5 % of the ellipsoid's geodesic,
    which is plenty for judging whether two homes are the same field.
    """
    from pymap3d.haversine import anglesep

    return math.radians(float(anglesep(lon1_deg, lat1_deg, lon2_deg, lat2_deg))) * MEAN_EARTH_RADIUS_M


def deg_to_e7(deg: float) -> int:
    """Degrees -> MAVLink degE7 integer, rounded to the nearest (never truncated)."""
    v = float(deg)
    if not math.isfinite(v):
        raise ValueError(f"cannot encode a non-finite angle as degE7 (got {deg!r})")
    return int(round(v * 1e7))


def e7_to_deg(i: int) -> float:
    """MAVLink degE7 integer -> degrees."""
    return int(i) / 1e7
