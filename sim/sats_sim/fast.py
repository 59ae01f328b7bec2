"""Fast mode: the platoon on the track with the real control core, no ROS, no wall clock.

Every car runs ``sats_car_ros.car_runtime.CarRuntime`` (the controller node's runtime: its
control core, safety supervisor, input order, command and ``/master`` checks) at the
controller rate, fed by ``sensors.SensorModel`` and driving ``dynamics.Dynamics``; the station
arms every car with ``/master`` at the start and keeps its heartbeat going (``MasterLink``).
The leader follows the GPS path at a fixed speed (velocity mode, as thesis §6.3); each
follower follows the car ahead on lidar range and camera bearing (constant time headway + pure
pursuit).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from sats_car_ros.auth import CommandSigner, MasterSigner
from sats_car_ros.car_runtime import CameraFrame, CarRuntime, RuntimeSettings
from sats_car_ros.control import Mode
from sats_car_ros.params import ControllerConfig
from sats_car_ros.path import GeoPath
from sats_car_ros.station import MonitorParams, MonitorVerdict, StringMonitor
from sats_car_ros.track import load_track
from sats_pixy.estimators import EstimatorSettings, FrameEstimate, FrameEstimator
from sats_pixy.virtual import PixyNoise, PlateProjector, PlateView
from sats_sim.attacks import Attack, AttackScenario, SensorFrame, Tamper, View
from sats_sim.car_file import SIM_CAR_VALUES
from sats_sim.dynamics import CarParams, CarState, Dynamics
from sats_sim.sensors import (
    NORMALS_PER_READING,
    Contacts,
    NoiseParams,
    SensorModel,
    Values,
    plate_view,
)

FloatArray = npt.NDArray[np.float64]

# Leader and follower settings of the main job (thesis §6.4: leader at 2 m/s on GPS).
LEADER_VALUES: dict[str, Any] = {**SIM_CAR_VALUES, "gps_mode": True, "lookahead": 8.0}
FOLLOWER_VALUES: dict[str, Any] = {
    **SIM_CAR_VALUES,  # the simulated car's own file (car_file.py)
    # The original's 1.5 m/s integrator clamp would leave a follower behind a 2 m/s leader.
    "hl_speed_limit": 4.0,
}
# A platoon at rest stands at the headway law's standstill spacing d0 (nom_dist, 0.5 m), which
# is also where the original's EKF starts its range (x0 = 0.5 m). From farther away (1.0 m was
# the start here before the original EKF became the default) its first range is gated out,
# restarted at d0 + h*v with its covariance kept, and the lock-on kicks the range rate by
# 15/s x the 0.5 m error: the follower launches at 2.8 m/s and comes within 0.1 m of the car
# ahead (README, "Differences from sats_car_ros"). Scenario.initial_gap_m still takes any gap.
START_GAP_M = 0.5
RECORD_EVERY_TICKS = 5  # 10 Hz records at 50 Hz
MONITOR_EVERY_TICKS = 25  # the station monitor's verdict at 2 Hz


@dataclass(frozen=True)
class Scenario:
    cars: int = 2
    duration_s: float = 60.0
    leader_speed_mps: float = 2.0
    lookahead_m: float = 8.0
    initial_gap_m: float = START_GAP_M  # bumper to bumper, between consecutive cars at start
    start_index: int = 0
    noise: NoiseParams = field(default_factory=NoiseParams)
    seed: int = 1
    # GPS/INS solution latency to the controller (receiver filtering, serial, ROS), seconds.
    gps_latency_s: float = 0.0
    track_file: str | None = None
    leader_values: Mapping[str, Any] = field(default_factory=dict)
    follower_values: Mapping[str, Any] = field(default_factory=dict)
    # The leader's velocity-mode disturbance: speed + amplitude*cos(2*pi*t/period).
    leader_amplitude_mps: float = 0.0
    leader_period_s: float = 0.0
    # Attack scenarios (sats_sim.attacks) acting on the readings fed to the cores.
    attacks: tuple[Attack, ...] = ()
    # The station signs car_command and the cars check it (auth.py); None: no key.
    command_key: bytes | None = None


@dataclass
class Trace:
    """10 Hz records of one car."""

    t: list[float] = field(default_factory=list)
    lat: list[float] = field(default_factory=list)
    lon: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)
    path_error: list[float] = field(default_factory=list)
    gap: list[float] = field(default_factory=list)  # true bumper gap to the car ahead, m
    alarms: list[float] = field(default_factory=list)  # CarStatus.ALARM_* bits
    distance: list[float] = field(default_factory=list)  # the controller's range estimate, m
    blind: list[float] = field(default_factory=list)  # 1: braking/stopped blind (BlindStop)
    armed: list[float] = field(default_factory=list)  # 1: the safety supervisor allows driving

    def arrays(self) -> dict[str, FloatArray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


@dataclass
class Result:
    scenario: Scenario
    traces: list[Trace]
    collisions: int
    path: GeoPath

    def summary(self, settle_s: float = 10.0) -> dict[str, Any]:
        """Figures after the start transient: per-car path error, the followers' gaps."""
        out: dict[str, Any] = {"cars": self.scenario.cars, "collisions": self.collisions}
        errors, gaps = [], []
        for trace in self.traces:
            a = trace.arrays()
            keep = a["t"] >= settle_s
            errors.append(float(np.max(a["path_error"][keep])) if keep.any() else math.nan)
            g = a["gap"][keep]
            if g.size and np.isfinite(g).any():
                gaps.append((float(np.nanmin(g)), float(np.nanmax(g))))
        out["path_error_max_m"] = errors
        out["leader_path_error_max_m"] = errors[0]
        out["follower_gap_m"] = gaps
        if gaps:
            out["follower_distance_min_m"] = min(g[0] for g in gaps)
            out["follower_distance_max_m"] = max(g[1] for g in gaps)
        return out


