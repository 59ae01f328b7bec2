"""Software in the loop: the real nodes drive simulated cars through virtual hardware.

Per car, as on the car itself (``sats-launch car``), one process with one executor
(``sats_car_ros.runtime``) running the car's three nodes: the sensor hub reading a virtual
Tiva C on a pseudo-terminal, the camera reading a virtual Pixy on another, and the controller
writing PWM into a virtual sysfs folder (``--processes``: three processes, ``sats-sensor-hub``,
``sats-camera`` and ``sats-controller``, as before issue 16). As on the real cars, only the
leader's Tiva C sends GPS frames (the followers' hubs run ``gps_mode: off``, the leader's
``on``), and its hub publishes a fix every 0.1 s (10 Hz, the original's every fifth frame).
This process owns the world: it
reads each car's PWM folder, integrates the vehicle dynamics (``dynamics.py``) and feeds the
virtual boards with what the car's sensors see (``sensors.py``). It also runs the station's
master node (and the web page), arms the cars, records a bag, writes the report and judges
the run. Ground truth goes out on ``/<car>/sim/truth`` (GpsData) for the report.

Simulated time, in lockstep. The world publishes ``/clock``; every node of the run (the cars'
three, the master, the recorder, the rogue of an attack) runs with ``use_sim_time``, and the
boards send on the world's steps, not on threads of their own. One step of ``DT`` (the 50 Hz
control period) at simulated time ``t``:

1. ``/clock`` = ``t``; every controller's timer fires and its tick uses what it holds;
2. the world waits until every controller reports (``sim/received``, published only on
   simulated time, after every tick and every input) that it has ticked at ``t`` (so the PWM
   of tick ``t`` is in its folder);
3. the sensors sample the world at ``t``: one Tiva C frame per car, one Pixy frame per
   follower that sees a plate; the hubs and cameras stamp them ``t`` (a hub that has not
   applied ``/clock`` ``t`` yet waits for it: ``sats_sensor_hub.node``);
4. the dynamics integrate ``[t, t + DT]`` on the PWM of tick ``t``;
5. the world waits until every controller reports that it has received this step's
   messages, and the master's heartbeat of this period; then ``t += DT``.

So the tick at ``t`` always sees the frames of ``t - DT`` and never those of ``t`` (they do
not exist yet when it runs), whatever the load: a slow process makes a step take longer in
real time, never different, and the world is never more than one control period ahead of the
slowest controller. A controller applies its inputs at the tick in one fixed order (wheels and
lidar, then GPS, then camera), not in the order the executor took them. A node that shows no
progress for ``LOCKSTEP_TIMEOUT_S`` of real time is dropped from the lockstep (it stalled or
died) and the run says so in its verdict; it rejoins when it moves again.

Start-up: simulated time stands at ``T0`` (``/clock`` repeated) until every node of every car
and the master are up, so every controller starts ticking at the same instant and every input
is in the lockstep from the first step; the world then holds still at ``ARM_AT_NS`` while the
station configures and arms the platoon (and the recorder starts), and re-seeds the sensor
noise there. So the run from the arm on does not depend on how long anything took. It runs as
fast as the slowest node allows (``--realtime``: at most real time, for a person watching the
page); the real-time factor is printed with the progress and in the summary.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import secrets
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import rclpy
import yaml  # type: ignore[import-untyped]
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from sats_bag.bagio import read_info
from sats_bag.report import make_report
from sats_car_msgs.msg import CarStatus, GpsData, MasterCommand
from sats_car_ros import interfaces
from sats_car_ros.car_client import CarClient
from sats_car_ros.integrity import KEY_ENV, KEY_FILE_ENV, load_key, write_key_file
from sats_car_ros.master_node import HEARTBEAT_PERIOD_S, MasterNode, start_in_thread
from sats_car_ros.pwm import VirtualPwm
from sats_car_ros.qos import CLOCK_QOS, COMMAND_READER_QOS, RECEIVED_QOS, TRUTH_QOS, profile
from sats_car_ros.runtime import EXECUTOR_ENV, executor_kind, make_executor, spin
from sats_pixy.virtual import PixyNoise, PlateProjector, PlateView, VirtualPixy
from sats_sensor_hub.config import wire_values as to_wire
from sats_sensor_hub.node import GPS_PERIOD_S as HUB_GPS_PERIOD_S
from sats_sensor_hub.node import SIM_INSTANT_WAIT_S
from sats_sensor_hub.virtual_board import VirtualTivaC
from sats_sim.attacks import Attack, SensorFrame, Tamper, View, load_scenario
from sats_sim.car_file import sim_car_file
from sats_sim.dynamics import CarParams, CarState, Dynamics
from sats_sim.fast import FOLLOWER_VALUES, START_GAP_M, place_cars
from sats_sim.sensors import Contacts, NoiseParams, Reading, SensorModel, plate_view
from sats_sim.track import default_track_file, load_track
from sats_sim.verdict import DEFAULT_BAND_M, Judge

WORLD_RATE_HZ = 50.0  # the controllers' 50 Hz: one world step per control tick
DT_NS = round(1e9 / WORLD_RATE_HZ)
T0_NS = 1_000_000_000  # the world starts at 1 s: a zero stamp means "unstamped"
TRUTH_EVERY = 5  # /sim/truth at 10 Hz
# The leader's GPS fix: the hub publishes one every 0.1 s (sats_sensor_hub.node GPS_PERIOD_S),
# from the first frame at T0 on, so at every fifth step; the followers' boards have no GPS.
GPS_PERIOD_NS = round(HUB_GPS_PERIOD_S * 1e9)
PROGRESS_PERIOD_S = 5.0  # simulated seconds
REPORT_SETTLE_S = 10.0  # the start from rest, before the platoon reaches speed and spacing
# Real seconds for every node to come up: plus STARTUP_PER_CAR_S per car (3 Python processes of
# a few CPU seconds each; on a shared 2-core machine under load, a minute per car).
STARTUP_TIMEOUT_S = 120.0
STARTUP_PER_CAR_S = 60.0
# Real seconds before the first frames are sent again: a hub drops what was queued before it
# opened its port (in practice it has opened it long before its node is seen on the graph).
FIRST_FRAME_RETRY_S = 5.0
ARM_AT_NS = T0_NS + 1_000_000_000  # the world holds here for the station to configure and arm
LOCKSTEP_TIMEOUT_S = 10.0  # real seconds without progress: the node stalled or died
CLOCK_REPEAT_S = 0.25  # while the world waits, /clock is repeated for late subscribers
END_RUN_ON_S = 0.5  # simulated seconds after the final e-stop, so every car applies it
# The cars run with their real-car parameters: the simulated car's own parameter file
# (car_file.py), applied at start-up; only "simulated" says they are simulated (what
# sats-attack checks before it attacks anything).
SIL_CONTROLLER_VALUES: dict[str, Any] = {"simulated": True, "params_file": str(sim_car_file())}
SIM_TIME_ARGS = ["-p", "use_sim_time:=true"]
# Attacks at the hardware edge (World.read_sensors), and network attacks from a rogue node
# (attack_live.LiveAttacker: forged car_command and /master, a gain push through a car's
# parameter service). An active gain attacker's braking and a /master replay: fast mode only.
SIL_ATTACK_KINDS = frozenset(
    {"lidar_jamming", "lidar_spoofing", "camera_dazzle", "camera_false_target", "gps_spoofing"}
    | {"rogue_command", "rogue_master", "gains"}
)
# sim/received fields (sats_car_ros.controller_node.RECEIVED_FIELDS)
SENSOR, GPS, CAMERA, MASTER, COMMAND, MASTER_NS, TICK_NS = range(7)
INPUT_TOPICS = (interfaces.SENSOR_DATA, interfaces.GPS, interfaces.CAMERA_BLOCKS)  # by index
HEARTBEAT_NS = round(HEARTBEAT_PERIOD_S * 1e9)
Counts = dict[str, tuple[int, ...]]
# Every status counts for the verdict: a reader that keeps more than the writer's last one.
STATUS_QOS_DEEP = profile(interfaces.STATUS_QOS.with_depth(50))


def sim_time_parameter() -> list[Parameter]:
    return [Parameter("use_sim_time", value=True)]


@dataclass
class SimCar:
    """One simulated car: its true state, its virtual hardware, its processes."""

    name: str
    leader: bool
    state: CarState
    folder: Path
    reading: Reading | None = None
    wire: dict[str, float] = field(default_factory=dict)
    views: list[PlateView] = field(default_factory=list)
    board: Any = None  # VirtualTivaC
    pixy: Any = None  # VirtualPixy
    pwm: Any = None  # VirtualPwm
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)


class Lockstep:
    """The world's side of the lockstep (module docstring): ``/clock`` out; each car's ticks
    and receipts (``sim/received``: what it received, when it last ticked), status and
    ``/master`` in.

    Its own node and executor thread, so that the master's work never delays a receipt.
    """

    def __init__(self, names: list[str], on_status: Callable[[str, CarStatus], None]) -> None:
        self.node = rclpy.create_node("sim_world")
        self.cv = threading.Condition()
        self.tick_ns = dict.fromkeys(names, -1)
        self.received: dict[str, tuple[int, ...]] = {n: (0, 0, 0, 0, 0, -1, -1) for n in names}
        self.master_seen = 0
        self.master_ns = -1
        self.joined: set[tuple[str, int]] = set()  # (car, SENSOR/GPS/CAMERA/MASTER)
        self.ticking: set[str] = set()  # controllers in the lockstep
        self.problems: list[str] = []
        self.stop = threading.Event()
        self.now_ns = T0_NS
        self._last_clock = -math.inf
        self._clock_pub = self.node.create_publisher(Clock, interfaces.CLOCK.name, CLOCK_QOS)
        self._on_status = on_status
        for name in names:
            self.node.create_subscription(
                _received_type(), interfaces.RECEIVED.on(name), self._receipt(name), RECEIVED_QOS
            )
            self.node.create_subscription(
                CarStatus, interfaces.STATUS.on(name), self._status(name), STATUS_QOS_DEEP
            )
        self.node.create_subscription(
            MasterCommand, interfaces.MASTER.name, self._master, COMMAND_READER_QOS
        )
        # The events executor: a receipt costs a callback, not a rebuilt wait set.
        self.executor = make_executor("events")
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, name="sil-lockstep", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        with contextlib.suppress(ExternalShutdownException):
            spin(self.executor, until=self.stop.is_set)

    def _receipt(self, car: str) -> Callable[[Any], None]:
        def on_receipt(msg: Any) -> None:
            with self.cv:
                self.received[car] = tuple(int(v) for v in msg.data)
                self.tick_ns[car] = max(self.tick_ns[car], self.received[car][TICK_NS])
                self.cv.notify_all()

        return on_receipt

    def _status(self, car: str) -> Callable[[CarStatus], None]:
        def on_status(msg: CarStatus) -> None:
            self._on_status(car, msg)

        return on_status

    def _master(self, msg: MasterCommand) -> None:
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self.cv:
            self.master_seen += 1
            self.master_ns = max(self.master_ns, ns)
            self.cv.notify_all()

    def publish_clock(self, t_ns: int | None = None) -> None:
        if t_ns is not None:
            self.now_ns = t_ns
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self.now_ns, 1_000_000_000)
        self._clock_pub.publish(msg)
        self._last_clock = time.monotonic()

    def wait(
        self, ready: Callable[[], bool], laggards: Callable[[], list[tuple[str, Any]]]
    ) -> None:
        """Until ``ready()`` (called under the lock), repeating ``/clock`` for late joiners.

        After ``LOCKSTEP_TIMEOUT_S`` without it, every ``(what, key)`` of ``laggards()`` is
        dropped from the lockstep (``key`` from ``ticking`` or ``joined``) and recorded.
        """
        deadline = time.monotonic() + LOCKSTEP_TIMEOUT_S
        with self.cv:
            while not ready() and not self.stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0.0:
                    t = self.now_ns * 1e-9
                    for what, key in laggards():
                        self.problems.append(
                            f"{what}: no progress for {LOCKSTEP_TIMEOUT_S:g} s of real time at "
                            f"t={t:.2f} s; dropped from the lockstep"
                        )
                        self.ticking.discard(key)
                        self.joined.discard(key)
                    return
                self.cv.wait(min(CLOCK_REPEAT_S, left))
                if time.monotonic() - self._last_clock >= CLOCK_REPEAT_S:
                    self.publish_clock()

    def wait_ticks(self, t_ns: int) -> None:
        """Step 2: every controller in the lockstep has ticked at ``t_ns``; one that ticked at
        the step before joins it."""

        def ready() -> bool:
            self.ticking.update(c for c, ns in self.tick_ns.items() if ns >= t_ns - DT_NS)
            return all(self.tick_ns[c] >= t_ns for c in self.ticking)

        def laggards() -> list[tuple[str, Any]]:
            return [(f"{c} controller", c) for c in self.ticking if self.tick_ns[c] < t_ns]

        self.wait(ready, laggards)

    def counts(self) -> dict[str, tuple[int, ...]]:
        with self.cv:
            return dict(self.received)

    def wait_inputs(
        self, base: dict[str, tuple[int, ...]], sent: dict[str, tuple[int, ...]]
    ) -> None:
        """Step 5: every controller has received what was sent since ``base`` (counts per
        SENSOR, GPS, CAMERA), the master has beaten this period and every controller has its
        newest ``/master``. An input joins the lockstep the first time it keeps up."""
        need = {car: [base[car][i] + sent[car][i] for i in (SENSOR, GPS, CAMERA)] for car in sent}
        beat_ns = self.now_ns - HEARTBEAT_NS + DT_NS // 2

        def late() -> list[tuple[str, Any]]:
            out: list[tuple[str, Any]] = []
            for car, needed in need.items():
                got = self.received[car]
                for i in (SENSOR, GPS, CAMERA):
                    if sent[car][i] and got[i] >= needed[i]:
                        self.joined.add((car, i))
                    elif sent[car][i] and (car, i) in self.joined:
                        out.append((f"{car} {INPUT_TOPICS[i].name}", (car, i)))
                if got[MASTER_NS] >= T0_NS:
                    self.joined.add((car, MASTER))
                if (car, MASTER) in self.joined and got[MASTER_NS] < self.master_ns:
                    out.append((f"{car} /master", (car, MASTER)))
            if ("", MASTER) in self.joined and self.master_ns < beat_ns:
                out.append(("master heartbeat", ("", MASTER)))
            elif self.master_ns >= T0_NS:
                self.joined.add(("", MASTER))
            return out

        self.wait(lambda: not late(), late)

    def wait_commands(self, expected: dict[str, tuple[int, int]]) -> None:
        """After the hold: every car has the ``/master`` and ``car_command`` messages sent to
        it, as counts ``(master, car_command)`` it must reach."""

        def late() -> list[tuple[str, Any]]:
            return [
                (f"{car} commands", (car, COMMAND))
                for car, (master, command) in expected.items()
                if self.received[car][MASTER] < master or self.received[car][COMMAND] < command
            ]

        self.wait(lambda: not late(), late)

    def nodes_up(self, names: list[str], followers: list[str]) -> bool:
        """Every node of the run is up at ``T0``: each controller has ticked, the master has
        beaten and every controller has that beat, each hub and follower camera publishes,
        and every node on simulated time has ``/clock``."""
        return not self.not_up(names, followers)

    def not_up(self, names: list[str], followers: list[str]) -> list[str]:
        """What ``nodes_up`` still waits for, one phrase each (empty when all is up)."""
        missing: list[str] = []
        with self.cv:
            missing += [f"{n}/controller has not ticked" for n in names if self.tick_ns[n] < T0_NS]
            if self.master_ns < T0_NS:
                missing.append("the master has not beaten")
            missing += [
                f"{n}/controller has no heartbeat"
                for n in names
                if self.received[n][MASTER_NS] < T0_NS
            ]
        node = self.node
        missing += [
            f"no {n}/sensor_hub"
            for n in names
            if not node.count_publishers(interfaces.SENSOR_DATA.on(n))
        ]
        missing += [
            f"no {n}/camera"
            for n in followers
            if not node.count_publishers(interfaces.CAMERA_BLOCKS.on(n))
        ]
        clocks = node.count_subscribers(interfaces.CLOCK.name)
        if clocks < 3 * len(names) + 1:
            missing.append(f"{clocks} of {3 * len(names) + 1} nodes on /clock")
        return missing

    def got(self, base: Counts, sent: Counts, timeout_s: float) -> bool:
        """Whether every controller received what was sent since ``base`` within the time."""

        def ready() -> bool:
            return all(
                self.received[c][i] >= base[c][i] + sent[c][i]
                for c in sent
                for i in (SENSOR, GPS, CAMERA)
            )

        with self.cv:
            return self.cv.wait_for(ready, timeout=timeout_s)

    def join_all(self, names: list[str]) -> None:
        """From now on every node is waited for (after the first step at ``T0``)."""
        with self.cv:
            self.ticking.update(names)
            self.joined.update((n, i) for n in names for i in (SENSOR, GPS, CAMERA, MASTER))
            self.joined.add(("", MASTER))

    def close(self) -> None:
        self.stop.set()
        with self.cv:
            self.cv.notify_all()
        self.executor.shutdown()
        self.node.destroy_node()


def _received_type() -> Any:
    from std_msgs.msg import UInt64MultiArray  # noqa: PLC0415

    return UInt64MultiArray


class World:
    """The simulated world, stepped in lockstep with the cars by its own thread."""

    def __init__(
        self,
        cars: list[SimCar],
        noise: NoiseParams,
        seed: int = 1,
        attacks: tuple[Attack, ...] = (),
        realtime: bool = False,
    ) -> None:
        self.cars = cars
        self.params = CarParams.default()
        self.path = load_track()
        self.dyn = Dynamics(float(self.path.lat.mean()))
        self.noise = noise
        self.seed = seed
        self.sensors = SensorModel(self.dyn, noise, seed=seed)
        self.realtime = realtime
        self.t_ns = T0_NS
        self.steps = 0
        self.contacts = Contacts(len(cars))
        self.sync: Lockstep | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._hold = threading.Event()  # set: hold at ARM_AT_NS until release()
        self._hold.set()
        self._held = threading.Event()
        self._release: dict[str, tuple[int, int]] = {}
        self.released = threading.Event()  # after the first release: the platoon drives
        self.released_ns: int | None = None
        self.released_wall: float | None = None
        self._pace_ref: tuple[float, int] = (time.monotonic(), T0_NS)
        self.on_truth: Any = None  # callback(car, t_ns) at 10 Hz
        self.on_release: Callable[[float], None] | None = None  # callback(first armed tick, s)
        self.startup_timeout_s = STARTUP_TIMEOUT_S + STARTUP_PER_CAR_S * len(cars)
        self.failure = ""  # why the world stopped before the arm
        # Sensor attacks act here, at the hardware edge: on what the virtual Tiva C and the
        # virtual Pixy send. Their times count from attack_t0 (the arm), not the world's start.
        self.tamper = Tamper(attacks, self.dyn.m_lat, self.dyn.m_lon)
        self.attack_t0: float | None = None
        self.attack_started_s: float | None = None
        self.network_report: dict[str, Any] = {}  # what the rogue node sent and got back

    @property
    def collisions(self) -> int:
        """Contacts between a car and the one ahead so far (``sensors.Contacts``)."""
        return self.contacts.count

    @property
    def t(self) -> float:
        """Simulated time, seconds (``/clock``)."""
        return self.t_ns * 1e-9

    def read_sensors(self) -> None:
        """What every car's sensors see now: its wire values and its camera's plate views."""
        for k, car in enumerate(self.cars):
            ahead = self.cars[k - 1].state if k else None
            r = self.sensors.read(car.state, self.params, ahead)
            car.reading = r
            length = self.params.length_m
            seen = plate_view(car.state, ahead, r.target_ahead_m, r.target_right_m, length)
            views: tuple[View, ...] = (View(*seen),) if seen is not None else ()
            if self.tamper.attacks and self.attack_t0 is not None:
                frame = self.tamper.apply(
                    k, self.t - self.attack_t0, SensorFrame(r.front_range_m, r.lat_deg,
                                                            r.lon_deg, views)
                )  # fmt: skip
                r = dataclasses.replace(
                    r, front_range_m=frame.front_range_m, lat_deg=frame.lat_deg,
                    lon_deg=frame.lon_deg,
                )  # fmt: skip
                views = frame.views
                if self.attack_started_s is None and any(
                    a.active(self.t - self.attack_t0) for a in self.tamper.attacks
                ):
                    self.attack_started_s = self.t  # the bag's clock too
            car.wire = wire_values(r)
            if k:
                self.contacts.update(k, r.target_ahead_m, r.target_right_m, length)
                car.views = [PlateView(v.range_m, v.bearing_deg, v.relative_heading_deg)
                             for v in views]  # fmt: skip

    def emit(self) -> dict[str, tuple[int, ...]]:
        """Send this step's frames; return what each car's controller will receive for them
        (sensor_data, gps, camera frames with blocks)."""
        sent: dict[str, tuple[int, ...]] = {}
        # The leader's hub publishes a fix every 0.1 s of its frames' stamps, from T0 on
        # (GPS_PERIOD_NS); the first step's fix (its frames may come twice) is not waited for.
        gps_due = self.steps > 0 and (self.t_ns - T0_NS) % GPS_PERIOD_NS == 0
        for k, car in enumerate(self.cars):
            record = car.board.send(car.wire)
            frame = 1 if record is not None and record.intact else 0
            blocks = car.pixy.write_frame(car.views, end_with_idle=True) if k else []
            sent[car.name] = (frame, frame if car.leader and gps_due else 0, 1 if blocks else 0)
        return sent

    def integrate(self, dt: float) -> None:
        for car in self.cars:
            left, right = car.pwm.read()
            self.dyn.step(car.state, self.params, left, right, dt)

    def _run(self) -> None:
        sync = self.sync
        assert sync is not None
        if not self._startup():
            self._held.set()  # nobody waits for a hold that will never come
            return
        while not self._stop.is_set():
            if self.steps:
                sync.publish_clock(self.t_ns)
                sync.wait_ticks(self.t_ns)
                self.read_sensors()
                base = sync.counts()
                sent = self.emit()
            else:
                # The first step at T0: every node is up, but a hub drops what was queued
                # on its port before it opened it: send again until every car has it. A
                # frame sent twice comes twice, the second within the hub's bounded wait for
                # a new instant: let it come before the counts are the base of step two.
                self.read_sensors()
                resent = 0
                while True:
                    # With the time again: a hub whose /clock reader matched after the last
                    # one has no time, and drops a frame it cannot stamp (sats_sensor_hub).
                    sync.publish_clock(self.t_ns)
                    base = sync.counts()
                    sent = self.emit()
                    if sync.got(base, sent, FIRST_FRAME_RETRY_S) or self._stop.is_set():
                        break
                    resent += 1
                if resent:
                    self._stop.wait(resent * SIM_INSTANT_WAIT_S + 1.0)
                sync.join_all([c.name for c in self.cars])
            if self.on_truth is not None and self.steps % TRUTH_EVERY == 0:
                for car in self.cars:
                    self.on_truth(car, self.t_ns)
            self.integrate(DT_NS * 1e-9)
            sync.wait_inputs(base, sent)
            if self.t_ns == ARM_AT_NS:
                self._do_hold()
            self._pace()
            self.t_ns += DT_NS
            self.steps += 1

    def _startup(self) -> bool:
        """At ``T0``, with ``/clock`` repeated, until every node of the run is up.

        Every controller then starts ticking at the same simulated instant and every input is
        in the lockstep from the first step, so the run is the same whatever the start-up took.
        """
        sync = self.sync
        assert sync is not None
        names = [c.name for c in self.cars]
        deadline = time.monotonic() + self.startup_timeout_s
        while not sync.nodes_up(names, names[1:]):
            if self._stop.is_set():
                return False
            if time.monotonic() > deadline:
                missing = "; ".join(sync.not_up(names, names[1:]))
                self.failure = f"the cars' nodes did not come up ({missing})"
                return False
            sync.publish_clock(T0_NS)
            self._stop.wait(CLOCK_REPEAT_S)
        return True

    def _pace(self) -> None:
        """With ``--realtime``: at most as fast as real time."""
        if not self.realtime:
            return
        wall0, sim0 = self._pace_ref
        delay = wall0 + (self.t_ns + DT_NS - sim0) * 1e-9 - time.monotonic()
        if delay > 0.0:
            self._stop.wait(delay)
        elif delay < -1.0:
            self._pace_ref = (time.monotonic(), self.t_ns + DT_NS)  # no burst after a stall

    def _do_hold(self) -> None:
        sync = self.sync
        assert sync is not None
        self._held.set()
        while self._hold.is_set() and not self._stop.is_set():
            self._stop.wait(CLOCK_REPEAT_S)
            sync.publish_clock()  # the recorder starting now needs the time
        sync.wait_commands(self._release)
        # The run from the arm on must not depend on how often the first frames were sent.
        self.sensors = SensorModel(self.dyn, self.noise, seed=self.seed)
        for k, car in enumerate(self.cars):
            car.pixy.projector.rng = np.random.default_rng(self.seed + 100 + k)
        self.released_ns = self.t_ns + DT_NS  # the first tick that sees the arm
        self.attack_t0 = self.released_ns * 1e-9
        if self.on_release is not None:
            self.on_release(self.released_ns * 1e-9)
        self.released_wall = time.monotonic()
        self._pace_ref = (self.released_wall, self.t_ns + DT_NS)
        self._held.clear()
        self.released.set()

    def wait_held(self, timeout_s: float) -> dict[str, tuple[int, ...]]:
        """Until the world holds at ``ARM_AT_NS``; return what every car has received."""
        if not self._held.wait(timeout_s) or self.failure:
            raise RuntimeError(self.failure or "the world did not reach the arm")
        assert self.sync is not None
        return self.sync.counts()

    def release(self, expected: dict[str, tuple[int, int]], timeout_s: float = 60.0) -> None:
        """Go on once every car has ``expected`` ``(master, car_command)`` counts."""
        self._release = expected
        self._hold.clear()
        if not self.released.wait(timeout_s):
            raise RuntimeError("the world did not resume")

    def abandon_hold(self) -> None:
        """Let a held world go on without waiting for anything (the run is ending)."""
        self._release = {}
        self._hold.clear()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait_until(self, t_s: float, timeout_s: float) -> bool:
        """Block until simulated time reaches ``t_s`` (False after ``timeout_s`` real s)."""
        deadline = time.monotonic() + timeout_s
        while self.t < t_s:
            if time.monotonic() > deadline or not self.alive:
                return False
            time.sleep(0.02)
        return True

    def real_time_factor(self) -> float | None:
        if self.released_ns is None or self.released_wall is None:
            return None
        wall = time.monotonic() - self.released_wall
        return (self.t_ns - self.released_ns) * 1e-9 / wall if wall > 0.0 else None

    def start(self, sync: Lockstep) -> None:
        self.sync = sync
        self.read_sensors()
        self._thread = threading.Thread(target=self._run, name="sil-world", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self.sync is not None:
            self.sync.stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


def wire_values(r: Reading) -> dict[str, float]:
    """What the Tiva C sends for a reading (the hub node flips the wheel sign back)."""
    car = {
        "front_distance": r.front_range_m,
        "front_velocity": 0.0,
        "rear_distance": 0.0,
        "rear_velocity": 0.0,
        "left_distance": 0.0,
        "left_velocity": r.left_speed_mps,
        "right_distance": 0.0,
        "right_velocity": r.right_speed_mps,
        "yaw": r.yaw_deg if r.yaw_deg <= 180.0 else r.yaw_deg - 360.0,
        "pitch": 0.0,
        "roll": 0.0,
        "rate_x": 0.0,
        "rate_y": 0.0,
        "rate_z": 0.0,
        "lat": r.lat_deg,
        "lon": r.lon_deg,
        "alt": 1380.0,
        "vel_n": 0.0,
        "vel_e": 0.0,
        "vel_d": 0.0,
        "accel_x": 0.0,
        "accel_y": 0.0,
        "accel_z": 9.81,
    }
    return to_wire(car, wheel_scale=-1.0)


def _spawn(
    args: list[str], log: Path, env: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    handle: IO[bytes] = log.open("wb")
    return subprocess.Popen(
        args, stdout=handle, stderr=subprocess.STDOUT, env=dict(os.environ if env is None else env)
    )


# The cars' executor in the SIL: SingleThreadedExecutor, not the car's EventsExecutor. In the
# lockstep every step waits for a round trip through every car, so what counts is the latency
# of one event, not the CPU of many: measured for 2 cars, 30 s (load 2), the EventsExecutor
# gave a real-time factor of 0.40, SingleThreadedExecutor 0.74 (three processes: 0.79). The
# figures are the same with either (tests/sim/test_sil_layout.py). --executor events: as a car.
SIL_EXECUTOR = "single"


def sil_executor(executor: str | None = None) -> str:
    """``executor``, else ``$SATS_EXECUTOR``, else ``SIL_EXECUTOR`` (validated)."""
    return executor_kind(executor or os.environ.get(EXECUTOR_ENV) or SIL_EXECUTOR)


def _start_car(
    name: str,
    nodes: dict[str, dict[str, Any]],
    logs: Path,
    processes: bool,
    env: dict[str, str],
) -> list[subprocess.Popen[bytes]]:
    """One car's nodes on simulated time: one ``sats-launch car`` process (its three nodes,
    one executor), or with ``processes`` the three node executables."""
    ns = ["--ros-args", "-r", f"__ns:=/{name}", *SIM_TIME_ARGS]
    if not processes:
        params = logs / f"{name}-nodes.yaml"
        params.write_text(yaml.safe_dump(nodes, sort_keys=False), encoding="utf-8")
        argv = ["sats-launch", "car", name, "--node-params", str(params),
                "--ros-args", *SIM_TIME_ARGS]  # fmt: skip
        return [_spawn(argv, logs / f"{name}.log", env)]
    executables = {"sensor_hub": "sats-sensor-hub", "camera": "sats-camera",
                   "controller": "sats-controller"}  # fmt: skip
    procs = []
    for node in ("sensor_hub", "camera", "controller"):
        pargs = [a for k, v in nodes[node].items() for a in ("-p", f"{k}:={_ros_value(v)}")]
        procs.append(_spawn([executables[node], *ns, *pargs], logs / f"{name}-{node}.log", env))
    return procs


def _stop_procs(procs: list[subprocess.Popen[bytes]], timeout_s: float = 10.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def car_names(count: int) -> list[str]:
    return [f"bb{i + 1}" for i in range(count)]


@contextlib.contextmanager
def sil_world(
    count: int,
    out: Path,
    speed_mps: float,
    noise: NoiseParams | None = None,
    seed: int = 1,
    attacks: tuple[Attack, ...] = (),
    controller_values: dict[str, Any] | None = None,
    realtime: bool = False,
    on_status: Callable[[str, CarStatus], None] | None = None,
    insecure: bool = False,
    processes: bool = False,
    executor: str | None = None,
) -> Iterator[tuple[World, Station]]:
    """Build the world and its virtual hardware, start every car's nodes, the station's master
    and the lockstep; stop all on exit.

    ``processes``: each car as three node processes (else one ``sats-launch car`` process);
    ``executor``: the cars' rclpy executor (``sats_car_ros.runtime``; default events)."""
    run_key(out, insecure)
    path = load_track()
    params = CarParams.default()
    states = place_cars(path, count, 0, spacing_m=START_GAP_M + params.length_m)
    cars = [
        SimCar(name, k == 0, states[k], out / "sil" / name)
        for k, name in enumerate(car_names(count))
    ]
    world = World(cars, noise or NoiseParams(), seed=seed, attacks=attacks, realtime=realtime)
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    track_file = str(default_track_file())
    if not rclpy.ok():
        # Not rclpy's signal handlers: they would shut the context down under the e-stop and
        # the report that a Ctrl-C or a SIGTERM must still get (main_job turns both into
        # KeyboardInterrupt).
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    sync: Lockstep | None = None
    station: Station | None = None
    try:
        sync = Lockstep([c.name for c in cars], on_status or (lambda car, msg: None))
        for k, car in enumerate(cars):
            car.folder.mkdir(parents=True, exist_ok=True)
            car.pwm = VirtualPwm(car.folder / "pwm")
            # Frames on the world's steps (World.emit), on simulated time; no pacing thread.
            car.board = VirtualTivaC(
                gps=car.leader, rate_hz=0, seed=seed + k, clock=lambda: world.t
            )
            car.board.start()
            car.pixy = VirtualPixy(PlateProjector(noise=PixyNoise(), seed=seed + 100 + k))
        env = {**os.environ, EXECUTOR_ENV: sil_executor(executor)}
        for car in cars:
            values: dict[str, Any] = {
                "pwm_root": str(car.pwm.root),
                **SIL_CONTROLLER_VALUES,
                **(controller_values or {}),
            }
            if car.leader:
                values.update({"gps_mode": True, "path_file": track_file, "lookahead": 8.0})
            else:
                values.update(FOLLOWER_VALUES)
            nodes = {
                # As the real cars' files have it (launch_scripts/config: bb5 'on', bb1 'off').
                "sensor_hub": {"port": car.board.path, "gps_mode": "on" if car.leader else "off"},
                "camera": {"pixy.port": car.pixy.port, "bearing_model": "pinhole"},
                "controller": values,
            }
            car.procs.extend(_start_car(car.name, nodes, logs, processes, env))
        station = Station(world)
        world.start(sync)
        yield world, station
    finally:
        procs = [p for car in cars for p in car.procs]
        world.stop()
        _stop_procs(procs)
        if station is not None:
            station.close()
        if sync is not None:
            sync.close()
        for car in cars:
            if car.board is not None:
                car.board.stop()
            if car.pixy is not None:
                car.pixy.close()


