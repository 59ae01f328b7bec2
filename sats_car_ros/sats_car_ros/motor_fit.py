"""Motor characterisation's fit (thesis §6.2; the job of the original ``char_low_level.py``).

The car is driven in PWM mode through a staircase of PWM steps (0.5, 0.3, 0.4 for 4 s each by
default) while the wheel speeds are recorded. Per wheel:

- **steady states**: the mean speed over the last ``settle_window_s`` of each step, less what
  the fitted response says is left of the transient there (nothing once settled);
- **gain and deadband**: beyond the deadband the steady state is linear in the PWM,
  ``v_ss = K·(pwm − deadband)``, so a straight line through the steady states gives the slope ``K``
  (m/s per unit PWM) and the deadband (where the line crosses zero speed);
- **time constant**: one ``scipy.optimize.curve_fit`` of a first-order step response to every
  step at once (a shared time constant τ and dead time, a start and final speed per step);
- then ``a = −1/τ`` and ``b = K/(τ·V)`` (V = 36 V), the model of ``sats_car_ros.motor``:
  ``dv/dt = a·v + b·V·sign(pwm)·max(|pwm| − deadband, 0)``.

Pure: the programme, recordings (simulated, or from a car: ``sample_times``, ``esc_pwm``) and
the fit. ``car_yaml`` writes the result into a car YAML, ``characterize_car`` runs the
programme on a car over ROS 2 and ``characterize`` is the ``sats-characterize`` CLI.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sats_car_ros.motor import MAX_VOLTAGE, MotorParams, simulate_wheel

FloatArray = npt.NDArray[np.float64]

PROG = "sats-characterize"
DEFAULT_STEPS = (0.5, 0.3, 0.4)
"""The original's test points F (normalised PWM, both wheels)."""
DEFAULT_STEP_DURATION_S = 4.0
DEFAULT_SETTLE_WINDOW_S = 1.0
DEFAULT_MIN_SPEED = 0.05
"""m/s: a steady state below this counts as "did not move" (the step is inside the deadband)."""
YAML_KEYS = ("aL", "aR", "bL", "bR", "deadbandL", "deadbandR")

# The original cars' motor_gains (bbX_motor.yaml, facts §6): the --sim defaults.
ORIGINAL_LEFT = MotorParams(a=-2.74081632653, b=0.801873682274, deadband=0.1475)
ORIGINAL_RIGHT = MotorParams(a=-2.74081632653, b=0.807646304422, deadband=0.1475)

_EPS_S = 1e-9  # keeps a sample taken exactly at a step time on the new step


class CharacterisationError(ValueError):
    """The programme, the data or the fit is unusable; the message is one line with the reason."""


# -- the programme ---------------------------------------------------------------------------