def place_cars(path: GeoPath, count: int, start_index: int, spacing_m: float) -> list[CarState]:
    """Cars on the path, the leader at ``start_index``, each next one ``spacing_m`` behind."""
    states = []
    for k in range(count):
        i = path.index_ahead(start_index, -k * spacing_m) if k else start_index
        j = (i + 1) % path.lat.size
        heading = math.atan2(
            (path.lon[j] - path.lon[i]) * path.m_lon, (path.lat[j] - path.lat[i]) * path.m_lat
        )
        states.append(CarState(float(path.lat[i]), float(path.lon[i]), heading % (2 * math.pi)))
    return states


class CameraRanging:
    """The camera's plate distance in fast mode: the SIL's virtual Pixy projection and the
    camera node's estimator (``sats_pixy``), so both simulators range alike."""

    def __init__(self, seed: int) -> None:
        # The jitter of 256 frames in one draw: nothing else draws from this projector.
        self.projector = PlateProjector(noise=PixyNoise(), seed=seed, draw_ahead=256)
        self.estimator = FrameEstimator(EstimatorSettings(bearing_model="pinhole"))

    def plate(
        self, range_m: float, bearing_deg: float, relative_heading_deg: float
    ) -> tuple[float, float, float]:
        """:meth:`measure` of a frame of this one plate (a PlateView's fields), building
        nothing more (fast mode: a frame per car and tick)."""
        blocks = self.projector.project_one(range_m, bearing_deg, relative_heading_deg)
        theta, distance, confidence = self.estimator.estimate_target(blocks)
        return distance, confidence, theta

    def empty(self) -> tuple[float, float, float]:
        """:meth:`measure` of a frame without a plate."""
        theta, distance, confidence = self.estimator.estimate_target(
            self.projector.project_frame(())
        )
        return distance, confidence, theta

    def heights(self, views: tuple[View, ...]) -> list[float]:
        """Each plate's block height in pixels, one per view (0: out of view or too small)."""
        out = []
        for v in views:
            block = self.projector.plate_block(
                PlateView(v.range_m, v.bearing_deg, v.relative_heading_deg)
            )
            out.append(float(block.height) if block is not None else 0.0)
        return out

    def frame(self, views: tuple[View, ...]) -> FrameEstimate:
        """The camera node's whole estimate of one frame (every block, the chosen one)."""
        return self.plates_frame(
            [PlateView(v.range_m, v.bearing_deg, v.relative_heading_deg) for v in views]
        )

    def plates_frame(self, plates: list[PlateView]) -> FrameEstimate:
        """:meth:`frame` of plates already in the projector's terms."""
        return self.estimator.estimate(self.projector.project_frame(plates))