def run_key(out: Path, insecure: bool) -> None:
    """Secure by default: a command key of the run's own (``out/command.key``) for the station
    and every car, handed to them in the environment the nodes start with; none with
    ``--insecure``; a key already configured (``$SATS_COMMAND_KEY[_FILE]``) is kept."""
    if insecure:
        for name in (KEY_ENV, KEY_FILE_ENV):
            os.environ.pop(name, None)
    elif not (os.environ.get(KEY_ENV) or os.environ.get(KEY_FILE_ENV)):
        write_key_file(out / "command.key", secrets.token_hex(32).encode())
        os.environ[KEY_FILE_ENV] = str(out / "command.key")


def _ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


class Station:
    """The master node (and the truth publisher) in this process, spun in a thread, on
    simulated time."""

    def __init__(self, world: World) -> None:
        self.master = MasterNode(parameter_overrides=sim_time_parameter())
        self.truth_node = rclpy.create_node("sim_truth")
        self._truth_pubs = {
            car.name: self.truth_node.create_publisher(
                GpsData, interfaces.SIM_TRUTH.on(car.name), TRUTH_QOS
            )
            for car in world.cars
        }
        self.executor, self.thread = start_in_thread(self.master)
        self.extra_nodes: list[Any] = []
        self.executor.add_node(self.truth_node)
        self._world = world
        world.on_truth = self.publish_truth

    def publish_truth(self, car: SimCar, t_ns: int) -> None:
        msg = GpsData()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        msg.header.frame_id = car.name
        msg.gps.x, msg.gps.y = car.state.lat_deg, car.state.lon_deg
        msg.ypr.x = math.degrees(car.state.heading_rad)
        self._truth_pubs[car.name].publish(msg)

    def cars_not_ready(self, names: list[str], timeout_s: float = 10.0) -> list[str]:
        """The cars not yet heard, receiving sensor data and hearing ``/master`` (arming a car
        whose hub has not reached it would latch it at once on stale data); then the station
        subscribes to each (its discovery timer runs on simulated time, held here)."""
        deadline = time.monotonic() + timeout_s
        key = load_key()  # the run's (run_key): a car's status counts when the car signed it
        # On the station node: its clock is simulated time, the one the statuses are signed on.
        clients = {n: CarClient(self.master, n, status_key=key, sensor=False) for n in names}
        try:
            missing = [
                n
                for n, client in clients.items()
                if client.wait_for_status(
                    lambda s: s.sensor_age < 0.2 and s.master_age < 0.3,
                    deadline - time.monotonic(),
                )
                is None
            ]
        finally:
            for client in clients.values():
                client.close()
        self.master.discover()
        return missing

    def close(self) -> None:
        self._world.on_truth = None  # the world thread must not publish on destroyed nodes
        self.executor.shutdown()
        self.master.destroy_node()
        self.truth_node.destroy_node()
        for node in self.extra_nodes:
            node.destroy_node()


