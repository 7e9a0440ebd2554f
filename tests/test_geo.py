"""geo.py: ENU <-> WGS84 <-> NED round trips, degE7 rounding, heights relative to home."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mbpf_uav.geo import (
    GeoOrigin,
    deg_to_e7,
    e7_to_deg,
    enu_to_geodetic,
    enu_to_ned,
    geodetic_to_enu,
    ned_to_enu,
)

ZURICH = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)

origins = st.builds(
    lambda lat, lon, alt: GeoOrigin(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt),
    st.floats(-80.0, 80.0),
    st.floats(-179.0, 179.0),
    st.floats(-100.0, 4000.0),
)
offsets = st.tuples(st.floats(-10_000, 10_000), st.floats(-10_000, 10_000), st.floats(-50, 500))


@settings(max_examples=150, deadline=None)
@given(origins, offsets)
def test_round_trip_through_degE7_stays_under_1_cm_within_10_km(origin, p):
    enu = np.array([p])
    lat, lon, alt = enu_to_geodetic(origin, enu)
    lat_q = [e7_to_deg(deg_to_e7(v)) for v in lat]
    lon_q = [e7_to_deg(deg_to_e7(v)) for v in lon]
    back = geodetic_to_enu(origin, lat_q, lon_q, alt)
    assert np.linalg.norm(back - enu) < 0.01


@settings(max_examples=100, deadline=None)
@given(origins, offsets)
def test_float_round_trip_is_exact_to_a_micrometre(origin, p):
    enu = np.array([p])
    back = geodetic_to_enu(origin, *enu_to_geodetic(origin, enu))
    assert np.abs(back - enu).max() < 1e-6


def test_home_maps_to_the_origin_and_heights_are_relative_to_home():
    lat, lon, alt = enu_to_geodetic(ZURICH, np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 42.5]]))
    assert lat.tolist() == pytest.approx([ZURICH.lat_deg] * 2, abs=1e-12)
    assert lon.tolist() == pytest.approx([ZURICH.lon_deg] * 2, abs=1e-12)
    assert alt.tolist() == [0.0, 42.5]


def test_height_never_moves_the_waypoint_on_the_map():
    low, high = np.array([[8000.0, -6000.0, 0.0]]), np.array([[8000.0, -6000.0, 400.0]])
    a, b = enu_to_geodetic(ZURICH, low), enu_to_geodetic(ZURICH, high)
    assert a[0][0] == b[0][0] and a[1][0] == b[1][0]
    assert b[2][0] - a[2][0] == 400.0


def test_horizontal_positions_agree_with_pymap3d_tangent_plane():
    # A point on the plane at up = 0 is exactly pymap3d's point; distances from home are kept.
    enu = np.array([[1234.5, -987.6, 0.0]])
    lat, lon, _ = enu_to_geodetic(ZURICH, enu)
    e, n, u = pymap3d.geodetic2enu(lat[0], lon[0], ZURICH.alt_amsl_m, ZURICH.lat_deg, ZURICH.lon_deg,
                                   ZURICH.alt_amsl_m)
    assert math.hypot(e - 1234.5, n + 987.6) < 1e-3  # the level point sits 0.2 m below the plane
    assert u < 0


def test_north_is_latitude_and_east_is_longitude():
    lat, lon, _ = enu_to_geodetic(ZURICH, np.array([[0.0, 1000.0, 0.0], [1000.0, 0.0, 0.0]]))
    assert lat[0] > ZURICH.lat_deg and lon[0] == pytest.approx(ZURICH.lon_deg, abs=1e-12)
    assert lon[1] > ZURICH.lon_deg and lat[1] == pytest.approx(ZURICH.lat_deg, abs=1e-6)
    # 1 km north is about 1/111.2 degree of latitude
    assert (lat[0] - ZURICH.lat_deg) * 111_200 == pytest.approx(1000.0, rel=5e-3)


def test_ned_is_a_pure_axis_swap_and_its_own_inverse():
    enu = np.array([[1.0, 2.0, 3.0], [-4.0, 5.5, -6.0]])
    ned = enu_to_ned(enu)
    assert ned.tolist() == [[2.0, 1.0, -3.0], [5.5, -4.0, 6.0]]
    assert ned_to_enu(ned).tolist() == enu.tolist()
    assert enu_to_ned(np.array([1.0, 2.0, 3.0])).tolist() == [2.0, 1.0, -3.0]


@pytest.mark.parametrize(
    ("deg", "e7"),
    [
        (47.3977419, 473977419),
        (-35.3632617, -353632617),
        (0.00000006, 1),  # truncation would give 0
        (-0.00000006, -1),  # truncation would give 0
        (8.54559399999, 85455940),
        (180.0, 1800000000),
        (-90.0, -900000000),
    ],
)
def test_deg_to_e7_rounds_to_nearest(deg, e7):
    assert deg_to_e7(deg) == e7
    assert isinstance(deg_to_e7(deg), int)
    assert abs(e7_to_deg(e7) - deg) <= 0.5e-7 + 1e-12


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_deg_to_e7_refuses_non_finite(bad):
    with pytest.raises(ValueError, match="non-finite"):
        deg_to_e7(bad)


def test_enu_shape_is_checked():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        enu_to_geodetic(ZURICH, np.zeros((4, 2)))