@dataclass(frozen=True)
class StepProgramme:
    """PWM steps applied to both wheels: neutral lead-in, the steps back to back, neutral tail."""

    steps: tuple[float, ...] = DEFAULT_STEPS
    """Normalised PWM of each step, 0 < |pwm| ≤ 1; at least two distinct |pwm|."""
    step_duration_s: float = DEFAULT_STEP_DURATION_S
    lead_in_s: float = 0.5
    """Neutral before the first step, s (the record starts at rest)."""
    tail_s: float = 1.0
    """Neutral after the last step, s (the car coasts to a stop)."""

    def __post_init__(self) -> None:
        if len(self.steps) < 2:
            raise CharacterisationError("the programme needs at least two PWM steps")
        for p in self.steps:
            if not math.isfinite(p) or not 0.0 < abs(p) <= 1.0:
                raise CharacterisationError(f"PWM step {p} is outside 0 < |pwm| <= 1")
        if len({abs(p) for p in self.steps}) < 2:
            raise CharacterisationError("the PWM steps need at least two different magnitudes")
        for name in ("step_duration_s", "lead_in_s", "tail_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0 or (name == "step_duration_s" and not value):
                kind = "positive" if name == "step_duration_s" else "non-negative"
                raise CharacterisationError(f"{name} must be a {kind} number of seconds")

    @property
    def total_duration_s(self) -> float:
        return self.lead_in_s + len(self.steps) * self.step_duration_s + self.tail_s

    def change_times(self) -> tuple[float, ...]:
        """When the command changes, s from the programme start: each step, then the stop."""
        return tuple(self.lead_in_s + i * self.step_duration_s for i in range(len(self.steps) + 1))

    def schedule(self) -> list[tuple[float, float]]:
        """``(time s, pwm)`` pairs: the command from each time on."""
        times = (0.0, *self.change_times())
        values = (0.0, *self.steps, 0.0)
        return list(zip(times, values, strict=True))

    def pwm_at(self, t: npt.ArrayLike) -> FloatArray:
        """The commanded PWM at times ``t`` (s from the programme start)."""
        tt = np.asarray(t, dtype=np.float64)
        index = np.floor((tt - self.lead_in_s) / self.step_duration_s + _EPS_S).astype(np.int64)
        steps = np.asarray(self.steps, dtype=np.float64)
        inside = (index >= 0) & (index < steps.size)
        return np.where(inside, steps[np.clip(index, 0, steps.size - 1)], 0.0)


# -- recordings -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Recording:
    """A characterisation run: per sample, the time, the commanded PWM and both wheel speeds."""

    t: FloatArray
    """Sample times, s from the programme start, increasing."""
    pwm_l: FloatArray
    pwm_r: FloatArray
    """Commanded normalised PWM in effect at each sample."""
    v_l: FloatArray
    v_r: FloatArray
    """Measured wheel speeds, m/s."""
    change_times: tuple[float, ...] | None = None
    """Exact command change times (s, same clock) when known; else taken between samples."""

    def __post_init__(self) -> None:
        n = self.t.shape
        if len(n) != 1 or n[0] < 10:
            raise CharacterisationError(f"the recording has {self.t.size} samples; it needs >= 10")
        for name in ("pwm_l", "pwm_r", "v_l", "v_r"):
            if getattr(self, name).shape != n:
                raise CharacterisationError(f"recording column {name} is not as long as t")
        if not np.all(np.isfinite(self.t)) or not np.all(np.diff(self.t) > 0.0):
            raise CharacterisationError("recording times must be finite and strictly increasing")

    def save_csv(self, path: str | os.PathLike[str]) -> None:
        header = "t_s,pwm_l,pwm_r,v_l_m_per_s,v_r_m_per_s"
        if self.change_times is not None:
            header = (
                "change_times_s " + " ".join(repr(x) for x in self.change_times) + "\n" + header
            )
        data = np.column_stack([self.t, self.pwm_l, self.pwm_r, self.v_l, self.v_r])
        np.savetxt(path, data, delimiter=",", header=header, fmt="%.9g")

    @classmethod
    def load_csv(cls, path: str | os.PathLike[str]) -> Recording:
        try:
            text = Path(path).read_text()
            data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
        except (OSError, ValueError) as err:
            raise CharacterisationError(f"cannot read recording {path}: {err}") from err
        if data.shape[1] != 5:
            raise CharacterisationError(
                f"{path}: expected 5 columns (t_s,pwm_l,pwm_r,v_l,v_r), found {data.shape[1]}"
            )
        change_times = None
        for line in text.splitlines():
            if line.startswith("# change_times_s"):
                change_times = tuple(float(x) for x in line.split()[2:])
        return cls(
            t=data[:, 0],
            pwm_l=data[:, 1],
            pwm_r=data[:, 2],
            v_l=data[:, 3],
            v_r=data[:, 4],
            change_times=change_times,
        )


def simulate_programme(
    left: MotorParams,
    right: MotorParams,
    programme: StepProgramme,
    *,
    rate_hz: float = 50.0,
    noise_std: float = 0.0,
    quantum: float = 0.0,
    latency_s: float = 0.0,
    seed: int = 0,
    substeps: int = 20,
) -> Recording:
    """Run the programme on the motor model and sample the wheel speeds like the sensor hub.

    The model is integrated (RK4) at ``rate_hz·substeps``; the motors see the command
    ``latency_s`` late (controller tick, DDS); the encoders add Gaussian noise of ``noise_std``
    m/s and are rounded to multiples of ``quantum`` m/s (0: no rounding).
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise CharacterisationError("the sample rate must be positive")
    if not (math.isfinite(noise_std) and noise_std >= 0.0):
        raise CharacterisationError("the encoder noise must be >= 0 m/s")
    if not (math.isfinite(quantum) and quantum >= 0.0):
        raise CharacterisationError("the encoder quantum must be >= 0 m/s")
    if not (math.isfinite(latency_s) and latency_s >= 0.0):
        raise CharacterisationError("the latency must be >= 0 s")
    dt = 1.0 / (rate_hz * substeps)
    n_samples = int(programme.total_duration_s * rate_hz) + 1
    fine = np.arange((n_samples - 1) * substeps + 1, dtype=np.float64) * dt
    applied = programme.pwm_at(fine - latency_s)
    rng = np.random.default_rng(seed)
    t = fine[::substeps]
    speeds = []
    for params in (left, right):
        v = simulate_wheel(params, applied, fine)[::substeps]
        if noise_std:
            v = v + rng.normal(0.0, noise_std, v.size)
        if quantum:
            v = np.round(v / quantum) * quantum
        speeds.append(v)
    commanded = programme.pwm_at(t)
    return Recording(t, commanded, commanded.copy(), speeds[0], speeds[1], programme.change_times())


# -- the fit ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Segment:
    """A stretch of constant command: samples ``[start_idx, end_idx)``, times ``[start, end)``."""

    pwm: float
    start_s: float
    end_s: float
    start_idx: int
    end_idx: int


def segments(
    t: FloatArray, pwm: FloatArray, change_times: Sequence[float] | None = None
) -> list[Segment]:
    """Split a record into constant-command stretches.

    A stretch starts at the exact change time when it is known (the latest of ``change_times``
    at or before its first sample), else halfway between the two samples either side of the
    change.
    """
    edges = [0, *(np.flatnonzero(np.diff(pwm) != 0.0) + 1).tolist(), int(t.size)]
    known = np.asarray(sorted(change_times), dtype=np.float64) if change_times else None
    starts: list[float] = []
    for i in edges[:-1]:
        if i == 0:
            starts.append(float(t[0]))
            continue
        start = 0.5 * (float(t[i - 1]) + float(t[i]))
        if known is not None:
            k = int(np.searchsorted(known, t[i] + _EPS_S, side="right")) - 1
            if k >= 0 and float(t[i - 1]) < known[k] <= float(t[i]) + _EPS_S:
                start = float(known[k])
        starts.append(start)
    period = float(np.median(np.diff(t)))
    out = []
    for k, (i, j) in enumerate(itertools.pairwise(edges)):
        end = starts[k + 1] if k + 1 < len(starts) else float(t[-1]) + period
        out.append(Segment(float(pwm[i]), starts[k], end, i, j))
    return out


@dataclass(frozen=True)
class WheelFit:
    """The fitted motor model of one wheel, with what it was fitted from."""

    a: float
    """Pole, 1/s (−1/τ)."""
    b: float
    """Gain, m/s² per volt."""
    deadband: float
    """Normalised PWM."""
    time_constant_s: float
    delay_s: float
    """Dead time between the command and the start of the response, s."""
    gain_m_per_s: float
    """Steady-state slope K, m/s per unit PWM beyond the deadband (= b·V/(−a))."""
    step_pwm: tuple[float, ...]
    steady_state_speeds: tuple[float, ...]
    """Mean speed over the last settle window of each step, less the fitted first-order
    transient still left in the window (negligible once settled), m/s."""
    fit_rms_m_per_s: float
    """RMS residual of the step-response fit."""
    model_rms_m_per_s: float
    """RMS difference between the record and the fitted model run on the same commands."""

    def params(self, max_voltage: float = MAX_VOLTAGE) -> MotorParams:
        return MotorParams(self.a, self.b, self.deadband, max_voltage)


def _step_response(x: FloatArray, tau: float, delay: float, *v_pairs: float) -> FloatArray:
    """First-order response of each step k: ``v∞ + (v0 − v∞)·exp(−max(t − delay, 0)/τ)``."""
    trel, index = x[0], x[1].astype(np.int64)
    pairs = np.asarray(v_pairs, dtype=np.float64).reshape(-1, 2)
    v0, vinf = pairs[index, 0], pairs[index, 1]
    return np.asarray(
        vinf + (v0 - vinf) * np.exp(-np.maximum(trel - delay, 0.0) / tau), dtype=np.float64
    )


def fit_wheel(
    t: npt.ArrayLike,
    pwm: npt.ArrayLike,
    v: npt.ArrayLike,
    *,
    change_times: Sequence[float] | None = None,
    settle_window_s: float = DEFAULT_SETTLE_WINDOW_S,
    max_voltage: float = MAX_VOLTAGE,
    min_speed: float = DEFAULT_MIN_SPEED,
    wheel: str = "wheel",
) -> WheelFit:
    """Fit ``a, b, deadband`` of one wheel from a PWM step record (see the module docstring)."""
    tt = np.asarray(t, dtype=np.float64)
    pp = np.asarray(pwm, dtype=np.float64)
    vv = np.asarray(v, dtype=np.float64)
    if not (tt.shape == pp.shape == vv.shape) or tt.ndim != 1:
        raise CharacterisationError(f"{wheel}: t, pwm and speed must be 1-D and equally long")
    if not (np.all(np.isfinite(pp)) and np.all(np.isfinite(vv))):
        raise CharacterisationError(f"{wheel}: the record has non-finite PWM or speed values")
    if not (math.isfinite(settle_window_s) and settle_window_s > 0.0):
        raise CharacterisationError("the settle window must be a positive number of seconds")

    steps = [s for s in segments(tt, pp, change_times) if s.pwm != 0.0]
    if len(steps) < 2:
        raise CharacterisationError(f"{wheel}: the record holds fewer than two PWM steps")
    steady: list[float] = []
    for s in steps:
        if settle_window_s > 0.5 * (s.end_s - s.start_s):
            raise CharacterisationError(
                f"{wheel}: the settle window {settle_window_s} s is more than half of the "
                f"{s.end_s - s.start_s:.2f} s step at PWM {s.pwm}"
            )
        window = (tt >= s.end_s - settle_window_s) & (tt < s.end_s)
        window[: s.start_idx] = False
        window[s.end_idx :] = False
        if np.count_nonzero(window) < 3:
            raise CharacterisationError(
                f"{wheel}: fewer than 3 samples in the last {settle_window_s} s of the step at "
                f"PWM {s.pwm}"
            )
        steady.append(float(np.mean(vv[window])))

    # sign(p)·v_ss = K·(|p| − deadband) holds for the steps that moved the wheel.
    mag = np.abs([s.pwm for s in steps])
    signed = np.sign([s.pwm for s in steps]) * np.asarray(steady)
    moved = signed > min_speed
    if len(set(mag[moved].tolist())) < 2:
        raise CharacterisationError(
            f"{wheel}: fewer than two steps moved the wheel (steady speeds "
            f"{', '.join(f'{x:.3f}' for x in steady)} m/s): is the car armed and the wheel free?"
        )
    # Time constant: one joint first-order fit over the steps that moved the wheel.
    fit_steps = [(s, v_ss) for s, v_ss, m in zip(steps, steady, moved, strict=True) if m]
    trel_parts, index_parts, y_parts, p0_pairs = [], [], [], []
    for k, (s, v_ss) in enumerate(fit_steps):
        trel_parts.append(tt[s.start_idx : s.end_idx] - s.start_s)
        index_parts.append(np.full(s.end_idx - s.start_idx, k, dtype=np.float64))
        y_parts.append(vv[s.start_idx : s.end_idx])
        p0_pairs += [float(vv[s.start_idx]), v_ss]
    x = np.vstack([np.concatenate(trel_parts), np.concatenate(index_parts)])
    y = np.concatenate(y_parts)
    shortest = min(s.end_s - s.start_s for s, _ in fit_steps)
    first, v_first = fit_steps[0]
    span = v_first - float(vv[first.start_idx])
    rise = (vv[first.start_idx : first.end_idx] - vv[first.start_idx]) / span if span else None
    tau0 = 0.3
    if rise is not None and np.any(rise >= 0.632):
        tau0 = float(trel_parts[0][int(np.argmax(rise >= 0.632))])
    tau0 = min(max(tau0, 0.02), 0.25 * shortest)
    max_delay = min(0.5, 0.25 * shortest)
    lower = [1e-3, 0.0] + [-np.inf] * len(p0_pairs)
    upper = [shortest, max_delay] + [np.inf] * len(p0_pairs)
    try:
        # The station role's: a car set up with ROLE=car records (--save-csv) without scipy.
        from scipy.optimize import curve_fit  # type: ignore[import-untyped]  # noqa: PLC0415
    except ImportError as err:
        raise CharacterisationError(
            "the fit needs scipy (make setup ROLE=station): fit a --save-csv recording on the "
            "station with --from-csv"
        ) from err
    try:
        popt, _ = curve_fit(
            _step_response, x, y, p0=[tau0, 0.0, *p0_pairs], bounds=(lower, upper), maxfev=20000
        )
    except (RuntimeError, ValueError) as err:
        raise CharacterisationError(f"{wheel}: the step-response fit failed: {err}") from err
    tau, delay = float(popt[0]), float(popt[1])
    fit_rms = float(np.sqrt(np.mean((_step_response(x, *popt) - y) ** 2)))
    settled_from = shortest - settle_window_s
    if 3.0 * tau + delay > settled_from:
        raise CharacterisationError(
            f"{wheel}: the time constant {tau:.3f} s is too long for {shortest:.2f} s steps "
            f"(the settle window starts before 3 time constants): lengthen the steps"
        )

    # The steady states, less what the fitted response says is still left of each transient
    # in the window (nothing once settled; it keeps short steps from biasing the deadband).
    pairs = np.asarray(popt[2:], dtype=np.float64).reshape(-1, 2)
    for k, (s, _) in enumerate(fit_steps):
        idx = np.arange(s.start_idx, s.end_idx)
        idx = idx[tt[idx] >= s.end_s - settle_window_s]
        tail = (pairs[k, 0] - pairs[k, 1]) * np.exp(
            -np.maximum(tt[idx] - s.start_s - delay, 0.0) / tau
        )
        steady[steps.index(s)] = float(np.mean(vv[idx] - tail))
    signed = np.sign([s.pwm for s in steps]) * np.asarray(steady)

    # Gain and deadband: the line through the steady states.
    slope, intercept = np.polyfit(mag[moved], signed[moved], 1)
    gain_k, deadband = float(slope), float(-intercept / slope)
    if gain_k <= 0.0:
        raise CharacterisationError(
            f"{wheel}: the speed fell as the PWM rose (slope {gain_k:.3f} m/s per unit PWM): "
            "is the encoder sign or the motor wiring reversed?"
        )
    if deadband < 0.0:
        if deadband < -0.01:
            raise CharacterisationError(
                f"{wheel}: the fitted deadband {deadband:.4f} is negative: does the controller "
                "add its deadband compensation to PWM-mode commands?"
            )
        deadband = 0.0
    if deadband >= float(np.min(mag[moved])):
        raise CharacterisationError(
            f"{wheel}: the fitted deadband {deadband:.4f} is above a step that moved the wheel"
        )

    a = -1.0 / tau
    b = gain_k / (tau * max_voltage)
    fitted = MotorParams(a, b, deadband, max_voltage)
    # The fitted model on the same commands, delayed, from the recorded initial speed; run on a
    # grid 10x finer than the samples so that a delay shorter than a sample period is not lost.
    all_segments = segments(tt, pp, change_times)
    shifted_starts = np.asarray([s.start_s for s in all_segments]) + delay
    seg_pwm = np.asarray([s.pwm for s in all_segments])
    sub = 10
    fine = np.append((tt[:-1, None] + np.diff(tt)[:, None] * np.arange(sub) / sub).ravel(), tt[-1])
    seg_index = np.searchsorted(shifted_starts, fine + _EPS_S, side="right") - 1
    model = simulate_wheel(fitted, seg_pwm[np.clip(seg_index, 0, None)], fine, float(vv[0]))[::sub]
    model_rms = float(np.sqrt(np.mean((model - vv) ** 2)))
    return WheelFit(
        a=a,
        b=b,
        deadband=deadband,
        time_constant_s=tau,
        delay_s=delay,
        gain_m_per_s=gain_k,
        step_pwm=tuple(float(s.pwm) for s in steps),
        steady_state_speeds=tuple(steady),
        fit_rms_m_per_s=fit_rms,
        model_rms_m_per_s=model_rms,
    )


@dataclass(frozen=True)
class CharacterisationResult:
    """Both wheels' fits; ``yaml_values()`` gives the original's six keys."""

    left: WheelFit
    right: WheelFit
    max_voltage: float = MAX_VOLTAGE

    def yaml_values(self) -> dict[str, float]:
        """``aL aR bL bR deadbandL deadbandR``, rounded to 12 significant digits."""
        values = {
            "aL": self.left.a,
            "aR": self.right.a,
            "bL": self.left.b,
            "bR": self.right.b,
            "deadbandL": self.left.deadband,
            "deadbandR": self.right.deadband,
        }
        return {k: float(f"{v:.12g}") for k, v in values.items()}

    def to_dict(self) -> dict[str, Any]:
        return {
            "max_voltage": self.max_voltage,
            "left": asdict(self.left),
            "right": asdict(self.right),
            "yaml": self.yaml_values(),
        }


def fit_recording(
    rec: Recording,
    *,
    settle_window_s: float = DEFAULT_SETTLE_WINDOW_S,
    max_voltage: float = MAX_VOLTAGE,
    min_speed: float = DEFAULT_MIN_SPEED,
) -> CharacterisationResult:
    """Fit both wheels of a recording."""
    fits = [
        fit_wheel(
            rec.t,
            pwm,
            v,
            change_times=rec.change_times,
            settle_window_s=settle_window_s,
            max_voltage=max_voltage,
            min_speed=min_speed,
            wheel=wheel,
        )
        for wheel, pwm, v in (("left", rec.pwm_l, rec.v_l), ("right", rec.pwm_r, rec.v_r))
    ]
    return CharacterisationResult(fits[0], fits[1], max_voltage)


def percent_errors(
    result: CharacterisationResult, left: MotorParams, right: MotorParams
) -> dict[str, float]:
    """Relative error of each fitted YAML value against the true one, percent."""
    truth = {**left.to_yaml_dict("L"), **right.to_yaml_dict("R")}
    fitted = result.yaml_values()
    return {k: 100.0 * (fitted[k] - truth[k]) / abs(truth[k]) for k in YAML_KEYS}


# -- recordings from a car ------------------------------------------------------------------


def stamps_unusable(receive_s: FloatArray, stamp_ns: npt.NDArray[np.int64]) -> str:
    """Why the header stamps cannot time a record (see ``sample_times``); '' when they can.

    The clocks' rates are compared on the least-delayed sample of each end (the first and the
    last quarter of the record), not on the first and last samples: a receiver that was held
    up at either end (a loaded machine: a second's samples taken in one go) delays those
    samples, not its clock.
    """
    if receive_s.size < 2 or stamp_ns.shape != receive_s.shape:
        return "no stamp per sample"
    if not bool(np.all(stamp_ns > 0)):
        return "unset stamps"
    if not bool(np.all(np.diff(stamp_ns) > 0)):
        return "stamps not increasing"
    stamp_rel = (stamp_ns - stamp_ns[0]).astype(np.float64) * 1e-9  # no epoch-size rounding
    delay = receive_s - stamp_rel
    quarter = max(1, receive_s.size // 4)
    first = int(np.argmin(delay[:quarter]))
    last = receive_s.size - quarter + int(np.argmin(delay[-quarter:]))
    span_s = float(stamp_rel[last] - stamp_rel[first])
    if span_s <= 0.0:
        return "stamps not increasing"
    rate = float(receive_s[last] - receive_s[first]) / span_s
    if not abs(rate - 1.0) < 0.05:
        return f"the stamps' clock runs at {rate:.3f}x ours"
    return ""


def sample_times(receive_s: FloatArray, stamp_ns: npt.NDArray[np.int64]) -> FloatArray:
    """Sample times on the local clock: header stamps shifted onto it when they are usable.

    The stamps (integer ns, set on the car when the frame was decoded) are evenly spaced, but on
    the car's clock; the receive times are on ours but carry network jitter and the receiver's
    own delays. When every stamp is set, increasing and runs at our clock's rate (within 5%,
    judged between the least-delayed samples of the record's two ends: ``stamps_unusable``),
    the stamps are shifted by the smallest receive − stamp difference (the least-delayed
    sample); otherwise the receive times are used.
    """
    if stamps_unusable(receive_s, stamp_ns):
        return receive_s
    stamp_rel = (stamp_ns - stamp_ns[0]).astype(np.float64) * 1e-9
    return np.asarray(stamp_rel + float(np.min(receive_s - stamp_rel)), dtype=np.float64)


def esc_pwm(pwm: FloatArray, controller_deadband: float) -> FloatArray:
    """The PWM the ESC gets when the controller adds its deadband compensation to a command
    (the original ``setpwm``: ``+sign·deadband`` above 0.05); unchanged for a deadband of 0."""
    if not controller_deadband:
        return pwm
    bump = np.where(np.abs(pwm) > 0.05, np.sign(pwm) * controller_deadband, 0.0)
    return np.asarray(pwm + bump, dtype=np.float64)