def drive_platoon(station: Station, names: list[str], speed_mps: float) -> None:
    """The leader at a fixed speed on the GPS path, the followers on the car ahead; arm."""
    m = station.master
    leader = {"hl_active": True, "ll_active": True, "vel_mode": True, "command_velocity": speed_mps}
    follower = {"hl_active": True, "ll_active": True, "vel_mode": False}
    results = m.push(leader, names[:1], "sats-sim").result(timeout=30)
    if len(names) > 1:
        results.update(m.push(follower, names[1:], "sats-sim").result(timeout=30))
    bad = {c: r for c, r in results.items() if r["result"] != "applied"}
    if bad:
        raise RuntimeError(f"could not configure the cars: {bad}")
    if not m.confirm_arm(m.request_arm("sats-sim"), "sats-sim"):
        raise RuntimeError("arming failed")


def wait_recorder(node: Any, names: list[str], timeout_s: float) -> bool:
    """The recorder subscribes to every car's topics before the cars move."""
    topics = [
        t.on(n)
        for n in names
        for t in (interfaces.STATUS, interfaces.CONTROLLER_COMMAND, interfaces.SIM_TRUTH)
    ]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if all(
                any(i.node_name == "sats_recorder" for i in node.get_subscriptions_info_by_topic(t))
                for t in topics
            ):
                return True
        except Exception:  # the graph is being torn down
            return False
        time.sleep(0.2)
    return False


