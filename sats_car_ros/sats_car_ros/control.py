"""Control laws of the sats car: pure functions and small state machines, no ROS.

Sign conventions (those of the original ``controller.py`` and the thesis):

* bearing ``theta`` is positive when the target is clockwise of (to the right of) the heading;
* curvature ``kappa`` is positive for a clockwise (right) turn, which makes the left wheel faster;
* normalised motor commands run from -1 (full reverse) through 0 (neutral) to +1.

Every law is one function or one small class, so the controller node, the fast simulator and
the tests all call the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Below this set-point speed the wheel controller stops the motor instead of regulating
# (the original's 0.05 m/s): an ESC cannot hold a crawl, and the PI would wind up against it.
STOP_SPEED_MPS = 0.05

# A deadband-compensated command only makes sense for a command that asks for motion.
DEADBAND_MIN_COMMAND = 0.05


@dataclass(frozen=True)
class HeadwayGains:
    """Constant-time-headway gains (thesis eq. 4.1; params ``kp kd h nom_dist``)."""

    kp: float  # 1/s^2: acceleration per metre of spacing error
    kd: float  # 1/s: acceleration per m/s of range rate
    time_headway_s: float  # h
    nominal_distance_m: float  # d0


def constant_time_headway_accel(
    range_m: float, range_rate_mps: float, speed_mps: float, gains: HeadwayGains
) -> float:
    """Commanded acceleration, m/s^2: ``kp*(rho - d0 - h*v) + kd*rho_dot``.

    ``range_m`` is the distance to the car ahead (or to the leader's goal point), ``speed_mps``
    this car's speed. A positive spacing error (too far) accelerates.
    """
    spacing_error = range_m - gains.nominal_distance_m - gains.time_headway_s * speed_mps
    return gains.kp * spacing_error + gains.kd * range_rate_mps


def integrate_speed(
    speed_command_mps: float, accel_mps2: float, dt_s: float, speed_limit_mps: float
) -> float:
    """One high-level step of the speed integrator, clamped to ``|v| <= speed_limit_mps``.

    The vehicle's low level takes speeds, so the headway law's acceleration is integrated at the
    high-level period (thesis §6.2). Reverse is allowed, as in the original.
    """
    v = speed_command_mps + accel_mps2 * dt_s
    v = v if v < speed_limit_mps else speed_limit_mps  # min(limit, v), see clamp_pwm
    return v if v > -speed_limit_mps else -speed_limit_mps


def pure_pursuit_curvature(
    theta_rad: float,
    range_m: float,
    damping_s: float = 0.0,
    theta_rate_radps: float = 0.0,
    min_range_m: float = 0.1,
) -> float:
    """Pure-pursuit curvature, 1/m: ``2*sin(theta)/rho - damping*theta_dot`` (thesis eq. 4.2).

    The damping term on the bearing rate is the one the team added to stop the follower's
    oscillation at 4 m/s (thesis §6.4.2); 0 by default, which is the plain law. The range is
    floored at ``min_range_m``: a range near zero would command an arbitrarily tight turn.
    """
    rho = min_range_m if min_range_m > range_m else range_m  # max(range_m, min_range_m)
    return 2.0 * math.sin(theta_rad) / rho - damping_s * theta_rate_radps


def steering_split(
    speed_mps: float, curvature_per_m: float, track_width_m: float, wheelbase_coefficient: float
) -> tuple[float, float]:
    """Wheel speed set-points ``(v_L, v_R) = v*(1 +/- kappa*L_eff/2)`` (thesis eqs. 6.3/6.4).

    ``L_eff = wheelbase_coefficient * track_width_m``. The thesis found on the track that the
    drag of the second wheel per side is matched by doubling the width (coefficient 2, eq. 6.4);
    the original code used the plain width (coefficient 1).
    """
    half = curvature_per_m * wheelbase_coefficient * track_width_m / 2.0
    return speed_mps * (1.0 + half), speed_mps * (1.0 - half)


def velocity_profile(
    t_s: float, command_velocity_mps: float, amplitude_mps: float, period_s: float
) -> float:
    """Velocity-mode speed ``v0 + A*cos(2*pi*t/T)``; ``T = 0`` means the constant ``v0``.

    (The original divided by zero there, caught it, and drove at ``v0 + A``.) ``t_s`` is the
    time since velocity mode began, so the profile starts at its crest, not at a random phase.
    """
    if period_s <= 0.0:
        return command_velocity_mps
    return command_velocity_mps + amplitude_mps * math.cos(2.0 * math.pi * t_s / period_s)


def deadband_compensate(command: float, deadband: float, pwm_sat: float) -> float:
    """The PWM actually written: the ESC's deadband added to a non-trivial command, clamped.

    Mirrors the original ``setpwm``: commands below 0.05 stay as they are (essentially neutral),
    larger ones get ``sign*deadband`` added, and the result is clamped to ``+/-pwm_sat``.
    """
    if not math.isfinite(command):
        return 0.0
    if abs(command) > DEADBAND_MIN_COMMAND:
        command += math.copysign(deadband, command)
    return clamp_pwm(command, pwm_sat)


def clamp_pwm(command: float, pwm_sat: float) -> float:
    """``command`` limited to ``+/-pwm_sat``; a non-finite command is neutral."""
    if not math.isfinite(command):
        return 0.0
    # max(-pwm_sat, min(pwm_sat, command)) written out, the same value: the builtins cost as
    # much as the rest of the tick's arithmetic (fast mode calls this for every car and tick).
    command = command if command < pwm_sat else pwm_sat
    return command if command > -pwm_sat else -pwm_sat


def velocity_to_pwm_gain(a: float, b: float, max_voltage: float = 36.0) -> float:
    """``k = -a/(max_voltage*b)``: the PWM that holds 1 m/s in the motor model, per m/s.

    The motor model is ``dv/dt = a*v + b*max_voltage*pwm``; its steady state is
    ``v = -b*max_voltage*pwm/a``, so ``pwm = k*v``.
    """
    return -a / (max_voltage * b)


@dataclass(frozen=True)
class WheelPidGains:
    """Per-wheel incremental PID gains (params ``ll_kp ll_ki ll_kd``), in m/s units."""

    kp: float
    ki: float  # 1/s
    kd: float  # s
    velocity_to_pwm: float  # k, PWM per m/s
    pwm_sat: float  # |pwm| limit


@dataclass
class WheelPid:
    """Incremental ("velocity form") PID of one wheel (thesis eqs. 4.4 and 6.2).

    ``u += kp*(e - e1) + ki*dt*e + (kd/dt)*(e - 2*e1 + e2)``; the accumulated ``u`` is a speed
    in m/s, turned into PWM by ``k``. Anti-windup: ``u`` never exceeds what ``pwm_sat`` allows.
    """

    gains: WheelPidGains
    dt_s: float
    u_mps: float = 0.0
    e1: float = 0.0
    e2: float = 0.0

    def reset(self) -> None:
        self.u_mps = self.e1 = self.e2 = 0.0

    def step(self, speed_setpoint_mps: float, speed_measured_mps: float) -> float:
        """One 50 Hz step; returns the normalised PWM command before deadband compensation."""
        g = self.gains
        e = speed_setpoint_mps - speed_measured_mps
        if not math.isfinite(e):
            # A NaN would poison the accumulator for good; hold still instead.
            return 0.0
        pwm = 0.0
        if abs(speed_setpoint_mps) > STOP_SPEED_MPS:
            self.u_mps += (
                g.kp * (e - self.e1)
                + g.ki * self.dt_s * e
                + (g.kd / self.dt_s) * (e - 2.0 * self.e1 + self.e2)
            )
            limit = g.pwm_sat / abs(g.velocity_to_pwm) if g.velocity_to_pwm else 0.0
            u = self.u_mps
            u = u if u < limit else limit  # max(-limit, min(limit, u)), see clamp_pwm
            self.u_mps = u if u > -limit else -limit
            pwm = g.velocity_to_pwm * self.u_mps
        self.e2, self.e1 = self.e1, e
        return pwm


@dataclass
class SpeedIntegrator:
    """The high level's commanded speed, integrated from the headway acceleration."""

    speed_limit_mps: float
    speed_mps: float = 0.0

    def reset(self) -> None:
        self.speed_mps = 0.0

    def step(self, accel_mps2: float, dt_s: float) -> float:
        if math.isfinite(accel_mps2):
            self.speed_mps = integrate_speed(self.speed_mps, accel_mps2, dt_s, self.speed_limit_mps)
        return self.speed_mps


@dataclass(frozen=True)
class Mode:
    """The car's operating mode, from ``CarCommand`` (field names as in the message)."""

    hl_active: bool = False
    hl_atk_mode: bool = False
    ll_active: bool = False
    vel_mode: bool = False
    command_velocity: float = 0.0
    d_amplitude: float = 0.0
    d_period: float = 0.0
    curv_auto: bool = False
    curv: float = 0.0
    pwm_mode: bool = False
    pwm_l: float = 0.0
    pwm_r: float = 0.0


@dataclass
class TickOutput:
    """What one controller tick produced (the ``ControllerCommand`` fields and the PWM)."""

    accel: float = 0.0
    vel: float = 0.0
    curvature: float = 0.0
    vel_l: float = 0.0
    vel_r: float = 0.0
    pwm_l: float = 0.0  # before deadband compensation
    pwm_r: float = 0.0
    pwm_out_l: float = 0.0  # what is written: compensated, clamped, neutral when not allowed
    pwm_out_r: float = 0.0
    high_level_ran: bool = False
