"""The alarm bits of ``CarStatus.alarms``: one place for the numbers the range checks, the
blind stop, the GPS check and command authentication raise, and for their names in bags and
reports. Pure Python, no ROS."""

from __future__ import annotations

# Bits of CarStatus.alarms (the message's ALARM_* constants).
ALARM_LIDAR_IMPLAUSIBLE = 1
ALARM_LIDAR_CAMERA_MISMATCH = 2
ALARM_CAMERA_LOST = 4
ALARM_GPS_IMPLAUSIBLE = 8
ALARM_COMMAND_REJECTED = 16

ALARM_NAMES = {
    ALARM_LIDAR_IMPLAUSIBLE: "lidar_implausible",
    ALARM_LIDAR_CAMERA_MISMATCH: "lidar_camera_mismatch",
    ALARM_CAMERA_LOST: "camera_lost",
    ALARM_GPS_IMPLAUSIBLE: "gps_implausible",
    ALARM_COMMAND_REJECTED: "command_rejected",
}


def alarm_names(bits: int) -> list[str]:
    """The names of the set bits, in bit order."""
    return [name for bit, name in ALARM_NAMES.items() if bits & bit]