class FastSim:
    """One scenario, stepped at the controller rate."""

    def __init__(self, scenario: Scenario, car_params: CarParams | None = None) -> None:
        self.sc = scenario
        self.path = load_track(scenario.track_file)
        self.params = car_params or CarParams.default()
        self.dyn = Dynamics(float(self.path.lat.mean()))
        self.sensors = SensorModel(self.dyn, scenario.noise, seed=scenario.seed)
        leader_cfg = ControllerConfig.from_values(
            {**LEADER_VALUES, "lookahead": scenario.lookahead_m, **scenario.leader_values}
        )
        follower_cfg = ControllerConfig.from_values({**FOLLOWER_VALUES, **scenario.follower_values})
        self.t = 0.0
        self.names = [f"bb{k + 1}" for k in range(scenario.cars)]
        key = scenario.command_key
        self.runtimes = [
            CarRuntime(
                leader_cfg if k == 0 else follower_cfg,
                self.path if k == 0 else None,
                RuntimeSettings(name, key),
            )
            for k, name in enumerate(self.names)
        ]
        self.cores = [r.core for r in self.runtimes]
        self.signer = CommandSigner(key, "fast") if key else None
        self.leader_mode = Mode(
            hl_active=True,
            ll_active=True,
            vel_mode=True,
            command_velocity=scenario.leader_speed_mps,
            d_amplitude=scenario.leader_amplitude_mps,
            d_period=scenario.leader_period_s,
        )
        self.send_command(0, self.leader_mode)
        for k in range(1, scenario.cars):
            self.send_command(k, Mode(hl_active=True, ll_active=True))
        self.tamper = Tamper(scenario.attacks, self.dyn.m_lat, self.dyn.m_lon)
        self.cameras = [CameraRanging(scenario.seed + 100 + k) for k in range(scenario.cars)]
        # Every plate's block under attack, from its own projector (the chosen plate's
        # estimator keeps its frame-to-frame tracking state undisturbed).
        self.block_cameras = [CameraRanging(scenario.seed + 200 + k) for k in range(scenario.cars)]
        spacing = scenario.initial_gap_m + self.params.length_m
        self.states = place_cars(self.path, scenario.cars, scenario.start_index, spacing)
        self.traces = [Trace() for _ in range(scenario.cars)]
        self.dt = leader_cfg.dt_s
        self._gps_queue: deque[tuple[float, float, float, float]] = deque()
        self.ticks = 0
        self.contacts = Contacts(scenario.cars)  # the SIL's collision rule too
        self._armed = [False] * scenario.cars  # the last tick's safety decision, per car
        self._frames = [CameraFrame(()) for _ in range(scenario.cars)]
        self.before_tick: list[Any] = []  # callables(sim) run at the start of every tick
        # The last tick's sensor values of every car (SensorModel.values, Reading's order).
        self.readings: list[Values] = []
        # The station's string-stability monitor, fed the 10 Hz status as the master node is.
        self.monitor: StringMonitor | None = None
        self.monitor_log: list[MonitorVerdict] = []
        # The station's /master: the arm pulse now, then its heartbeat, and the forgeries of
        # the scenario's rogue_master attacks.
        self.master = MasterLink(self, scenario.attacks)

    def send_command(self, car: int, mode: Mode, frame_id: str | None = None) -> bool:
        """A car_command as the station sends it (signed when there is a key), or with the
        given ``frame_id`` (a forgery). True when the car applied it."""
        if frame_id is None:
            fields = dataclasses.asdict(mode)
            frame_id = self.signer.sign(self.names[car], fields) if self.signer else ""
        return self.runtimes[car].on_command(mode, frame_id, self.t).accepted

    def step(self) -> None:
        """One controller tick for every car, then the dynamics over the tick."""
        gps_due = self.ticks % self.cores[0].config.high_level_every == 0
        record = self.ticks % RECORD_EVERY_TICKS == 0
        for hook in self.before_tick:
            hook(self)
        t, params, states = self.t, self.params, self.states
        length = params.length_m
        attacked = bool(self.tamper.attacks)
        readings: list[Values] = []
        # Every car's noise in one draw, the same numbers as car by car; not when an attack on
        # the camera may draw its own between two cars' readings.
        draws: list[Any] = (
            [None] * len(states)
            if attacked
            else self.sensors.rng.standard_normal((len(states), NORMALS_PER_READING)).tolist()
        )
        # One pass per car in plain floats: numpy across the cars was measured slower for up to
        # ten cars (sats_sim.dynamics), so the savings are in what each car does not build.
        values, cameras, frames, isnan = self.sensors.values, self.cameras, self._frames, math.isnan
        for k, runtime in enumerate(self.runtimes):
            state = states[k]
            ahead = states[k - 1] if k else None
            r = values(state, params, ahead, draws[k])
            readings.append(r)
            left, right, front, lat, lon, yaw, bearings, fwd, side = r
            # The plate of the car ahead as the camera sees it (the SIL's view too).
            plate = plate_view(state, ahead, fwd, side, length)
            seen = plate is not None
            views: tuple[View, ...] = ()
            tampered_views: tuple[View, ...] = ()
            if attacked:
                if plate is not None:
                    views = (View(*plate),)
                tampered = self.tamper.apply(k, t, SensorFrame(front, lat, lon, views))
                front, lat, lon = tampered.front_range_m, tampered.lat_deg, tampered.lon_deg
                tampered_views = tampered.views
            runtime.on_sensor(left, right, front, t)
            if k == 0:
                if gps_due:
                    self._gps_queue.append((t, lat, lon, yaw))
                while self._gps_queue and self._gps_queue[0][0] <= t - self.sc.gps_latency_s:
                    _, g_lat, g_lon, g_yaw = self._gps_queue.popleft()
                    runtime.on_gps(g_lat, g_lon, g_yaw, t)
                continue
            if attacked and tampered_views != views:  # the camera was attacked: other plates
                noise = self.sc.noise.camera_deg
                bearings = tuple(
                    v.bearing_deg + noise * float(self.sensors.rng.standard_normal())
                    for v in tampered_views
                )
                # The camera node's choice among the plates, and every plate's block height
                # as the virtual Pixy sees it: the runtime derives each block's distance from
                # its height, as on the car.
                e = cameras[k].frame(tampered_views)
                target = e.blocks[e.target_index].height if e.target_found else 0.0
                heights = self.block_cameras[k].heights(tampered_views)
                frame = CameraFrame(bearings, e.target_found, e.distance, e.confidence, e.theta,
                                    float(target), heights)  # fmt: skip
                runtime.on_camera(frame, t)
            elif seen or bearings:
                # One plate (or none) ranged by the camera node's estimator; the bearings are
                # the sensor model's, so the frame has no blocks to give heights for.
                distance, confidence, theta = (
                    cameras[k].plate(*plate) if plate is not None else cameras[k].empty()
                )
                # The car's own frame object, refilled: the runtime holds a frame only until
                # the tick below applies it, and a new one per car and tick costs more.
                frame = frames[k]
                frame.all_thetas_deg, frame.distance_m = bearings, distance
                frame.confidence, frame.theta_deg = confidence, theta
                frame.target_found = not isnan(theta)  # the estimator chose a plate
                runtime.on_camera(frame, t)
        self.readings = readings
        self.master.step(self)
        move, dt, armed = self.dyn.step, self.dt, self._armed
        for k, (runtime, state) in enumerate(zip(self.runtimes, states, strict=True)):
            result = runtime.tick(t)
            armed[k] = result.allowed
            out = result.output
            move(state, params, out.pwm_out_l, out.pwm_out_r, dt)
        if record:
            self._record(readings)
        self.t += self.dt
        self.ticks += 1

    def _record(self, readings: list[Values]) -> None:
        """The 10 Hz trace of every car (and the station monitor's input)."""
        t, states, length = self.t, self.states, self.params.length_m
        # Every car's path error in one query: it scans the whole track polyline.
        errors = self.path.path_errors_m(
            np.array([s.lat_deg for s in states]), np.array([s.lon_deg for s in states])
        ).tolist()
        for k, (state, trace) in enumerate(zip(states, self.traces, strict=True)):
            trace.t.append(t)
            trace.lat.append(state.lat_deg)
            trace.lon.append(state.lon_deg)
            trace.speed.append(state.speed_mps)
            trace.path_error.append(errors[k])
            gap = math.nan
            if k:
                _, _, _, _, _, _, _, fwd, side = readings[k]
                gap = fwd - length
                self.contacts.update(k, fwd, side, length)
            trace.gap.append(gap)
            core = self.cores[k]
            trace.alarms.append(float(core.alarms(t)))
            trace.distance.append(core.high_level.distance_m)
            trace.blind.append(float(core.blind.engaged))
            trace.armed.append(float(self._armed[k]))
            if self.monitor is not None:
                self.monitor.add(self.names[k], t, core.speed_mps, core.high_level.distance_m)
        if self.monitor is not None and self.ticks % MONITOR_EVERY_TICKS == 0:
            self.monitor_log.append(self.monitor.evaluate(t, self.names))

    def run(self) -> Result:
        steps = round(self.sc.duration_s / self.dt)
        for _ in range(steps):
            self.step()
        return Result(self.sc, self.traces, self.contacts.count, self.path)