def progress_line(world: World) -> str:
    start = world.released_ns if world.released_ns is not None else world.t_ns
    rtf = world.real_time_factor()
    parts = [f"t={(world.t_ns - start) * 1e-9:5.1f}s", f"rtf={rtf:4.2f}" if rtf else "rtf=  - "]
    for k, car in enumerate(world.cars):
        r = car.reading
        if r is None:
            continue
        err = world.path.path_error_m(car.state.lat_deg, car.state.lon_deg)
        text = f"{car.name} v={car.state.speed_mps:4.2f} err={err:4.2f}"
        if k:
            text += f" gap={r.target_ahead_m - world.params.length_m:4.2f}"
        parts.append(text)
    return "  ".join(parts)


class LiveJudge:
    """The verdict while the run goes on: statuses from the lockstep's thread."""

    def __init__(self, judge: Judge) -> None:
        self.judge = judge
        self._lock = threading.Lock()

    def on_status(self, car: str, msg: CarStatus) -> None:
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._lock:
            self.judge.status(
                car, t, msg.armed, msg.stop_reason, msg.stop_detail, msg.alarms,
                msg.range_source, msg.distance,
            )  # fmt: skip

    def armed(self, t_s: float) -> None:
        with self._lock:
            self.judge.armed_at_s = t_s

    def end(self, t_s: float) -> None:
        with self._lock:
            self.judge.end_s = t_s

    def verdict(self, world: World, lockstep: list[str]) -> dict[str, Any]:
        with self._lock:
            self.judge.collisions = world.collisions
            self.judge.lockstep = list(lockstep)
            return {
                **self.judge.verdict(),
                "alarms": self.judge.alarms(),
                "stopped": self.judge.stops(),
                "attack": self.judge.attack,
            }


