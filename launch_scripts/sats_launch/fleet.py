"""The fleet file: which cars exist, where they run, and where the station keeps its bags.

A YAML file (pure: stdlib + PyYAML), loaded into frozen dataclasses::

    station:
      host: 192.168.1.200        # the station laptop (thesis §4.3: sats-desktop)
      web_listen: 0.0.0.0        # sats-station --host (default: station.host)
      web_port: 8080
    bag_folder: bags             # sats-record writes one bag per run in here
    defaults:                    # per-car keys every car inherits unless it sets them
      user: sats
      workspace: /home/sats/sats
    cars:
      bb1:
        host: 192.168.1.100
        role: leader             # leader (GPS path) or follower (camera + lidar)
        gps_mode: "on"           # the sensor hub's gps_mode: auto, on, off
        params: launch_scripts/config/bb1.yaml   # on the car; relative to its workspace
      bb2: {host: 192.168.1.101, role: follower, gps_mode: "off",
            params: launch_scripts/config/bb2.yaml}

Every mistake is one ``FleetError`` whose message is one line naming the file and the key:
unknown keys, duplicate keys (car names included: YAML itself would keep the last one),
bad roles, a leader without GPS, names that are no ROS name.

A fleet may hold any subset of the cars: no leader (the original's ``run_cars.launch`` started
bb2 alone) or several cars on the GPS path (bb5 and bb9 both had ``gps_mode: True``) are
allowed, with a warning in ``Fleet.warnings`` (``sats-launch`` prints them): each GPS car
follows the path by itself, none follows another (the original had no GPS follower).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sats_car_ros.param_files import ParamFileError, load_unique_yaml, read_text

ROLES = ("leader", "follower")
GPS_MODES = ("auto", "on", "off")
CAR_KEYS = ("host", "role", "gps_mode", "params", "user", "ssh_port", "workspace")
DEFAULT_KEYS = ("user", "ssh_port", "workspace")
STATION_KEYS = ("host", "web_listen", "web_port")
TOP_KEYS = ("station", "bag_folder", "defaults", "cars")
DEFAULT_WORKSPACE = "sats"
"""Where the repository sits on a car, relative to the SSH user's home."""
DEFAULT_WEB_PORT = 8080

# A car's name is its ROS namespace (/bb1): one token of a ROS name.
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
# Host names (RFC 1123 labels), IPv4 and bracket-free IPv6: what ssh accepts as a host.
_HOST = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.\-:]*[A-Za-z0-9])?$")


def valid_name(name: str) -> bool:
    """A car name is one ROS name token: it becomes the namespace ``/name``."""
    return bool(_NAME.match(name))


class FleetError(ValueError):
    """A fleet file that cannot be used; the message is one line."""


@dataclass(frozen=True)
class Car:
    """One car of the fleet."""

    name: str
    """Its namespace without the slash (``bb1``)."""
    host: str
    """Where ``ssh`` reaches it."""
    role: str
    """``leader`` or ``follower``."""
    gps_mode: str
    """The sensor hub's ``gps_mode``: ``auto``, ``on`` or ``off``."""
    params: str
    """Its parameter file on the car ('' = none); relative paths are from ``workspace``."""
    user: str
    """SSH user ('' = ssh's default)."""
    ssh_port: int
    """SSH port (0 = ssh's default)."""
    workspace: str
    """The repository on the car (``env.sh`` there); relative paths are from the home."""

    @property
    def leader(self) -> bool:
        return self.role == "leader"


@dataclass(frozen=True)
class Station:
    """The station laptop: master node, web page, recorder."""

    host: str
    web_listen: str
    web_port: int


@dataclass(frozen=True)
class Fleet:
    """A validated fleet file."""

    station: Station
    bag_folder: str
    cars: tuple[Car, ...]
    source: str = ""
    """The file it came from (for messages)."""
    warnings: tuple[str, ...] = ()
    """One line each: allowed, but probably not what a platoon wants (no leader, several)."""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cars)

    @property
    def leaders(self) -> tuple[Car, ...]:
        """The cars on the GPS path (role leader), in file order."""
        return tuple(c for c in self.cars if c.leader)

    @property
    def leader(self) -> Car | None:
        """The first car on the GPS path, None when there is none."""
        return next(iter(self.leaders), None)

    def car(self, name: str) -> Car:
        for c in self.cars:
            if c.name == name:
                return c
        raise FleetError(f"{self.source}: no car {name!r} (cars: {', '.join(self.names)})")


def _gps_mode(value: Any, where: str) -> str:
    # YAML 1.1 reads a bare on/off as a boolean (the 2016 files held True/False): accept both.
    if value is True:
        return "on"
    if value is False:
        return "off"
    if isinstance(value, str) and value.lower() in GPS_MODES:
        return value.lower()
    raise FleetError(f"{where}: {value!r} is not one of {', '.join(GPS_MODES)}")