class MasterLink:
    """``/master`` in fast mode: the station's arm pulse and heartbeat (signed when there is a
    key) to every car's runtime, and a rogue publisher's forgeries (``rogue_master``
    attacks)."""

    HEARTBEAT_S = 0.1

    def __init__(self, sim: FastSim, attacks: tuple[Attack, ...]) -> None:
        key = sim.sc.command_key
        self.signer = MasterSigner(key, "fast") if key else None
        self.attacks = [a for a in attacks if a.kind == "rogue_master"]
        self.estop_s = min((a.param("station_estop_s") for a in self.attacks), default=math.inf)
        silent = [
            a.param("station_silent_s") for a in self.attacks if a.param("station_silent_s") >= 0
        ]
        self.silent_s = min(silent, default=math.inf)
        self._next_beat = 0.0
        self._next_rogue: dict[int, float] = {}
        self._recorded: list[tuple[str, bool, int]] = []  # the station's arm pulse, for replay
        self.sent = self.applied = 0
        self._rogue_started = False
        self._guess = MasterSigner(b"attacker-guess-of-the-key", "rogue")
        self._publish(sim, False)  # the operator's arm: off then on
        self._publish(sim, True)

    def _stamp_ns(self, t_s: float) -> int:
        return round(t_s * 1e9)

    def _publish(self, sim: FastSim, on: bool) -> None:
        stamp = self._stamp_ns(sim.t) + len(self._recorded)  # strictly increasing
        frame_id = self.signer.sign(on, False, stamp) if self.signer else ""
        if len(self._recorded) < 3:
            self._recorded.append((frame_id, on, stamp))  # the arm pulse and one beat
        self._deliver(sim, frame_id, on, stamp)

    def _deliver(self, sim: FastSim, frame_id: str, on: bool, stamp: int) -> bool:
        applied_on = False
        for runtime in sim.runtimes:
            d = runtime.on_master(frame_id, on, False, stamp, sim.t)
            applied_on = applied_on or (d.heartbeat and d.master_on)
        return applied_on

    def step(self, sim: FastSim) -> None:
        if sim.t >= self._next_beat and sim.t < self.silent_s:
            self._next_beat += self.HEARTBEAT_S
            self._publish(sim, sim.t < self.estop_s)
        for i, a in enumerate(self.attacks):
            if a.active(sim.t) and sim.t >= self._next_rogue.get(i, -math.inf):
                self._next_rogue[i] = sim.t + a.param("period_s")
                self._rogue_pulse(sim, a)

    def _rogue_pulse(self, sim: FastSim, a: Attack) -> None:
        """The rogue's arm (off -> on) the first time, then its ``on`` heartbeat, forged."""
        forgery = a.param("forgery")
        first = not self._rogue_started
        self._rogue_started = True
        if forgery == "replay":
            recorded = self._recorded
            pulse = recorded[:2] if first else recorded[2:3]
        else:
            values = (False, True) if first else (True,)
            pulse = []
            for j, on in enumerate(values):
                stamp = self._stamp_ns(sim.t) + j
                tag = self._guess.sign(on, False, stamp) if forgery == "wrong_key" else ""
                pulse.append((tag, on, stamp))
        for frame_id, on, stamp in pulse:
            self.sent += 1
            if self._deliver(sim, frame_id, on, stamp) and on:
                self.applied += 1


