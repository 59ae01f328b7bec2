"""The test track, re-exported from its home in the core (``sats_car_ros.track``).

The simulator's parts and its users import it from here as before; the bag tools import it
from the core so that they need no simulator.
"""

from sats_car_ros.track import (
    CENTRE_LAT_DEG,
    CENTRE_LON_DEG,
    DEFAULT_TRACK,
    RADIUS_M,
    SPACING_M,
    START_HEADING_DEG,
    STRAIGHT_M,
    TRACK_FILES,
    default_track_file,
    load_track,
    oval_latlon,
    recorded_track_file,
    set_default_track,
    stadium_local,
    stadium_track_file,
    track_file,
    write_csv,
)

__all__ = [
    "CENTRE_LAT_DEG",
    "CENTRE_LON_DEG",
    "DEFAULT_TRACK",
    "RADIUS_M",
    "SPACING_M",
    "START_HEADING_DEG",
    "STRAIGHT_M",
    "TRACK_FILES",
    "default_track_file",
    "load_track",
    "oval_latlon",
    "recorded_track_file",
    "set_default_track",
    "stadium_local",
    "stadium_track_file",
    "track_file",
    "write_csv",
]
