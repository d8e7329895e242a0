"""Flat-earth local tangent frame: NED metres about a home point <-> geodetic degrees (WGS84 curvature at home).

Good to about a metre within tens of kilometres of home; :data:`MAX_LOCAL_RANGE_M` is how far from home a
position may be and still be converted (beyond it the flat-earth error grows past what a waypoint tolerates).
"""

from __future__ import annotations

import math

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
#: Farthest distance from home [m] at which the flat-earth frame is used (the error is then about 0.1 %).
MAX_LOCAL_RANGE_M = 100_000.0


class LocalTangent:
    """Flat-earth NED <-> geodetic about a home point (WGS84 radii of curvature at home)."""

    def __init__(self, lat_deg: float, lon_deg: float) -> None:
        self.lat0 = math.radians(lat_deg)
        self.lon0 = math.radians(lon_deg)
        e2 = WGS84_F * (2.0 - WGS84_F)
        w = 1.0 - e2 * math.sin(self.lat0) ** 2
        self.r_north = WGS84_A_M * (1.0 - e2) / w**1.5
        self.r_east = WGS84_A_M / math.sqrt(w) * math.cos(self.lat0)

    def to_geodetic_deg(self, north_m: float, east_m: float) -> tuple[float, float]:
        return (
            math.degrees(self.lat0 + north_m / self.r_north),
            math.degrees(self.lon0 + east_m / self.r_east),
        )

    def to_ned_m(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        return (
            (math.radians(lat_deg) - self.lat0) * self.r_north,
            (math.radians(lon_deg) - self.lon0) * self.r_east,
        )

    def within_range(self, lat_deg: float, lon_deg: float) -> bool:
        """Is a geodetic point finite, valid and close enough to home for this frame?"""
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0):
            return False
        # great-circle distance (haversine) decides, so that the flat-earth error never matters here
        lat, dlat = math.radians(lat_deg), math.radians(lat_deg) - self.lat0
        dlon = math.radians(lon_deg) - self.lon0
        h = math.sin(dlat / 2) ** 2 + math.cos(self.lat0) * math.cos(lat) * math.sin(dlon / 2) ** 2
        return 2.0 * WGS84_A_M * math.asin(min(1.0, math.sqrt(h))) <= MAX_LOCAL_RANGE_M