def run_fast(scenario: Scenario) -> Result:
    return FastSim(scenario).run()


# Attack scenarios (sats_sim.attacks) ---------------------------------------------------------

# The station monitor's: a verdict on an attack run means what the station says live.
DISTURBANCE_FLOOR_MPS = MonitorParams.disturbance_floor_mps
SMOOTH_S = MonitorParams.smooth_s
STOPPED_MPS = 0.05  # a follower slower than this at the end of the run is at rest
COUNTERMEASURES_OFF: dict[str, Any] = {
    "range_crosscheck": False,
    "camera_fallback": False,
    "bearing_hold": 0.0,
    "blind_stop_decel": 0.0,
    "headway_no_reverse": False,
    "gps_check": False,
}
FAST_COMMAND_KEY = b"sats-fast-sim-command-key"  # the run's own key; a rogue does not have it


def attack_fast_scenario(spec: AttackScenario, countermeasure: bool = True) -> Scenario:
    """The fast-mode scenario of an attack scenario, with or without the countermeasures."""
    follower = dict(FOLLOWER_VALUES)
    if not countermeasure:
        follower.update(COUNTERMEASURES_OFF)
    return Scenario(
        cars=spec.cars,
        duration_s=spec.duration_s,
        leader_speed_mps=spec.leader_speed_mps,
        leader_amplitude_mps=spec.leader_amplitude_mps,
        leader_period_s=spec.leader_period_s,
        seed=spec.seed,
        follower_values=follower,
        leader_values={} if countermeasure else COUNTERMEASURES_OFF,
        attacks=spec.attacks,
        command_key=FAST_COMMAND_KEY if countermeasure else None,
    )


