"""Vehicle dynamics of the 1/10-scale cars (thesis Appendix C), for N cars on a GPS track.

Per car the state is ``(lat_deg, lon_deg, heading_rad, v_left_mps, v_right_mps)``:

* each wheel is the first-order motor of the characterisation, ``dv/dt = a*v + b*V*u`` with
  ``u`` the ESC's output after its deadband (``sats_car_ros.motor``);
* the heading (clockwise from north) turns at ``(v_L - v_R)/L_eff``;
* latitude and longitude move at ``v*cos(psi)/m_lat`` and ``v*sin(psi)/m_lon`` (metres per
  degree at the track, the original's 111069/83162).

Integration is fixed-step RK4 as the thesis' ``ode4``, with the PWM held over the step (the
ESC sees a constant pulse between controller ticks). The thesis' Matlab model had one bug,
``dvR`` using ``vL``; this one does not. Plain floats, not numpy, one car at a time: measured
here, one RK4 step of numpy arrays costs about 100 µs whatever the number of cars (a hundred
small-array operations at about 1 µs each), against about 4 µs per car in floats, so numpy
across the cars pays only beyond some 25 cars.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sats_car_ros.motor import MotorParams
from sats_car_ros.path import metres_per_degree

# The cars turn as if their track were twice as wide: the second wheel on each side drags
# (thesis §6.2.2, eq. 6.4). The controller's wheelbase_coefficient of 2 matches this.
TRACK_WIDTH_M = 0.31
EFFECTIVE_TRACK_M = 2.0 * TRACK_WIDTH_M
CAR_LENGTH_M = 0.55  # bumper to bumper, a 1/10-scale touring car body


@dataclass(frozen=True)
class CarParams:
    left: MotorParams
    right: MotorParams
    effective_track_m: float = EFFECTIVE_TRACK_M
    length_m: float = CAR_LENGTH_M

    @classmethod
    def default(cls) -> CarParams:
        """The original's bb1 motor characterisation (bb1_motor.yaml)."""
        return cls(
            left=MotorParams(a=-2.74081632653, b=0.801873682274, deadband=0.1475),
            right=MotorParams(a=-2.74081632653, b=0.807646304422, deadband=0.1475),
        )


@dataclass
class CarState:
    lat_deg: float
    lon_deg: float
    heading_rad: float
    v_left_mps: float = 0.0
    v_right_mps: float = 0.0

    @property
    def speed_mps(self) -> float:
        return 0.5 * (self.v_left_mps + self.v_right_mps)


def _drive(pwm: float, deadband: float) -> float:
    # max(-1, min(1, pwm)) and max(|p| - deadband, 0) written out (the same values): the
    # builtins cost more than the arithmetic, twice per car and tick.
    p = pwm if pwm < 1.0 else 1.0
    p = p if p > -1.0 else -1.0
    drive = abs(p) - deadband
    return math.copysign(0.0 if drive < 0.0 else drive, p)


class Dynamics:
    """Integrates every car one step at a time."""

    def __init__(self, ref_lat_deg: float) -> None:
        self.m_lat, self.m_lon = metres_per_degree(ref_lat_deg)
        self._params: CarParams | None = None
        self._coefficients = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _coefficients_of(self, params: CarParams) -> tuple[float, ...]:
        """(b·V left, deadband left, a left, the same right, 1/L): of the last car's parameters,
        kept while the next car has the same ones (every car of a run does)."""
        if params is not self._params:
            ml, mr = params.left, params.right
            self._coefficients = (
                ml.b * ml.max_voltage, ml.deadband, ml.a,
                mr.b * mr.max_voltage, mr.deadband, mr.a,
                1.0 / params.effective_track_m,
            )  # fmt: skip
            self._params = params
        return self._coefficients

    def step(
        self, state: CarState, params: CarParams, pwm_left: float, pwm_right: float, dt_s: float
    ) -> None:
        """Advance ``state`` in place by ``dt_s`` with the PWM commands held (RK4)."""
        gain_l, deadband_l, al, gain_r, deadband_r, ar, inv_l = self._coefficients_of(params)
        fl = gain_l * _drive(pwm_left, deadband_l)
        fr = gain_r * _drive(pwm_right, deadband_r)
        inv_mlat, inv_mlon = 1.0 / self.m_lat, 1.0 / self.m_lon
        cos, sin = math.cos, math.sin
        # The four stages of f(ψ, vL, vR) = (v·cos ψ/m_lat, v·sin ψ/m_lon, (vL − vR)/L, aL·vL + fL,
        # aR·vR + fR), v = (vL + vR)/2, written out: fast mode steps every car at every tick
        # and the function calls and tuples were half the cost.
        psi, vl, vr = state.heading_rad, state.v_left_mps, state.v_right_mps
        h = dt_s
        hh = 0.5 * h
        v = 0.5 * (vl + vr)
        n1, e1, p1, l1, r1 = (
            v * cos(psi) * inv_mlat, v * sin(psi) * inv_mlon, (vl - vr) * inv_l,
            al * vl + fl, ar * vr + fr,
        )  # fmt: skip
        psi2, vl2, vr2 = psi + hh * p1, vl + hh * l1, vr + hh * r1
        v = 0.5 * (vl2 + vr2)
        n2, e2, p2, l2, r2 = (
            v * cos(psi2) * inv_mlat, v * sin(psi2) * inv_mlon, (vl2 - vr2) * inv_l,
            al * vl2 + fl, ar * vr2 + fr,
        )  # fmt: skip
        psi3, vl3, vr3 = psi + hh * p2, vl + hh * l2, vr + hh * r2
        v = 0.5 * (vl3 + vr3)
        n3, e3, p3, l3, r3 = (
            v * cos(psi3) * inv_mlat, v * sin(psi3) * inv_mlon, (vl3 - vr3) * inv_l,
            al * vl3 + fl, ar * vr3 + fr,
        )  # fmt: skip
        psi4, vl4, vr4 = psi + h * p3, vl + h * l3, vr + h * r3
        v = 0.5 * (vl4 + vr4)
        n4, e4, p4, l4, r4 = (
            v * cos(psi4) * inv_mlat, v * sin(psi4) * inv_mlon, (vl4 - vr4) * inv_l,
            al * vl4 + fl, ar * vr4 + fr,
        )  # fmt: skip
        w = h / 6.0
        state.lat_deg += w * (n1 + 2 * n2 + 2 * n3 + n4)
        state.lon_deg += w * (e1 + 2 * e2 + 2 * e3 + e4)
        state.heading_rad = (psi + w * (p1 + 2 * p2 + 2 * p3 + p4)) % (2.0 * math.pi)
        state.v_left_mps = vl + w * (l1 + 2 * l2 + 2 * l3 + l4)
        state.v_right_mps = vr + w * (r1 + 2 * r2 + 2 * r3 + r4)

    def relative(self, me: CarState, other: CarState) -> tuple[float, float]:
        """``other``'s position in ``me``'s frame: (ahead m, right m)."""
        dn = (other.lat_deg - me.lat_deg) * self.m_lat
        de = (other.lon_deg - me.lon_deg) * self.m_lon
        c, s = math.cos(me.heading_rad), math.sin(me.heading_rad)
        return dn * c + de * s, -dn * s + de * c
