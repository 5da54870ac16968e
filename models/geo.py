"""The arena on a map: a scenario's geographic origin and the conversion to and from it.

Ground stations plan on a map (QGroundControl's Plan view is global-only, MAVProxy's
``wp load`` files carry latitude and longitude), and expect ``GLOBAL_POSITION_INT``,
``GPS_RAW_INT`` and ``HOME_POSITION`` in degrees. The e-puck has no GNSS: its position is
the arena's, placed on the Earth by the scenario's ``origin`` (the arena's (0, 0) corner,
world x east, y north, on the ground). A scenario that names none gets ``DEFAULT_ORIGIN``,
ArduPilot SITL's default location (Canberra model aircraft club), so that a user of stock
tools sees the robots somewhere familiar rather than at 0 N 0 E, which many GCSs read as
"no position".

The conversion is the local tangent plane at the origin with WGS-84's radii of
curvature there: east = dlon x N cos(lat0), north = dlat x M. Over an arena of at most
100 m (the scenario loader's limit) the error against the ellipsoid is under 1 mm. On the
wire, latitude and longitude travel as integers in 1e-7 degrees (``*_INT`` frames and
messages): 1.1 cm in latitude, which is the resolution of a mission drawn on a map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A_M = 6_378_137.0
WGS84_E2 = 6.694_379_990_14e-3
DEG_E7 = 1e7


@dataclass(frozen=True)
class GeoOrigin:
    """Where the arena's (0, 0) corner is: latitude, longitude [deg] and altitude above mean sea level [m]."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def _radii(self) -> tuple[float, float]:
        """Metres per radian north (meridian radius M) and east (N cos lat) at the origin."""
        s = math.sin(math.radians(self.lat_deg))
        w = math.sqrt(1.0 - WGS84_E2 * s * s)
        meridian = WGS84_A_M * (1.0 - WGS84_E2) / w**3
        normal = WGS84_A_M / w
        return meridian, normal * math.cos(math.radians(self.lat_deg))

    def to_global(self, x_m: float, y_m: float) -> tuple[float, float]:
        """World (x east, y north) [m] to (latitude, longitude) [deg]."""
        north_r, east_r = self._radii()
        return self.lat_deg + math.degrees(y_m / north_r), self.lon_deg + math.degrees(x_m / east_r)

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(latitude, longitude) [deg] to world (x east, y north) [m]."""
        north_r, east_r = self._radii()
        return math.radians(lon_deg - self.lon_deg) * east_r, math.radians(lat_deg - self.lat_deg) * north_r

    def to_global_e7(self, x_m: float, y_m: float) -> tuple[int, int]:
        lat, lon = self.to_global(x_m, y_m)
        return int(round(lat * DEG_E7)), int(round(lon * DEG_E7))

    def to_local_e7(self, lat_e7: int, lon_e7: int) -> tuple[float, float]:
        return self.to_local(lat_e7 / DEG_E7, lon_e7 / DEG_E7)


DEFAULT_ORIGIN = GeoOrigin(-35.363262, 149.165237, 584.0)
