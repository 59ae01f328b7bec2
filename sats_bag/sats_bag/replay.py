"""Deterministic replay: a bag's messages, in order, into a pure core. No DDS, no wall clock.

    for t_ns, topic, msg in replay("tests/data/platoon3"):
        ...

``replay`` yields every message as the generated rclpy message object (deserialized with
``rclpy.serialization``, no node or context needed), in log-time order across split files.
``feed`` drives callbacks from such a stream: one handler per topic, and ticks (a fixed period
or explicit times) interleaved by time: a message at time t is delivered before a tick at t
(after it with ``ticks_first``), so replaying the same bag gives the same calls in the same
order with the same times, always.

``replay_controller`` is that loop for the car's control core: it feeds one car's
``sensor_data``, ``gps``, ``camera/blocks``, ``car_command`` and ``/master`` into the
controller node's own runtime (``sats_car_ros.car_runtime.CarRuntime``: the same input order at
the tick, the same command checks and ``/master`` decisions, missed ticks, safety), ticks it at
the times the recorded node ticked (the stamps of its ``controller_command``) or at a fixed
period, and returns every tick's output: a regression test for the controller from field data.
Its clock is the log time (the recorder's receipt); a measurement is judged by its header
stamp as the node judges it (``car_runtime.measurement_time``). What the replay cannot know is
the station's clock for the commands' replay window: the window is not applied (sessions and
sequence numbers are).
"""

from __future__ import annotations

import bisect
import functools
import heapq
import importlib
import itertools
import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message

from sats_bag.bagio import BagError, iter_raw
from sats_bag.topics import remap as remap_topic
from sats_car_ros.auth import load_key
from sats_car_ros.car_runtime import (
    CarRuntime,
    RuntimeSettings,
    StatusValues,
    measurement_time,
    seconds,
)
from sats_car_ros.controller import STATUS_EVERY_TICKS
from sats_car_ros.controller_node import camera_frame, command_mode, stamp_s
from sats_car_ros.path import GeoPath


@functools.cache
def message_class(type_name: str) -> Any:
    pkg, folder, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{folder}"), name)


def replay(
    bag: str | Path,
    topics: Iterable[str] | None = None,
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    remaps: Sequence[tuple[str, str]] = (),
) -> Iterator[tuple[int, str, Any]]:
    """(log time ns, topic, message object) for every message, in time order."""
    for raw in iter_raw(bag, topics, start_ns, end_ns):
        try:
            msg = deserialize_message(raw.data, message_class(raw.type))
        except Exception as err:
            raise BagError(
                f"{raw.topic} at {raw.log_time_ns}: cannot deserialize as {raw.type}: {err}"
            ) from err
        yield raw.log_time_ns, remap_topic(raw.topic, remaps), msg


@dataclass(frozen=True)
class Tick:
    """A periodic (``period_ns``, from ``start_ns`` or the first message) or explicit-times
    callback ``callback(t_ns)``."""

    callback: Callable[[int], None]
    period_ns: int = 0
    times_ns: Sequence[int] = ()
    start_ns: int | None = None


def _tick_times(tick: Tick, first_ns: int, last_ns: int) -> Iterator[int]:
    if tick.times_ns:
        yield from sorted(t for t in tick.times_ns if t <= last_ns)
        return
    if tick.period_ns <= 0:
        raise ValueError("a Tick needs period_ns > 0 or times_ns")
    t = tick.start_ns if tick.start_ns is not None else first_ns
    while t <= last_ns:
        yield t
        t += tick.period_ns


def _tick_events(
    k: int, tick: Tick, first: int, last: int, kind: int
) -> Iterator[tuple[int, int, int, Any]]:
    for t in _tick_times(tick, first, last):
        yield t, kind, k, tick.callback


