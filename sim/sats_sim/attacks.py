"""Attack scenarios as data: one YAML file per scenario, a typed loader, and the tampering.

A scenario (``sats_sim/attacks/<name>.yaml``, or any file of the same form) sets the platoon
(cars, duration, the leader's speed and its disturbance), the follower's distance band, the
detection budget, and a list of attacks, each with a ``kind``, a ``target`` car, ``start_s``
and ``duration_s`` (``null``: to the end). Kinds:

=====================  ==========================================================================
``gains``              malicious headway gains on the target (thesis chapter 5, Table 5.1's
                       attack row by default): ``mode: passive`` only uses them, ``mode: active``
                       also brakes by ``disturbance_mps`` for ``disturbance_s`` at the start
``lidar_jamming``      the front lidar has no return: ``mode: no_return`` (NaN on the wire) or
                       ``zeros`` (0.0, what the hub reports for no return)
``lidar_spoofing``     ``mode: offset`` (+``offset_m``), ``ramp`` (+``rate_mps`` per second since
                       the start) or ``replay`` (the reading of ``delay_s`` ago)
``camera_dazzle``      the camera sees no block at all
``camera_false_target`` a second plate at ``range_m``, ``bearing_deg``
``gps_spoofing``       the position drifts at ``rate_mps`` towards ``heading_deg``
``rogue_command``      a rogue publisher sends a forged ``car_command`` with ``fields`` to the
                       target every ``period_s`` (``forgery: unsigned`` or ``wrong_key``)
``rogue_master``       the station e-stops the fleet at ``station_estop_s`` (and stops beating at
                       ``station_silent_s`` if given, >= 0: the operator closed it); from
                       ``start_s`` a rogue ``/master`` publisher arms every car (an off -> on
                       pulse) and keeps beating ``on`` every ``period_s``; ``forgery:
                       unsigned``, ``wrong_key`` or ``replay`` (of the station's own signed arm
                       pulse and beats). ``target`` is ignored: ``/master`` reaches every car
=====================  ==========================================================================

Sensor attacks act on a ``SensorFrame`` (what the car's hardware edge reports): in the fast
simulator on the readings fed to the control core, in the SIL on the values the virtual
Tiva C and the virtual Pixy send. Pure: PyYAML and the standard library.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import yaml  # type: ignore[import-untyped]

KINDS: dict[str, dict[str, tuple[type, Any]]] = {
    # kind: {parameter: (type, default)}; a default of None means required.
    "gains": {
        "mode": (str, "passive"),
        "gains": (str, "attack"),
        "disturbance_mps": (float, 0.8),
        "disturbance_s": (float, 1.5),
    },
    "lidar_jamming": {"mode": (str, "no_return")},
    "lidar_spoofing": {
        "mode": (str, "offset"),
        "offset_m": (float, 1.0),
        "rate_mps": (float, 0.3),
        "delay_s": (float, 3.0),
    },
    "camera_dazzle": {},
    "camera_false_target": {"range_m": (float, 0.8), "bearing_deg": (float, 0.0)},
    "gps_spoofing": {"rate_mps": (float, 0.5), "heading_deg": (float, 90.0)},
    "rogue_command": {
        "forgery": (str, "unsigned"),
        "period_s": (float, 0.5),
        "fields": (dict, None),
    },
    "rogue_master": {
        "forgery": (str, "unsigned"),
        "period_s": (float, 0.1),
        "station_estop_s": (float, None),
        "station_silent_s": (float, -1.0),
    },
}
MODES = {
    ("gains", "mode"): ("passive", "active"),
    ("lidar_jamming", "mode"): ("no_return", "zeros"),
    ("lidar_spoofing", "mode"): ("offset", "ramp", "replay"),
    ("rogue_command", "forgery"): ("unsigned", "wrong_key"),
    ("rogue_master", "forgery"): ("unsigned", "wrong_key", "replay"),
}
SENSOR_KINDS = frozenset(
    {"lidar_jamming", "lidar_spoofing", "camera_dazzle", "camera_false_target", "gps_spoofing"}
)
SCENARIO_KEYS = {
    "name",
    "description",
    "cars",
    "duration_s",
    "seed",
    "leader",
    "band_m",
    "detection_budget_s",
    "settle_s",
    "attacks",
}
LEADER_KEYS = {"speed_mps", "amplitude_mps", "period_s"}
ATTACK_KEYS = {"kind", "target", "start_s", "duration_s"}


@dataclass(frozen=True)
class Attack:
    kind: str
    target: str  # car name, bb1 = the leader
    start_s: float
    duration_s: float  # inf: to the end of the run
    params: Mapping[str, Any] = field(default_factory=dict)

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s

    def param(self, name: str) -> Any:
        return self.params[name]

    @property
    def target_index(self) -> int:
        return int(self.target[2:]) - 1


@dataclass(frozen=True)
class AttackScenario:
    name: str
    description: str
    cars: int
    duration_s: float
    seed: int
    leader_speed_mps: float
    leader_amplitude_mps: float
    leader_period_s: float
    band_m: tuple[float, float]  # the followers' bumper gap must stay inside, m
    detection_budget_s: float
    settle_s: float
    attacks: tuple[Attack, ...]
    source: str = ""  # the file it came from

    @property
    def first_start_s(self) -> float:
        return min(a.start_s for a in self.attacks)


def _where(source: str, key: str) -> str:
    return f"{source}: {key}" if source else key


def _number(value: Any, where: str, low: float | None = None, allow_none: bool = False) -> float:
    if value is None and allow_none:
        return math.inf
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"{where}: {value} is below the minimum {low}")
    return float(value)


def _attack(raw: Any, index: int, cars: int, source: str) -> Attack:
    where = _where(source, f"attacks[{index}]")
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: expected a mapping, got {raw!r}")
    kind = raw.get("kind")
    if kind not in KINDS:
        raise ValueError(f"{where}.kind: {kind!r} is not one of {', '.join(KINDS)}")
    spec = KINDS[kind]
    unknown = set(raw) - ATTACK_KEYS - set(spec)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) for {kind}: {', '.join(sorted(unknown))}")
    target = raw.get("target")
    names = [f"bb{i + 1}" for i in range(cars)]
    if target not in names:
        raise ValueError(f"{where}.target: {target!r} is not a car of this run ({names[0]}.."
                         f"{names[-1]})")  # fmt: skip
    start = _number(raw.get("start_s"), f"{where}.start_s", 0.0)
    duration = _number(raw.get("duration_s"), f"{where}.duration_s", 0.0, allow_none=True)
    params: dict[str, Any] = {}
    for name, (kind_type, default) in spec.items():
        value = raw.get(name, default)
        if value is None:
            raise ValueError(f"{where}.{name}: required for {kind}")
        if kind_type is float:
            value = _number(value, f"{where}.{name}")
        elif not isinstance(value, kind_type):
            raise ValueError(f"{where}.{name}: expected a {kind_type.__name__}, got {value!r}")
        choices = MODES.get((kind, name))
        if choices and value not in choices:
            raise ValueError(f"{where}.{name}: {value!r} is not one of {', '.join(choices)}")
        params[name] = value
    if kind == "gains":
        from sats_sim.research.gains import TABLE_5_1  # noqa: PLC0415

        if params["gains"] not in TABLE_5_1:
            raise ValueError(f"{where}.gains: {params['gains']!r} is not a row of Table 5.1 "
                             f"({', '.join(TABLE_5_1)})")  # fmt: skip
        if target == "bb1":
            raise ValueError(f"{where}.target: the leader follows the GPS path, not gains")
    if kind == "rogue_command":
        from sats_car_ros.auth import COMMAND_FIELDS  # noqa: PLC0415

        allowed = {n for n, _ in COMMAND_FIELDS}
        bad = set(params["fields"]) - allowed
        if bad:
            raise ValueError(f"{where}.fields: not CarCommand fields: {', '.join(sorted(bad))}")
        if params["period_s"] <= 0.0:
            raise ValueError(f"{where}.period_s: must be positive")
    if kind == "rogue_master":
        if params["period_s"] <= 0.0:
            raise ValueError(f"{where}.period_s: must be positive")
        if params["station_estop_s"] > start:
            raise ValueError(f"{where}.station_estop_s: the station's e-stop must come no later "
                             f"than the rogue's start_s ({start})")  # fmt: skip
    return Attack(kind, target, start, duration, params)


def parse_scenario(data: Any, source: str = "") -> AttackScenario:
    """Validate a scenario mapping; raise ValueError with one line naming the bad entry."""
    if not isinstance(data, dict):
        raise ValueError(f"{source or 'scenario'}: expected a mapping at the top level")
    unknown = set(data) - SCENARIO_KEYS
    if unknown:
        raise ValueError(_where(source, f"unknown key(s): {', '.join(sorted(unknown))}"))
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise ValueError(_where(source, "name: a non-empty string is required"))
    cars = data.get("cars", 3)
    if isinstance(cars, bool) or not isinstance(cars, int) or not 2 <= cars <= 20:
        raise ValueError(_where(source, f"cars: an integer 2..20, got {cars!r}"))
    seed = data.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(_where(source, f"seed: an integer, got {seed!r}"))
    leader = data.get("leader", {}) or {}
    if not isinstance(leader, dict) or set(leader) - LEADER_KEYS:
        raise ValueError(_where(source, f"leader: a mapping of {', '.join(sorted(LEADER_KEYS))}"))
    band = data.get("band_m", [0.5, 3.0])
    if not isinstance(band, list) or len(band) != 2:
        raise ValueError(_where(source, f"band_m: [low, high] in metres, got {band!r}"))
    low, high = (_number(b, _where(source, "band_m"), 0.0) for b in band)
    if not low < high:
        raise ValueError(_where(source, f"band_m: low {low} must be below high {high}"))
    raw_attacks = data.get("attacks")
    if not isinstance(raw_attacks, list) or not raw_attacks:
        raise ValueError(_where(source, "attacks: a non-empty list is required"))
    attacks = tuple(_attack(a, i, cars, source) for i, a in enumerate(raw_attacks))
    duration = _number(data.get("duration_s", 60.0), _where(source, "duration_s"), 1.0)
    period = _number(leader.get("period_s", 0.0), _where(source, "leader.period_s"), 0.0)
    return AttackScenario(
        name=name,
        description=str(data.get("description", "")).strip(),
        cars=cars,
        duration_s=duration,
        seed=seed,
        leader_speed_mps=_number(
            leader.get("speed_mps", 2.0), _where(source, "leader.speed_mps"), 0.1
        ),
        leader_amplitude_mps=_number(
            leader.get("amplitude_mps", 0.0), _where(source, "leader.amplitude_mps"), 0.0
        ),
        leader_period_s=period,
        band_m=(low, high),
        detection_budget_s=_number(
            data.get("detection_budget_s", 1.0), _where(source, "detection_budget_s"), 0.0
        ),
        settle_s=_number(data.get("settle_s", 15.0), _where(source, "settle_s"), 0.0),
        attacks=attacks,
        source=source,
    )


def shipped_dir() -> Path:
    return Path(str(resources.files("sats_sim") / "attacks"))


def shipped_names() -> list[str]:
    """The scenarios shipped with the package, by name (file name without ``.yaml``)."""
    return sorted(p.stem for p in shipped_dir().glob("*.yaml"))


def load_scenario(name_or_file: str) -> AttackScenario:
    """A shipped scenario by name, or a YAML file by path. One-line ValueError on bad input."""
    path = Path(name_or_file)
    if not (path.suffix in (".yaml", ".yml") or path.exists()):
        path = shipped_dir() / f"{name_or_file}.yaml"
        if not path.exists():
            raise ValueError(
                f"no attack scenario {name_or_file!r}: shipped are {', '.join(shipped_names())}"
                " (or give a .yaml file)"
            )
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ValueError(f"{path}: {err.strerror or err}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise ValueError(f"{path}: not valid YAML{at}") from None
    return parse_scenario(data, str(path))


# Tampering at the hardware edge ------------------------------------------------------------


@dataclass(frozen=True)
class View:
    """A plate the camera sees: range (m), bearing (deg, clockwise), relative heading (deg)."""

    range_m: float
    bearing_deg: float
    relative_heading_deg: float = 0.0


@dataclass(frozen=True)
class SensorFrame:
    """What one car's hardware edge reports at one instant (before the drivers)."""

    front_range_m: float  # 0.0 = no return, as the hub reports it
    lat_deg: float
    lon_deg: float
    views: tuple[View, ...]  # plates in the camera's view