def main_job(args: argparse.Namespace) -> int:
    """``sats-sim run``: the simulated platoon, recorded, reported and judged."""
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    names = car_names(args.cars)
    duration = args.duration if args.duration else load_track().length_m / args.speed
    bag_dir = out / "bag"
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    realtime = bool(getattr(args, "realtime", False))
    print(
        f"sats-sim: {args.cars} cars, {duration:.0f} s of simulated time "
        f"({'at most real time' if realtime else 'as fast as the machine allows'}), "
        f"output in {out}",
        flush=True,
    )
    attacks: tuple[Attack, ...] = ()
    controller_values: dict[str, Any] = {}
    band = DEFAULT_BAND_M
    if getattr(args, "attack", None):
        scenario = load_scenario(args.attack)
        band = scenario.band_m
        attacks = tuple(a for a in scenario.attacks if a.target_index < args.cars)
        unsupported = sorted({a.kind for a in attacks} - SIL_ATTACK_KINDS)
        unsupported += [
            f"{a.kind} ({a.param('mode' if a.kind == 'gains' else 'forgery')})"
            for a in attacks
            if (a.kind == "gains" and a.param("mode") == "active")
            or (a.kind == "rogue_master" and a.param("forgery") == "replay")
        ]
        if unsupported:
            raise ValueError(
                f"attack kinds not yet run in the SIL: {', '.join(unsupported)} "
                "(use sats-sim attack, the fast mode)"
            )
        if getattr(args, "no_countermeasure", False):
            from sats_sim.fast import COUNTERMEASURES_OFF  # noqa: PLC0415

            controller_values.update(COUNTERMEASURES_OFF)
        print(f"sats-sim: attack scenario {scenario.name}: {len(attacks)} attack(s)", flush=True)
    judge = LiveJudge(
        Judge(names, frozenset(names[1:]), REPORT_SETTLE_S, band, attack=bool(attacks))
    )
    signal.signal(signal.SIGTERM, _interrupt)
    interrupted = False
    attacker: Any = None
    recorder: subprocess.Popen[bytes] | None = None
    web: Any = None
    end_s: float | None = None
    wall_start = time.monotonic()
    with sil_world(
        args.cars,
        out,
        args.speed,
        attacks=attacks,
        controller_values=controller_values,
        realtime=realtime,
        on_status=judge.on_status,
        insecure=bool(getattr(args, "insecure", False)),
        processes=bool(getattr(args, "processes", False)),
        executor=getattr(args, "executor", None) or None,
    ) as (world, station):
        sync = world.sync
        assert sync is not None
        world.on_release = judge.armed
        try:
            try:
                base = world.wait_held(world.startup_timeout_s + 60.0)
            except RuntimeError as err:
                raise RuntimeError(f"{err}; see {out / 'logs'}") from None
            missing = station.cars_not_ready(names)
            if missing:
                raise RuntimeError(f"not ready to arm: {', '.join(missing)}; see {out / 'logs'}")
            if not args.no_web:
                web = start_web(station, args.port)
            recorder = _spawn(
                ["sats-record", "--out", str(bag_dir), "--ros-args", *SIM_TIME_ARGS],
                out / "logs" / "record.log",
            )
            if not wait_recorder(sync.node, names, 60.0):
                raise RuntimeError(f"the recorder did not subscribe; see {out / 'logs'}")
            with sync.cv:
                master_offset = {n: sync.master_seen - base[n][MASTER] for n in names}
                seen = sync.master_seen
            drive_platoon(station, names, args.speed)
            # The arm's off and on reach this process's /master reader, then every car's.
            with sync.cv:
                sync.cv.wait_for(lambda: sync.master_seen >= seen + 2, timeout=10.0)
                expected = {n: (sync.master_seen - master_offset[n], base[n][COMMAND] + 1)
                            for n in names}  # fmt: skip
            world.release(expected)
            assert world.released_ns is not None
            armed_s = world.released_ns * 1e-9
            attacker = start_network_attacks(station, attacks, armed_s)
            print("sats-sim: armed; driving (Ctrl-C stops the cars and writes the report)")
            next_progress = armed_s
            while world.t < armed_s + duration:
                if world.t >= next_progress:
                    print(progress_line(world), flush=True)
                    next_progress += PROGRESS_PERIOD_S
                station.master.run_verdict = {
                    **judge.verdict(world, sync.problems),
                    "real_time_factor": world.real_time_factor(),
                    "sim_time_s": world.t - armed_s,
                }
                reached = world.wait_until(min(next_progress, armed_s + duration), 1.0)
                if not reached and not world.alive:
                    raise RuntimeError("the world stopped")
            end_s = world.t
        except KeyboardInterrupt:
            interrupted = True
            print("sats-sim: interrupted: stopping the cars", flush=True)
        finally:
            wall_driving = time.monotonic() - world.released_wall if world.released_wall else None
            rtf = world.real_time_factor()
            end_s = world.t if end_s is None else end_s
            judge.end(end_s - 0.5 * DT_NS * 1e-9)  # the tick at end_s may see the e-stop
            world.abandon_hold()
            if attacker is not None:
                attacker.restore()
                attacker.wait_pushes(2.0)
                attacker.close()
                world.network_report = attacker.report()
            station.master.estop("sats-sim")
            world.wait_until(world.t + END_RUN_ON_S, 10.0)
            if recorder is not None:
                _stop_procs([recorder], timeout_s=20.0)
            if web is not None:
                web.stop()
    timing = {
        "real_time_factor": round(rtf, 3) if rtf else None,
        "sim_time_s": round(end_s - world.released_ns * 1e-9, 2) if world.released_ns else 0.0,
        "wall_time_s": round(wall_driving, 2) if wall_driving else None,
        "wall_time_total_s": round(time.monotonic() - wall_start, 1),
        "car_layout": (
            f"{'three processes' if getattr(args, 'processes', False) else 'one process'} per "
            f"car, {sil_executor(getattr(args, 'executor', None) or None)} executor"
        ),
    }
    verdict = judge.verdict(world, sync.problems)
    rclpy.try_shutdown()
    return finish(out, bag_dir, names, world, interrupted, verdict, timing)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # SIGTERM as Ctrl-C: stop the cars, write the report


