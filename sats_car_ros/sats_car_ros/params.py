"""The controller's parameters: one table with defaults, ranges and descriptions.

The table is the single place a parameter is defined. The node declares ROS 2 parameters from
it, the station validates pushed values against it before sending anything, and
``ControllerConfig.from_values`` turns a validated mapping into the frozen configuration the
core runs on. Names are the original ``sats_car_ros`` names (params.yaml, bbX_motor.yaml); the
original's files themselves are converted by ``sats-migrate`` (``migrate.py``: ``lookahead``
counted path points there, metres here, and some keys belong to other nodes); the core's
fields use the thesis' names.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sats_car_ros.control import HeadwayGains, WheelPidGains, velocity_to_pwm_gain
from sats_car_ros.ekf import EKF_VARIANTS, EkfParams
from sats_car_ros.gps_check import GpsCheckParams
from sats_car_ros.range_checks import IntegrityParams
from sats_car_ros.safety import SafetyParams

Value = bool | int | float | str


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Value
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False  # needs a restart (rates, the PWM folder)
    choices: tuple[str, ...] = ()  # a string parameter's allowed values (empty: any)

    def validate(self, value: Any) -> Value:
        """Return ``value`` coerced to this parameter's type, or raise ValueError saying why."""
        kind = type(self.default)
        if kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f"{self.name}: expected true/false, got {value!r}")
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ValueError(f"{self.name}: expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ValueError(f"{self.name}: {value!r} is not one of {', '.join(self.choices)}")
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{self.name}: expected a number, got {value!r}")
        number = float(value) if kind is float else value
        if kind is int and not float(value).is_integer():
            raise ValueError(f"{self.name}: expected an integer, got {value!r}")
        if not math.isfinite(float(number)):
            raise ValueError(f"{self.name}: must be finite, got {value!r}")
        if self.low is not None and number < self.low:
            raise ValueError(f"{self.name}: {value} is below the minimum {self.low}")
        if self.high is not None and number > self.high:
            raise ValueError(f"{self.name}: {value} is above the maximum {self.high}")
        return int(number) if kind is int else float(number)


def _p(
    name: str,
    default: Value,
    description: str,
    low: float | None = None,
    high: float | None = None,
    read_only: bool = False,
    choices: tuple[str, ...] = (),
) -> ParamSpec:
    return ParamSpec(name, default, description, low, high, read_only, choices)


# Defaults are the original's launched values (params.yaml and bb1_motor.yaml) unless noted;
# where the port changed behaviour, the original's is the default and the change an option
# (the root README's "Differences from sats_car_ros" lists each).
SPECS: tuple[ParamSpec, ...] = (
    # High level (constant time headway, thesis eq. 4.1).
    _p("kp", 1.0, "headway gain on spacing error, 1/s^2", -10.0, 10.0),
    _p("kd", 2.0, "headway gain on range rate, 1/s", -10.0, 10.0),
    _p("h", 0.5, "time headway, s", 0.0, 10.0),
    _p("nom_dist", 0.5, "nominal (standstill) distance d0, m", 0.0, 50.0),
    _p("kpATK", 3.0, "attack-mode kp, 1/s^2", -10.0, 10.0),
    _p("kdATK", -1.0, "attack-mode kd, 1/s (negative destabilises: Dunn's kd <= -kp*h)", -10, 10),
    _p("hATK", 0.5, "attack-mode time headway, s", 0.0, 10.0),
    _p("hl_speed_limit", 1.5, "clamp of the integrated speed command, m/s", 0.0, 10.0),
    _p(
        "atk_mode_reset",
        True,
        "toggling hl_atk_mode restarts the speed integrator, the EKF and the wheel PIDs, as "
        "the original's setGlobals() did (false: switch gains without that transient)",
    ),
    # Lateral (pure pursuit, steering split).
    _p("L", 0.31, "track width between the left and right wheels, m", 0.05, 2.0),
    _p(
        "wheelbase_coefficient",
        1.0,
        "L_eff = coefficient * L in the steering split v(1 +/- kappa*L_eff/2) (original code: "
        "1; thesis eq. 6.4, cars that turn as if twice as wide: 2)",
        0.1,
        5.0,
    ),
    _p("pp_damping", 0.0, "pure-pursuit damping on the bearing rate, s (thesis §6.4.2)", 0, 5),
    _p(
        "lookahead",
        8.0,
        "leader goal point ahead of the closest path point, m (the original counted points: "
        "20 = 8.1 m); negative drives the path backwards",
        -100.0,
        100.0,
    ),
    _p("path_file", "", "leader path CSV (2 rows lat/lon, or columns lat,lon); '' = none"),
    _p("gps_mode", False, "this car follows the GPS path (leader) instead of the car ahead"),
    # Rates.
    _p("controller_rate", 50.0, "low-level loop rate, Hz", 1.0, 500.0, read_only=True),
    _p("high_level_rate", 5, "run the high level every N-th low-level tick", 1, 100),
    # Low level (per-wheel incremental PID, thesis eqs. 4.4/6.2). The original's params.yaml
    # comments ll_kp/ll_ki/ll_kd out, so its cars ran the code defaults 0.03/0.01/0.0025
    # (controller.py lines 399-401): the default here. Its params0.yaml holds 1.35/6.25/0.0008
    # for the standard cars (what the simulator configures, sim/sats_sim/data/sim_car.yaml),
    # params1.yaml 0.75/5.25/0.0005 for the big cars. Thesis Table 6.1's 0.5/0.3 belong to the
    # Matlab model's PI in volts, a different unit.
    _p("ll_kp", 0.03, "wheel PID proportional gain", 0.0, 20.0),
    _p("ll_ki", 0.01, "wheel PID integral gain, 1/s", 0.0, 100.0),
    _p("ll_kd", 0.0025, "wheel PID derivative gain, s", 0.0, 1.0),
    _p("pwm_sat", 0.85, "|PWM| limit (0.95 on performance cars)", 0.0, 1.0),
    # Motor model (bbX_motor.yaml).
    _p("aL", -2.74081632653, "left motor pole a, 1/s", -100.0, -0.001),
    _p("aR", -2.74081632653, "right motor pole a, 1/s", -100.0, -0.001),
    _p("bL", 0.801873682274, "left motor gain b, m/s^2 per V", 0.001, 100.0),
    _p("bR", 0.807646304422, "right motor gain b, m/s^2 per V", 0.001, 100.0),
    _p("deadbandL", 0.1475, "left ESC deadband, normalised PWM", 0.0, 0.5),
    _p("deadbandR", 0.1475, "right ESC deadband, normalised PWM", 0.0, 0.5),
    # EKF (params.yaml).
    _p("Q11", 0.0, "EKF process noise, range, m^2/s", 0.0, 1e6),
    _p("Q22", 200.0, "EKF process noise, range rate", 0.0, 1e6),
    _p("Q33", 0.0, "EKF process noise, bearing, deg^2/s", 0.0, 1e6),
    _p("Q44", 5000.0, "EKF process noise, bearing rate", 0.0, 1e6),
    _p("R11", 0.0002, "EKF lidar range noise, m^2", 1e-9, 1e6),
    _p("R22", 0.01, "EKF camera bearing noise, deg^2", 1e-9, 1e6),
    _p("Plim_r", 20.0, "EKF range-channel divergence limit", 0.0, 1e9),
    _p("Plim_th", 2000.0, "EKF bearing-channel divergence limit", 0.0, 1e9),
    _p(
        "ekf_variant",
        "original",
        "original (the 2016 algorithm: 10 Euler sub-steps, P0 = 0.001, reset on the norm of "
        "(P00, P11)) or exact (exact discrete prediction, reset on P00, wide restart)",
        choices=EKF_VARIANTS,
    ),
    # Safety.
    _p("master_timeout", 0.5, "stop and latch after no /master for this long, s", 0.05, 10.0),
    _p("sensor_timeout", 0.1, "stop and latch after no sensor_data for this long, s", 0.02, 5),
    _p("max_missed_ticks", 10, "stop and latch after this many missed ticks in a row", 2, 1000),
    _p("camera_timeout", 0.5, "camera bearings older than this are not used, s", 0.02, 10.0),
    _p("pwm_root", "/sys/class/pwm/pwmchip0", "sysfs PWM chip folder", read_only=True),
    _p("pwm_init", False, "export the channels, set the 20 ms period, enable", read_only=True),
    # Integrity (issue #11: range_checks.py, blind_stop.py, gps_check.py, auth.py).
    _p("range_crosscheck", True, "plausibility, rate and lidar-camera cross-checks, alarms"),
    _p("camera_fallback", True, "range from the camera while the lidar is untrusted"),
    _p("crosscheck_tolerance_m", 0.35, "lidar-camera disagreement allowed, m", 0.01, 10.0),
    _p(
        "crosscheck_tolerance_frac",
        0.25,
        "... or this fraction of the camera's distance, if larger (camera error grows)",
        0.0,
        2.0,
    ),
    _p("crosscheck_detect_steps", 3, "high-level steps of evidence before distrusting", 1, 100),
    _p("crosscheck_recover_steps", 10, "high-level steps of agreement to trust again", 1, 1000),
    _p("range_rate_limit", 6.0, "a range changing faster than this is implausible, m/s", 0.1, 100),
    _p("camera_max_range", 3.0, "camera distances beyond this are not used, m", 0.5, 20.0),
    _p("camera_min_confidence", 0.5, "camera targets below this confidence are ignored", 0, 1),
    _p("camera_lost_steps", 5, "steps without a plate the lidar sees before camera_lost", 1, 1000),
    _p(
        "bearing_hold",
        5.0,
        "camera lost: keep the last camera-steered curvature this long, s (0 = off)",
        0.0,
        60.0,
    ),
    _p("alarm_hold", 2.0, "an alarm stays raised this long after its cause ends, s", 0.0, 60.0),
    _p(
        "range_hold",
        1.0,
        "a follower without any range (lidar nor camera) this long brakes to a stop, s",
        0.1,
        60.0,
    ),
    _p(
        "blind_stop_decel",
        1.5,
        "braking of a follower that lost its range or bearing, m/s^2 (0 = drive on blind)",
        0.0,
        10.0,
    ),
    _p(
        "target_gate",
        2.0,
        "several plates: bearings this near the track are the car, deg",
        0.1,
        45.0,
    ),
    _p("headway_no_reverse", True, "a follower never reverses (and holds still when too close)"),
    _p("gps_check", True, "GPS jumps and drift against wheel odometry (the leader)"),
    _p("gps_noise", 1.0, "the GPS receiver's 1-sigma position noise per fix, m", 0.01, 20.0),
    _p(
        "gps_drift_tolerance",
        1.5,
        "mean GPS - odometry disagreement over 1 s before the GPS is untrusted, m",
        0.1,
        50.0,
    ),
    _p("gps_dead_reckon", 15.0, "GPS untrusted this long: the leader brakes to a stop, s", 0, 600),
    _p(
        "simulated",
        False,
        "this controller drives a simulated car (the SIL sets it; sats-attack checks it)",
        read_only=True,
    ),
    _p(
        "command_key_file",
        "",
        "shared HMAC key for car_command and /master ('' = $SATS_COMMAND_KEY_FILE / "
        "$SATS_COMMAND_KEY, none: nothing is authenticated)",
        read_only=True,
    ),
    _p(
        "command_window",
        30.0,
        "with a key: signed commands, /master and pushes stamped further than this from the "
        "car's clock are refused, s (0 = no window; station and cars keep their clocks "
        "within it)",
        0.0,
        86400.0,
        read_only=True,
    ),
    _p(
        "file_dirs",
        "",
        "folders a running car takes path_file and params_file from (comma-separated; '' = "
        "the folders of the files it started with)",
        read_only=True,
    ),
)

SPEC_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in SPECS}