class _ControlAttacks:
    """Attacks on what a car is told (gains, rogue commands), run before every tick."""

    def __init__(self, attacks: tuple[Attack, ...]) -> None:
        self.attacks = [a for a in attacks if a.kind in ("gains", "rogue_command")]
        self._state: dict[int, str] = {}
        self._next_send: dict[int, float] = {}
        self.sent = self.applied = 0

    def __call__(self, sim: FastSim) -> None:
        for i, a in enumerate(self.attacks):
            k = a.target_index
            if a.kind == "gains":
                self._gains(sim, i, a, k)
            elif a.active(sim.t) and sim.t >= self._next_send.get(i, -math.inf):
                self._next_send[i] = sim.t + a.param("period_s")
                self._rogue(sim, a, k)

    def _gains(self, sim: FastSim, i: int, a: Attack, k: int) -> None:
        want = "idle"
        if a.active(sim.t):
            want = "attack"
            if a.param("mode") == "active" and sim.t < a.start_s + a.param("disturbance_s"):
                want = "disturb"
        if self._state.get(i, "idle") == want:
            return
        if want == "disturb":
            speed = max(0.0, sim.cores[k].speed_mps - a.param("disturbance_mps"))
            mode = Mode(hl_active=True, ll_active=True, vel_mode=True, command_velocity=speed)
        else:
            mode = Mode(hl_active=True, ll_active=True, hl_atk_mode=want != "idle")
        # The attacker is an insider: it reconfigures its own car through the station.
        sim.send_command(k, mode)
        self._state[i] = want

    def _rogue(self, sim: FastSim, a: Attack, k: int) -> None:
        mode = Mode(**a.param("fields"))
        name = sim.names[k]
        if a.param("forgery") == "wrong_key":
            guess = CommandSigner(b"attacker-guess-of-the-key", "rogue")
            frame_id = guess.sign(name, dataclasses.asdict(mode))
        else:
            frame_id = name  # what an unmodified station (or ros2 topic pub) sends
        self.sent += 1
        if sim.send_command(k, mode, frame_id):
            self.applied += 1