def feed(
    messages: Iterable[tuple[int, str, Any]],
    handlers: Mapping[str, Callable[[int, Any], None]],
    ticks: Sequence[Tick] = (),
    *,
    default: Callable[[int, str, Any], None] | None = None,
    ticks_first: bool = False,
) -> int:
    """Deliver ``messages`` to ``handlers[topic](t_ns, msg)`` (or ``default(t_ns, topic,
    msg)``) and fire ``ticks`` in between, all in time order; a tick at the time of a message
    comes after it, or before it with ``ticks_first`` (a bag recorded on simulated time in
    lockstep: there a message logged at a tick's instant came after that tick, which the
    clock stood still for). Ticks run up to the last message. Returns the number of messages
    handled.
    """
    items = list(messages)
    if not items:
        return 0
    first, last = items[0][0], items[-1][0]
    if any(b[0] < a[0] for a, b in itertools.pairwise(items)):
        items.sort(key=lambda m: m[0])  # stable: equal times keep their order
        first, last = items[0][0], items[-1][0]
    # One merged schedule: (time, kind: messages 0 and ticks 1, or the other way round, order,
    # payload).
    message, tick_kind = (1, 0) if ticks_first else (0, 1)
    events: list[Iterator[tuple[int, int, int, Any]]] = [
        ((t, message, i, (topic, msg)) for i, (t, topic, msg) in enumerate(items))
    ]
    for k, tick in enumerate(ticks):
        events.append(_tick_events(k, tick, first, last, tick_kind))
    handled = 0
    for t, kind, _, payload in heapq.merge(*events, key=lambda e: (e[0], e[1], e[2])):
        if kind == tick_kind:
            payload(t)
            continue
        topic, msg = payload
        handler = handlers.get(topic)
        if handler is not None:
            handler(t, msg)
            handled += 1
        elif default is not None:
            default(t, topic, msg)
            handled += 1
    return handled