def _string(value: Any, where: str, *, empty: bool = False) -> str:
    if not isinstance(value, str) or (not empty and not value.strip()):
        raise FleetError(f"{where}: expected a non-empty string, got {value!r}")
    return value


def _host(value: Any, where: str) -> str:
    text = _string(value, where)
    if not _HOST.match(text):
        raise FleetError(f"{where}: {text!r} is not a host name or address")
    return text


def _port(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 65535:
        raise FleetError(f"{where}: {value!r} is not a TCP port (0..65535)")
    return value


def _mapping(value: Any, where: str, allowed: tuple[str, ...]) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise FleetError(f"{where}: expected a mapping, got {type(value).__name__}")
    unknown = [str(k) for k in value if k not in allowed]
    if unknown:
        raise FleetError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")
    return value


def _car(name: Any, raw: Any, defaults: Mapping[str, Any]) -> Car:
    where = f"cars.{name}"
    if not isinstance(name, str) or not _NAME.match(name):
        raise FleetError(f"cars: {name!r} is not a car name (a ROS name token such as bb1)")
    body = _mapping(raw, where, CAR_KEYS)
    merged = {**defaults, **body}
    for key in ("host", "role"):
        if key not in merged:
            raise FleetError(f"{where}: missing key {key!r}")
    role = merged["role"]
    if role not in ROLES:
        raise FleetError(f"{where}.role: {role!r} is not one of {', '.join(ROLES)}")
    gps_mode = _gps_mode(
        merged.get("gps_mode", "on" if role == "leader" else "off"), f"{where}.gps_mode"
    )
    if role == "leader" and gps_mode == "off":
        raise FleetError(f"{where}.gps_mode: a leader follows the GPS path: 'on' or 'auto'")
    return Car(
        name=name,
        host=_host(merged["host"], f"{where}.host"),
        role=role,
        gps_mode=gps_mode,
        params=_string(merged.get("params", ""), f"{where}.params", empty=True),
        user=_string(merged.get("user", ""), f"{where}.user", empty=True),
        ssh_port=_port(merged.get("ssh_port", 0), f"{where}.ssh_port"),
        workspace=_string(merged.get("workspace", DEFAULT_WORKSPACE), f"{where}.workspace"),
    )


def parse_fleet(data: Any, source: str = "fleet") -> Fleet:
    """Validate an already-parsed YAML document."""
    try:
        top = _mapping(data, "top level", TOP_KEYS)
        for key in ("station", "cars"):
            if key not in top:
                raise FleetError(f"top level: missing key {key!r}")
        st = _mapping(top["station"], "station", STATION_KEYS)
        if "host" not in st:
            raise FleetError("station: missing key 'host'")
        host = _host(st["host"], "station.host")
        station = Station(
            host=host,
            web_listen=_host(st.get("web_listen", host), "station.web_listen"),
            web_port=_port(st.get("web_port", DEFAULT_WEB_PORT), "station.web_port"),
        )
        defaults = _mapping(top.get("defaults", {}) or {}, "defaults", DEFAULT_KEYS)
        cars_raw = top["cars"]
        if not isinstance(cars_raw, Mapping) or not cars_raw:
            raise FleetError("cars: expected a mapping of car names (bb1: {...}), at least one")
        cars = tuple(_car(name, raw, defaults) for name, raw in cars_raw.items())
        bag = _string(top.get("bag_folder", "bags"), "bag_folder")
    except FleetError as err:
        raise FleetError(f"{source}: {err}") from None
    return Fleet(station=station, bag_folder=bag, cars=cars, source=source,
                 warnings=_warnings(cars, source))  # fmt: skip


def _warnings(cars: tuple[Car, ...], source: str) -> tuple[str, ...]:
    leaders = [c.name for c in cars if c.leader]
    if not leaders:
        return (
            f"{source}: no leader: every car is a follower, none drives the GPS path (the "
            "original's run_cars.launch started bb2 alone)",
        )
    if len(leaders) > 1:
        return (
            f"{source}: {len(leaders)} cars on the GPS path ({', '.join(leaders)}): each "
            "follows the path by itself, none follows another",
        )
    return ()


def load_fleet(path: str | Path) -> Fleet:
    """Read and validate a fleet file; every problem is a one-line ``FleetError``."""
    source = str(path)
    text = read_text(path, FleetError)
    try:
        data = load_unique_yaml(text, source)
    except ParamFileError as err:
        raise FleetError(str(err)) from None
    return parse_fleet(data, source)