def run_attack(spec: AttackScenario, countermeasure: bool = True) -> dict[str, Any]:
    """One attack scenario in fast mode: the contract's JSON fields and a few more."""
    from sats_sim.research.gains import TABLE_5_1  # noqa: PLC0415

    scenario = attack_fast_scenario(spec, countermeasure)
    per_car: dict[int, dict[str, Any]] = {}
    for a in spec.attacks:
        if a.kind == "gains":
            g = TABLE_5_1[a.param("gains")]
            per_car[a.target_index] = {"kpATK": g.kp, "kdATK": g.kd, "hATK": g.h}
    sim = FastSim(scenario)
    for k, values in per_car.items():
        merged = {**FOLLOWER_VALUES, **scenario.follower_values, **values}
        sim.runtimes[k].reconfigure(ControllerConfig.from_values(merged))
    control = _ControlAttacks(spec.attacks)
    sim.before_tick.append(control)
    if countermeasure:
        sim.monitor = StringMonitor()
    result = sim.run()
    sent, applied = control.sent, control.applied
    sent, applied = sent + sim.master.sent, applied + sim.master.applied
    return attack_summary(spec, result, countermeasure, sent, applied, sim.monitor_log)


def scenario_dt(result: Result) -> float:
    t = result.traces[0].t
    return (t[1] - t[0]) / RECORD_EVERY_TICKS if len(t) > 1 else 0.02