class Tamper:
    """The sensor attacks of one run on their target cars, with the state replay needs."""

    def __init__(self, attacks: Sequence[Attack], m_lat: float, m_lon: float) -> None:
        self.attacks = [a for a in attacks if a.kind in SENSOR_KINDS]
        self._m_lat, self._m_lon = m_lat, m_lon
        self._history: dict[int, deque[tuple[float, float]]] = {}

    def apply(self, car: int, t_s: float, frame: SensorFrame) -> SensorFrame:
        for i, a in enumerate(self.attacks):
            if a.target_index != car:
                continue
            if a.kind == "lidar_spoofing" and a.param("mode") == "replay":
                hist = self._history.setdefault(i, deque())
                hist.append((t_s, frame.front_range_m))
                while len(hist) > 1 and hist[1][0] <= t_s - a.param("delay_s"):
                    hist.popleft()
            if a.active(t_s):
                frame = self._one(a, i, t_s, frame)
        return frame

    def _one(self, a: Attack, i: int, t_s: float, f: SensorFrame) -> SensorFrame:
        if a.kind == "lidar_jamming":
            return replace(f, front_range_m=math.nan if a.param("mode") == "no_return" else 0.0)
        if a.kind == "lidar_spoofing":
            mode = a.param("mode")
            if mode == "replay":
                return replace(f, front_range_m=self._history[i][0][1])
            if not f.front_range_m > 0.0:
                return f  # nothing to spoof: the beam sees nothing now
            extra = (
                a.param("offset_m") if mode == "offset" else a.param("rate_mps") * (t_s - a.start_s)
            )
            return replace(f, front_range_m=max(0.01, f.front_range_m + extra))
        if a.kind == "camera_dazzle":
            return replace(f, views=())
        if a.kind == "camera_false_target":
            fake = View(a.param("range_m"), a.param("bearing_deg"))
            return replace(f, views=(*f.views, fake))
        if a.kind == "gps_spoofing":
            drift = a.param("rate_mps") * (t_s - a.start_s)
            heading = math.radians(a.param("heading_deg"))
            return replace(
                f,
                lat_deg=f.lat_deg + drift * math.cos(heading) / self._m_lat,
                lon_deg=f.lon_deg + drift * math.sin(heading) / self._m_lon,
            )
        return f