# The controller core -----------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerStep:
    """One replayed tick: the ``ControllerCommand`` fields and what safety decided."""

    t_ns: int
    allowed: bool
    reason: int
    accel: float
    vel: float
    curvature: float
    vel_l: float
    vel_r: float
    pwm_l: float
    pwm_r: float
    pwm_out_l: float
    pwm_out_r: float
    high_level_ran: bool
    distance_m: float  # the high level's range (EKF) or goal distance (GPS), as status.distance
    # The status the node publishes after this tick (all of CarStatus but its header and the
    # tick durations, which are the node's wall clock), None when none is due.
    status: StatusValues | None = None


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def replay_controller(
    bag: str | Path,
    car: str,
    config: Any,
    path: Any = None,
    *,
    tick_on_recorded: bool = True,
    period_ns: int = 20_000_000,
    safety_from: str = "replay",
    command_key: bytes | None = None,
    origin_ns: int | None = None,
    ticks_first: bool = False,
) -> list[ControllerStep]:
    """Feed car ``car`` of ``bag`` into a fresh ``CarRuntime(config, path)``.

    ``config`` is a ``sats_car_ros.params.ControllerConfig`` (the car's parameters: the bag
    does not hold them); ``path`` a ``GeoPath`` (loaded from ``config.path_file`` if None).
    ``command_key``: the key the car's commands and ``/master`` are verified with (default:
    ``config.command_key_file``'s, none without one).
    Ticks: at the stamps of the recorded ``/<car>/controller_command`` when
    ``tick_on_recorded`` and there are some, else every ``period_ns`` from the first message.
    Times given to the core are seconds from ``origin_ns`` (default: the first message's log
    time), as the node's clock; ``origin_ns=0`` gives the bag's own times (a bag recorded on
    simulated time then replays at the instants the node saw). ``ticks_first``: a message
    logged at a tick's instant came after that tick (``feed``; a lockstep simulation's bag).
    ``safety_from``: ``"replay"`` runs the runtime's ``SafetySupervisor`` on the recorded
    ``/master`` and ``sensor_data``; ``"recorded"`` takes the node's own decision from its
    ``status`` (published at every change), to compare the control law alone.
    """
    if path is None and config.path_file:
        path = GeoPath.from_csv(config.path_file)
    if command_key is None and config.command_key_file:
        command_key = load_key(config.command_key_file)
    name = car.strip("/")
    runtime = CarRuntime(config, path, RuntimeSettings(name, command_key))
    core = runtime.core
    ns = "/" + name
    topics = [f"{ns}/{t}" for t in ("sensor_data", "gps", "camera/blocks", "car_command")]
    if safety_from not in ("replay", "recorded"):
        raise ValueError("safety_from: 'replay' or 'recorded'")
    messages = list(replay(bag, [*topics, "/master", f"{ns}/controller_command"]))
    if not messages:
        return []
    armed: list[tuple[int, bool, int]] = []
    if safety_from == "recorded":
        armed = [
            (stamp_ns(m.header.stamp), bool(m.armed), int(m.stop_reason))
            for _, _, m in replay(bag, [f"{ns}/status"])
        ]
    t0 = messages[0][0] if origin_ns is None else origin_ns

    def sec(t_ns: int) -> float:
        return seconds(t_ns - t0)

    def measured(t: int, m: Any) -> float:
        # The log time is the receipt on the ROS clock the stamp is on.
        car_now = sec(t)
        at = measurement_time(stamp_s(m.header.stamp), seconds(t), car_now)
        return car_now if at is None else at

    def on_sensor(t: int, m: Any) -> None:
        runtime.on_sensor(m.left.velocity, m.right.velocity, m.front.distance, measured(t, m))

    def on_gps(t: int, m: Any) -> None:
        runtime.on_gps(m.gps.x, m.gps.y, m.ypr.x, measured(t, m))

    def on_camera(t: int, m: Any) -> None:
        runtime.on_camera(camera_frame(m), measured(t, m))

    def on_command(t: int, m: Any) -> None:
        runtime.on_command(command_mode(m), m.header.frame_id, sec(t))

    def on_master(t: int, m: Any) -> None:
        runtime.on_master(
            m.header.frame_id, m.master_on, m.update_param, stamp_ns(m.header.stamp), sec(t)
        )

    steps: list[ControllerStep] = []
    armed_stamps = [a[0] for a in armed]

    def tick(t: int) -> None:
        recorded_allowed: bool | None = None
        recorded_reason = 0
        if safety_from == "recorded":
            # The status published at (or last before) this tick: the node's own decision.
            i = bisect.bisect_right(armed_stamps, t) - 1
            recorded_allowed, recorded_reason = (armed[i][1], armed[i][2]) if i >= 0 else (False, 1)
        result = runtime.tick(sec(t), recorded_allowed)
        out = result.output
        # The supervisor's own decision, as the node's ControllerCommand came from it.
        reason = int(runtime.safety.reason) if safety_from == "replay" else recorded_reason
        steps.append(
            ControllerStep(
                t,
                result.allowed,
                reason,
                out.accel,
                out.vel,
                out.curvature,
                out.vel_l,
                out.vel_r,
                out.pwm_l,
                out.pwm_r,
                out.pwm_out_l,
                out.pwm_out_r,
                out.high_level_ran,
                core.high_level.distance_m,
                runtime.status(sec(t)) if result.status_due else None,
            )
        )

    recorded = [stamp_ns(m.header.stamp) for _, t, m in messages if t == f"{ns}/controller_command"]
    if tick_on_recorded and recorded:
        ticks = [Tick(tick, times_ns=recorded)]
        # The node ticked before the recording began: give the core the same tick count
        # modulo the high-level period, so its high level runs on the same ticks. Idle ticks
        # (no mode, not allowed) change nothing else.
        phase = high_level_phase(bag, car, recorded, config.high_level_every)
        for _ in range(phase or 0):
            core.tick(0.0, False)
    else:
        ticks = [Tick(tick, period_ns=period_ns)]
    handlers: dict[str, Callable[[int, Any], None]] = {
        f"{ns}/sensor_data": on_sensor,
        f"{ns}/gps": on_gps,
        f"{ns}/camera/blocks": on_camera,
        f"{ns}/car_command": on_command,
        "/master": on_master,
    }
    feed(messages, handlers, ticks, ticks_first=ticks_first)
    return steps


