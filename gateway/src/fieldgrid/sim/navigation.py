"""What the simulator's navigation node sends besides the heading, and its defaults.

Apart from :mod:`fieldgrid.sim.tractor` so that the ``sim`` and ``demo`` options can show the
defaults without loading the DBC codec.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from fieldgrid.errors import InvalidValueError
from fieldgrid.protocol import nmea2000 as n2k
from fieldgrid.protocol.geodesy import Geodetic

DEFAULT_GNSS_ORIGIN = Geodetic(52.0, 10.0, 100.0)
DEFAULT_UTC_START = dt.datetime(2024, 6, 1, 10, 0, tzinfo=dt.UTC)


@dataclass(frozen=True, slots=True)
class NavigationConfig:
    """What the navigation node sends besides VehicleHeading (see :mod:`fieldgrid.sim.tractor`).

    ``Simulator(navigation=None)`` sends none of it (the heading only, as before GNSS).
    """

    origin: Geodetic = DEFAULT_GNSS_ORIGIN
    """WGS84 position of the local frame's origin (x east, y north, z up), height m."""
    rate_of_turn: bool = True
    """RateOfTurn 127251 every tick."""
    attitude: bool = True
    """Attitude 127257 every tick."""
    gnss: bool = True
    """PositionRapid 129025 every tick and GNSS Position Data 129029 every ``gnss_every_ticks``."""
    gnss_every_ticks: int = 10
    gnss_sigma_m: float = 0.0
    """Gaussian noise (1 sigma, m) on east and north of every fix; 0 = exact positions."""
    seed: int = 0
    """Seed of the noise generator."""
    method: n2k.GnssMethod = n2k.GnssMethod.RTK_FIXED
    satellites: int = 14
    hdop: float = 0.8
    pdop: float = 1.4
    gnss_type: int = 0
    """129029 GNSS type: 0 GPS."""
    correction_age_s: float | None = 1.0
    """Age of the RTK corrections: one reference station; None sends no station."""
    utc_start: dt.datetime = DEFAULT_UTC_START
    """UTC of the fix at the simulator's construction (timezone aware)."""

    def __post_init__(self) -> None:
        """Raises ValueError for an origin off the globe, negative sigma or period < 1."""
        if not -90.0 <= self.origin.latitude_deg <= 90.0:
            raise InvalidValueError(f"origin latitude {self.origin.latitude_deg} outside +-90")
        if not -180.0 <= self.origin.longitude_deg <= 180.0:
            raise InvalidValueError(f"origin longitude {self.origin.longitude_deg} outside +-180")
        if not self.gnss_sigma_m >= 0.0:
            raise InvalidValueError(f"gnss_sigma_m must be >= 0, got {self.gnss_sigma_m}")
        if self.gnss_every_ticks < 1:
            raise InvalidValueError(f"gnss_every_ticks must be >= 1, got {self.gnss_every_ticks}")
        if self.utc_start.tzinfo is None:
            raise InvalidValueError("utc_start must be timezone aware")


DEFAULT_NAVIGATION = NavigationConfig()