def start_network_attacks(station: Station, attacks: tuple[Attack, ...], t0: float) -> Any:
    """The scenario's network attacks from a rogue node of their own (times from the arm)."""
    from sats_sim.attack_live import LiveAttacker, network_attacks  # noqa: PLC0415

    if not network_attacks(attacks):
        return None
    node = rclpy.create_node("sats_rogue", parameter_overrides=sim_time_parameter())
    station.executor.add_node(node)
    station.extra_nodes.append(node)
    return LiveAttacker(node, attacks, t0)


def start_web(station: Station, port: int) -> Any:
    """The web station page on the same master node, served from a thread."""
    # sats_web is optional for the simulator: a headless SIL runs without it.
    from sats_web.server import BackgroundStation  # noqa: PLC0415

    try:
        web = BackgroundStation(station.master, host="127.0.0.1", port=port)
    except OSError:  # the port is taken (another station?): any free one will do
        web = BackgroundStation(station.master, host="127.0.0.1", port=0)
    print(f"sats-sim: station page {web.url}#token={web.token}", flush=True)
    return web


def finish(
    out: Path,
    bag_dir: Path,
    names: list[str],
    world: World,
    interrupted: bool,
    verdict: dict[str, Any],
    timing: dict[str, Any],
) -> int:
    armed_s = world.released_ns * 1e-9 if world.released_ns is not None else None
    try:
        start_s = read_info(bag_dir).start_ns * 1e-9
    except Exception:  # no bag at all: the report says so below
        start_s = armed_s or 0.0
    # The report's settling time counts from the bag's start; the run's from the arm.
    settle = REPORT_SETTLE_S + max(0.0, (armed_s or start_s) - start_s)
    report = make_report(bag_dir, out / "report", settle_s=settle)
    summary = {
        "cars": len(names),
        "ok": bool(verdict["ok"]) and not interrupted,
        "problems": verdict["problems"] + (["interrupted"] if interrupted else []),
        "leader_path_error_max_m": report["path_error_max_m"].get(names[0]),
        "follower_distance_min_m": min(
            (report["distance_min_m"][c] for c in names[1:] if c in report["distance_min_m"]),
            default=None,
        ),
        "follower_distance_max_m": max(
            (report["distance_max_m"][c] for c in names[1:] if c in report["distance_max_m"]),
            default=None,
        ),
        "alarms": sum(len(v) for v in verdict["alarms"].values()),  # after the arm
        "alarms_by_car": verdict["alarms"],
        "stops": {c: report["stops_by_car"].get(c, []) for c in names},  # the whole bag
        "watchdog_stops": report["watchdog_stops"],
        "collisions": world.collisions,
        **timing,
        "clock": "simulated, lockstep" + (", at most real time" if world.realtime else ""),
        "interrupted": interrupted,
        "armed_s": armed_s,
        "attack_started_s": world.attack_started_s,
        "network_attacks": world.network_report,
        "bag": str(bag_dir),
        "report": str(report["table"]),
    }
    print(f"sats-sim: report in {out / 'report'}", flush=True)
    if summary["problems"]:
        print("sats-sim: NOT OK: " + "; ".join(summary["problems"]), flush=True)
    else:
        raised = sorted({a for names in verdict["alarms"].values() for a in names})
        stopped = ", ".join(f"{c} ({why})" for c, why in verdict["stopped"].items())
        what = (
            f"alarms {', '.join(raised) or 'none'}, stopped {stopped or 'none'} (under the attack)"
            if verdict["attack"]
            else "no alarm, no stop"
        )
        print(
            f"sats-sim: ok: {what}, no collision (real-time factor {timing['real_time_factor']})",
            flush=True,
        )
    print(json.dumps(summary), flush=True)
    if interrupted:
        return 130
    return 0 if summary["ok"] else 1