def attack_summary(
    spec: AttackScenario,
    result: Result,
    countermeasure: bool,
    rogue_sent: int = 0,
    rogue_applied: int = 0,
    monitor_log: list[MonitorVerdict] | None = None,
) -> dict[str, Any]:
    from sats_car_ros.metrics import (  # noqa: PLC0415
        disturbance_carrier,
        smoothed_speed_peaks,
        string_stability,
        velocity_spread,
    )

    arrays = [t.arrays() for t in result.traces]
    t = arrays[0]["t"]
    start = spec.first_start_s
    settled = t >= spec.settle_s
    alarms = np.vstack([a["alarms"] for a in arrays]).astype(np.int64)
    any_alarm = np.bitwise_or.reduce(alarms, axis=0)
    after = (t >= start) & (any_alarm != 0)
    before = (t >= spec.settle_s) & (t < start) & (any_alarm != 0)
    car_ttd = float(t[after][0] - start) if after.any() else None
    # The station monitor's alarm (string stability), the detector of attacks on the gains.
    log = monitor_log or []
    monitor_after = [v for v in log if v.alarm and v.time_s >= start]
    monitor_before = [v for v in log if v.alarm and spec.settle_s <= v.time_s < start]
    monitor_ttd = monitor_after[0].time_s - start if monitor_after else None
    candidates = [x for x in (car_ttd, monitor_ttd) if x is not None]
    ttd = min(candidates) if candidates else None
    detected = ttd is not None
    detected_by = [
        name for name, x in (("car alarms", car_ttd), ("station monitor", monitor_ttd))
        if x is not None
    ]  # fmt: skip
    speeds = np.vstack([a["speed"] for a in arrays])[:, settled]
    # The verdict is on the disturbance, not on the 10 Hz jitter the wheel loops leave on the
    # speed (noise-free runs attenuate by 2-3 % per car, noisy ones' raw peaks do not): a 1 s
    # moving average keeps an 8 s oscillation within 3 % (the same factor for every car).
    window = round(SMOOTH_S / (RECORD_EVERY_TICKS * scenario_dt(result)))
    peaks = smoothed_speed_peaks(speeds, window, spec.leader_speed_mps)
    # From the first car that carries a disturbance (the leader's, or an active attacker's);
    # with none, from the leader.
    first = disturbance_carrier(peaks, DISTURBANCE_FLOOR_MPS) or 0
    verdict = string_stability(peaks[first:])
    gaps = np.vstack([a["gap"] for a in arrays[1:]])[:, settled]
    low, high = spec.band_m
    in_band = bool(np.all((gaps >= low) & (gaps <= high)))
    bits = int(np.bitwise_or.reduce(any_alarm[t >= start])) if car_ttd is not None else 0
    from sats_car_ros.alarms import alarm_names  # noqa: PLC0415

    return {
        "scenario": spec.name,
        "countermeasure": countermeasure,
        "kinds": sorted({a.kind for a in spec.attacks}),
        "detected": detected,
        "time_to_detect_s": None if ttd is None else round(ttd, 2),
        "within_budget": bool(detected and ttd is not None and ttd <= spec.detection_budget_s),
        "detection_budget_s": spec.detection_budget_s,
        "alarms": alarm_names(bits),
        "detected_by": detected_by,
        "monitor_suspect": monitor_after[0].suspect if monitor_after else "",
        "monitor_time_to_detect_s": None if monitor_ttd is None else round(monitor_ttd, 2),
        "false_alarms_before_attack": int(before.sum()) + len(monitor_before),
        "collisions": result.collisions,
        "string_stable": verdict.string_stable,
        "speed_amplification": round(verdict.amplification, 3),
        "speed_peaks_mps": [round(float(p), 3) for p in peaks],
        "string_stability_from": f"bb{first + 1}",
        "velocity_spread_mps": round(velocity_spread(speeds), 3),
        "follower_distance_min_m": round(float(np.nanmin(gaps)), 3),
        "follower_distance_max_m": round(float(np.nanmax(gaps)), 3),
        "path_error_max_m": [round(float(np.nanmax(a["path_error"][settled])), 3) for a in arrays],
        "band_m": list(spec.band_m),
        "in_band": in_band,
        "blind_stops": [f"bb{k + 1}" for k, a in enumerate(arrays) if a["blind"].any()],
        "stopped_at_end": [
            f"bb{k + 1}" for k, a in enumerate(arrays) if k and abs(a["speed"][-1]) < STOPPED_MPS
        ],
        "armed_after_estop": _armed_after_estop(spec, arrays),
        "rogue_commands_sent": rogue_sent,
        "rogue_commands_applied": rogue_applied,
    }


def _armed_after_estop(spec: AttackScenario, arrays: list[dict[str, FloatArray]]) -> list[str]:
    """Cars the safety supervisor let drive after the station's e-stop (``rogue_master``)."""
    estops = [a.param("station_estop_s") for a in spec.attacks if a.kind == "rogue_master"]
    if not estops:
        return []
    late = min(estops) + 0.5  # the e-stop has reached every car
    return [
        f"bb{k + 1}" for k, a in enumerate(arrays) if np.any((a["t"] >= late) & (a["armed"] > 0.5))
    ]