def high_level_phase(
    bag: str | Path, car: str, command_stamps: Sequence[int], every: int
) -> int | None:
    """The node's tick count (mod ``every``) at its first recorded ``controller_command``.

    Read from the outputs the node publishes in the same tick with the same stamp:
    ``kalman_data`` comes from the ticks that ran the high level (count % every == 0); the
    periodic ``status`` from the ticks after which count % STATUS_EVERY_TICKS == 0 (usable
    when ``every`` divides it). None when the bag has neither.
    """
    ns = "/" + car.strip("/")
    index = {t: i for i, t in enumerate(command_stamps)}
    kalman = [index[s] for s in _stamps(bag, f"{ns}/kalman_data") if s in index]
    if kalman:
        votes = [(-i) % every for i in kalman]
    elif STATUS_EVERY_TICKS % every == 0:
        status = [index[s] for s in _stamps(bag, f"{ns}/status") if s in index]
        votes = [(-(i + 1)) % every for i in status]
    else:
        return None
    if not votes:
        return None
    return max(set(votes), key=votes.count)  # status on a state change votes at random


def _stamps(bag: str | Path, topic: str) -> list[int]:
    return [stamp_ns(m.header.stamp) for _, _, m in replay(bag, [topic])]


def recorded_commands(bag: str | Path, car: str) -> list[tuple[int, Any]]:
    """(header stamp ns, ControllerCommand) of ``/<car>/controller_command``, in order."""
    topic = "/" + car.strip("/") + "/controller_command"
    return [(stamp_ns(m.header.stamp), m) for _, _, m in replay(bag, [topic])]


COMMAND_FIELDS = ("accel", "vel", "curvature", "vel_l", "vel_r", "pwm_l", "pwm_r")

# How closely a replay reproduces the commands a controller node published, as (median, 95th
# percentile) of |replayed - recorded| over the armed ticks. The node and the recorder receive
# each message at slightly different times (the node may take a sensor sample one tick later
# than the recorder saw it), so a replay is not bit-identical to the node; these bounds hold for
# the fixtures of tests/data on a loaded 2-core machine, and a real change of the controller
# breaks them (nom_dist 0.5 -> 0.6 m gives a median speed error of 0.7 m/s, lookahead 8 -> 6 m
# a median curvature error of 0.018 1/m). accel is left out: the headway law differentiates
# the range, so one sample of timing moves it a lot; vel, its integral, is checked instead.
RECORDED_COMMAND_TOLERANCE: dict[str, tuple[float, float]] = {
    "vel": (0.05, 0.2),  # m/s
    "vel_l": (0.05, 0.2),
    "vel_r": (0.05, 0.2),
    "curvature": (0.005, 0.05),  # 1/m
    "pwm_l": (0.15, 0.25),  # duty fraction
    "pwm_r": (0.15, 0.25),
}


def within_tolerance(
    agreement: Mapping[str, Mapping[str, float]],
    tolerance: Mapping[str, tuple[float, float]] = RECORDED_COMMAND_TOLERANCE,
) -> list[str]:
    """The fields outside ``tolerance`` (empty: the replay reproduces the recording)."""
    bad = []
    for f, (median, p95) in tolerance.items():
        a = agreement[f]
        if not (a["median"] <= median and a["p95"] <= p95):
            bad.append(
                f"{f}: median {a['median']:.4f} (<= {median}), p95 {a['p95']:.4f} (<= {p95})"
            )
    return bad


def command_agreement(
    steps: Sequence[ControllerStep], recorded: Sequence[tuple[int, Any]], armed_only: bool = True
) -> dict[str, dict[str, float]]:
    """Per ``ControllerCommand`` field: median, 95th percentile and max of |replayed -
    recorded| over the ticks both have (matched by stamp), armed ticks only by default."""
    by_stamp = {t: m for t, m in recorded}
    pairs = [(s, by_stamp[s.t_ns]) for s in steps if s.t_ns in by_stamp]
    if armed_only:
        pairs = [(s, m) for s, m in pairs if s.allowed]
    out: dict[str, dict[str, float]] = {}
    for f in COMMAND_FIELDS:
        d = np.abs(np.array([getattr(s, f) - getattr(m, f) for s, m in pairs], dtype=float))
        out[f] = {
            "n": float(d.size),
            "median": float(np.median(d)) if d.size else math.nan,
            "p95": float(np.percentile(d, 95)) if d.size else math.nan,
            "max": float(d.max()) if d.size else math.nan,
        }
    return out