def validate(values: Mapping[str, Any]) -> dict[str, Value]:
    """Validate a partial or full mapping; raise ValueError naming every bad entry."""
    errors: list[str] = []
    out: dict[str, Value] = {}
    for name, value in values.items():
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            errors.append(f"{name}: no such controller parameter")
            continue
        try:
            out[name] = spec.validate(value)
        except ValueError as err:
            errors.append(str(err))
    if errors:
        raise ValueError("; ".join(errors))
    return out


def defaults() -> dict[str, Value]:
    return {s.name: s.default for s in SPECS}


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the control core runs on, validated and immutable."""

    nominal: HeadwayGains
    attack: HeadwayGains
    speed_limit_mps: float
    atk_mode_reset: bool
    track_width_m: float
    wheelbase_coefficient: float
    pp_damping_s: float
    lookahead_m: float
    path_file: str
    gps_mode: bool
    controller_rate_hz: float
    high_level_every: int
    wheel_left: WheelPidGains
    wheel_right: WheelPidGains
    deadband_left: float
    deadband_right: float
    pwm_sat: float
    ekf: EkfParams
    safety: SafetyParams
    camera_timeout_s: float
    pwm_root: str
    pwm_init: bool
    integrity: IntegrityParams
    gps_check: GpsCheckParams
    command_key_file: str

    @property
    def dt_s(self) -> float:
        return 1.0 / self.controller_rate_hz

    @property
    def high_level_dt_s(self) -> float:
        return self.high_level_every / self.controller_rate_hz

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> ControllerConfig:
        """Build from a mapping of parameter values (missing ones take their defaults)."""
        v: dict[str, Any] = defaults()
        v.update(validate(values))

        def wheel(side: str) -> WheelPidGains:
            return WheelPidGains(
                kp=v["ll_kp"],
                ki=v["ll_ki"],
                kd=v["ll_kd"],
                velocity_to_pwm=velocity_to_pwm_gain(v[f"a{side}"], v[f"b{side}"]),
                pwm_sat=v["pwm_sat"],
            )

        return cls(
            nominal=HeadwayGains(v["kp"], v["kd"], v["h"], v["nom_dist"]),
            attack=HeadwayGains(v["kpATK"], v["kdATK"], v["hATK"], v["nom_dist"]),
            speed_limit_mps=v["hl_speed_limit"],
            atk_mode_reset=v["atk_mode_reset"],
            track_width_m=v["L"],
            wheelbase_coefficient=v["wheelbase_coefficient"],
            pp_damping_s=v["pp_damping"],
            lookahead_m=v["lookahead"],
            path_file=v["path_file"],
            gps_mode=v["gps_mode"],
            controller_rate_hz=v["controller_rate"],
            high_level_every=v["high_level_rate"],
            wheel_left=wheel("L"),
            wheel_right=wheel("R"),
            deadband_left=v["deadbandL"],
            deadband_right=v["deadbandR"],
            pwm_sat=v["pwm_sat"],
            ekf=EkfParams(
                q_range=v["Q11"],
                q_range_rate=v["Q22"],
                q_bearing=v["Q33"],
                q_bearing_rate=v["Q44"],
                r_range=v["R11"],
                r_bearing=v["R22"],
                p_limit_range=v["Plim_r"],
                p_limit_bearing=v["Plim_th"],
                variant=v["ekf_variant"],
            ),
            safety=SafetyParams(
                master_timeout_s=v["master_timeout"],
                sensor_timeout_s=v["sensor_timeout"],
                max_missed_ticks=v["max_missed_ticks"],
            ),
            camera_timeout_s=v["camera_timeout"],
            pwm_root=v["pwm_root"],
            pwm_init=v["pwm_init"],
            integrity=IntegrityParams(
                enabled=v["range_crosscheck"],
                camera_fallback=v["camera_fallback"],
                tolerance_m=v["crosscheck_tolerance_m"],
                tolerance_frac=v["crosscheck_tolerance_frac"],
                detect_steps=v["crosscheck_detect_steps"],
                recover_steps=v["crosscheck_recover_steps"],
                max_range_rate_mps=v["range_rate_limit"],
                camera_max_range_m=v["camera_max_range"],
                min_camera_confidence=v["camera_min_confidence"],
                camera_lost_steps=v["camera_lost_steps"],
                alarm_hold_s=v["alarm_hold"],
                bearing_hold_s=v["bearing_hold"],
                range_hold_s=v["range_hold"],
                blind_stop_decel_mps2=v["blind_stop_decel"],
                target_gate_deg=v["target_gate"],
                no_reverse=v["headway_no_reverse"],
            ),
            gps_check=GpsCheckParams(
                enabled=v["gps_check"],
                noise_m=v["gps_noise"],
                drift_tolerance_m=v["gps_drift_tolerance"],
                dead_reckon_s=v["gps_dead_reckon"],
            ),
            command_key_file=v["command_key_file"],
        )
