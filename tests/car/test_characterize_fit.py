"""Motor characterisation's fitting core (sats_car_ros.motor_fit, car_yaml): it recovers the motor
model's a, b and deadband from the PWM step programme, and writes them into a car YAML."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sats_car_ros.car_yaml import update_car_yaml
from sats_car_ros.motor import MotorParams
from sats_car_ros.motor_fit import (
    ORIGINAL_LEFT,
    ORIGINAL_RIGHT,
    YAML_KEYS,
    CharacterisationError,
    Recording,
    StepProgramme,
    esc_pwm,
    fit_recording,
    fit_wheel,
    percent_errors,
    sample_times,
    segments,
    simulate_programme,
    stamps_unusable,
)

# The thesis' Matlab simulator (Appendix C): a = diag(−2.7, −2.6), b = diag(0.8, 0.77),
# deadband [0.13, 0.14]: two different wheels, so a swapped left/right would show.
THESIS_LEFT = MotorParams(-2.7, 0.8, 0.13)
THESIS_RIGHT = MotorParams(-2.6, 0.77, 0.14)


def max_error(errors: dict[str, float]) -> float:
    return max(abs(v) for v in errors.values())


def test_programme_is_the_original_staircase() -> None:
    prog = StepProgramme()
    assert prog.steps == (0.5, 0.3, 0.4) and prog.step_duration_s == 4.0
    assert prog.change_times() == (0.5, 4.5, 8.5, 12.5)
    assert prog.total_duration_s == pytest.approx(13.5)
    np.testing.assert_array_equal(
        prog.pwm_at([0.0, 0.49, 0.5, 4.49, 4.5, 8.5, 12.49, 12.5, 20.0]),
        [0.0, 0.0, 0.5, 0.5, 0.3, 0.4, 0.4, 0.0, 0.0],
    )
    assert prog.schedule() == [(0.0, 0.0), (0.5, 0.5), (4.5, 0.3), (8.5, 0.4), (12.5, 0.0)]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"steps": (0.5,)}, "at least two"),
        ({"steps": (0.5, 0.5, -0.5)}, "two different magnitudes"),
        ({"steps": (0.5, 1.2)}, "outside"),
        ({"steps": (0.5, 0.0)}, "outside"),
        ({"step_duration_s": 0.0}, "positive"),
        ({"lead_in_s": -1.0}, "non-negative"),
    ],
)
def test_bad_programmes_are_refused(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(CharacterisationError, match=match):
        StepProgramme(**kwargs)  # type: ignore[arg-type]


def test_noise_free_recovery_is_near_exact() -> None:
    rec = simulate_programme(ORIGINAL_LEFT, ORIGINAL_RIGHT, StepProgramme())
    result = fit_recording(rec)
    errors = percent_errors(result, ORIGINAL_LEFT, ORIGINAL_RIGHT)
    # The only bias left is the 1 s steady-state window still catching e^(−3/τ) of the approach.
    assert max_error(errors) < 0.2, errors
    assert result.left.time_constant_s == pytest.approx(-1 / ORIGINAL_LEFT.a, rel=1e-3)
    assert result.left.delay_s == pytest.approx(0.0, abs=1e-3)
    # Steady states against the model's own: v_ss = −b·36·(pwm − db)/a.
    for pwm, v_ss in zip(result.right.step_pwm, result.right.steady_state_speeds, strict=True):
        assert v_ss == pytest.approx(ORIGINAL_RIGHT.steady_state_speed(pwm), rel=1e-3)
    assert result.left.model_rms_m_per_s < 0.01


def test_different_wheels_are_told_apart() -> None:
    rec = simulate_programme(THESIS_LEFT, THESIS_RIGHT, StepProgramme())
    result = fit_recording(rec)
    assert max_error(percent_errors(result, THESIS_LEFT, THESIS_RIGHT)) < 0.5
    assert result.yaml_values()["deadbandL"] == pytest.approx(0.13, rel=0.01)
    assert result.yaml_values()["deadbandR"] == pytest.approx(0.14, rel=0.01)


@pytest.mark.parametrize("seed", range(5))
def test_recovery_within_5_percent_with_encoder_noise(seed: int) -> None:
    # 0.05 m/s Gaussian speed noise, the real encoder's 1.9 mm/s resolution (4.69e-5 m per
    # count over 25 ms) and a 30 ms command latency (controller tick + DDS).
    rec = simulate_programme(
        THESIS_LEFT,
        THESIS_RIGHT,
        StepProgramme(),
        noise_std=0.05,
        quantum=4.6915e-5 / 0.025,
        latency_s=0.03,
        seed=seed,
    )
    result = fit_recording(rec)
    errors = percent_errors(result, THESIS_LEFT, THESIS_RIGHT)
    assert max_error(errors) < 5.0, errors
    assert result.left.delay_s == pytest.approx(0.03, abs=0.015)


def test_reverse_steps_and_a_step_inside_the_deadband() -> None:
    # A step below the deadband does not move the wheel: it is left out of the line fit.
    prog = StepProgramme(steps=(-0.1, -0.5, -0.3, -0.4))
    rec = simulate_programme(THESIS_LEFT, THESIS_RIGHT, prog, noise_std=0.02, seed=1)
    result = fit_recording(rec)
    assert max_error(percent_errors(result, THESIS_LEFT, THESIS_RIGHT)) < 5.0
    assert result.left.steady_state_speeds[0] == pytest.approx(0.0, abs=0.02)
    assert result.left.steady_state_speeds[1] < -3.0


def test_controller_deadband_compensation_is_accounted_for() -> None:
    # A controller that adds its deadband to PWM-mode commands sends 0.5 + 0.13 to the ESC. The
    # fit must use what the ESC got, or it finds a deadband of about 0.
    prog = StepProgramme()
    rec = simulate_programme(THESIS_LEFT, THESIS_RIGHT, prog)
    t = rec.t
    sent = prog.pwm_at(t)
    shifted = esc_pwm(sent, 0.13)
    np.testing.assert_allclose(shifted[sent == 0.5], 0.63)
    assert np.all(shifted[sent == 0.0] == 0.0)
    v = simulate_programme(THESIS_LEFT, THESIS_RIGHT, StepProgramme(steps=(0.63, 0.43, 0.53))).v_l
    naive = fit_wheel(t, sent, v, change_times=rec.change_times)
    assert naive.deadband == pytest.approx(0.0, abs=0.005)
    fixed = fit_wheel(t, shifted, v, change_times=rec.change_times)
    assert fixed.deadband == pytest.approx(0.13, rel=0.01)


def test_still_wheels_say_to_check_arming() -> None:
    rec = simulate_programme(ORIGINAL_LEFT, ORIGINAL_RIGHT, StepProgramme())
    still = Recording(rec.t, rec.pwm_l, rec.pwm_r, np.zeros_like(rec.t), rec.v_r)
    with pytest.raises(CharacterisationError, match=r"left: fewer than two steps moved.*armed"):
        fit_recording(still)


def test_falling_speed_says_the_sign_is_reversed() -> None:
    rec = simulate_programme(ORIGINAL_LEFT, ORIGINAL_RIGHT, StepProgramme())
    # Steady speed falling with PWM: the encoder sign or the wiring is reversed on one step set.
    v = rec.v_l.copy()
    v = np.where(rec.pwm_l == 0.5, 1.0, np.where(rec.pwm_l == 0.3, 3.0, np.where(v > 0, 2.0, v)))
    with pytest.raises(CharacterisationError, match="reversed"):
        fit_wheel(rec.t, rec.pwm_l, v, change_times=rec.change_times)


def test_steps_too_short_for_the_time_constant() -> None:
    slow = MotorParams(-0.5, 0.2, 0.1)  # τ = 2 s, steps of 4 s with a 1 s window: unsettled
    rec = simulate_programme(slow, slow, StepProgramme())
    with pytest.raises(CharacterisationError, match="lengthen the steps"):
        fit_recording(rec)


def test_segments_use_known_change_times_or_the_midpoint() -> None:
    t = np.arange(0, 1.0, 0.1)
    pwm = np.where(t >= 0.45, 0.5, 0.0)
    mid = segments(t, pwm)
    assert [s.pwm for s in mid] == [0.0, 0.5]
    assert mid[1].start_s == pytest.approx(0.45)
    assert (mid[1].start_idx, mid[1].end_idx) == (5, 10)
    exact = segments(t, pwm, [0.43])
    assert exact[1].start_s == pytest.approx(0.43)
    assert exact[0].end_s == pytest.approx(0.43)


def test_sample_times_shift_good_stamps_and_fall_back_to_receive_times() -> None:
    stamps = 1_700_000_000_000_000_000 + np.arange(100, dtype=np.int64) * 20_000_000  # 50 Hz
    jitter = np.tile([0.004, 0.0, 0.011, 0.002], 25)
    receive = 50.0 + np.arange(100) * 0.02 + 0.003 + jitter
    got = sample_times(receive, stamps)
    np.testing.assert_allclose(np.diff(got), 0.02, rtol=1e-9)  # the car's spacing, no jitter
    assert got[0] == pytest.approx(50.003)  # on our clock: the least-delayed sample's offset
    unset = np.zeros(100, dtype=np.int64)
    np.testing.assert_array_equal(sample_times(receive, unset), receive)
    sim_time = stamps[0] + np.arange(100, dtype=np.int64) * 40_000_000  # a clock at 2x speed
    np.testing.assert_array_equal(sample_times(receive, sim_time), receive)


def held_up(receive: np.ndarray, first: int, last: int, at: float) -> np.ndarray:
    """``receive`` with samples ``first..last-1`` taken in one go at ``at`` (a receiver that
    did not run meanwhile: a loaded machine), 0.1 ms apart."""
    out = receive.copy()
    out[first:last] = at + np.arange(last - first) * 1e-4
    return out


def test_sample_times_keep_the_stamps_when_the_receiver_was_held_up_at_an_end() -> None:
    """A run on a loaded machine (2 cores, load 9): the tool got its first 26 samples in one go
    0.52 s late. Judged on the first and last samples the clocks ran 5.5 % apart, the stamps
    were dropped for the arrival times and the fit of the stand-in car's motors was off by
    4.8 % (test_characterize_ros allows 10 % and failed once; 18 % below with two more
    hold-ups). Judged on the least-delayed sample of either end, the clocks agree."""
    n = 390  # 7.8 s at 50 Hz: the ROS test's short programme
    stamps = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 20_000_000
    jitter = np.tile([0.004, 0.0, 0.011, 0.002], n // 4 + 1)[:n]
    receive = 50.0 + np.arange(n) * 0.02 + 0.003 + jitter
    start = held_up(receive, 0, 26, receive[26] - 0.005)  # the first sample 0.515 s late
    end = held_up(receive, n - 23, n, receive[-1] + 0.45)  # the last 0.45 s late
    for late in (start, end):
        assert stamps_unusable(late, stamps) == ""
        got = sample_times(late, stamps)
        np.testing.assert_allclose(np.diff(got), 0.02, rtol=1e-9)
        assert got[0] == pytest.approx(50.003)
    # A clock that really runs at another rate is still refused, wherever it is judged.
    fast = stamps[0] + np.arange(n, dtype=np.int64) * 21_200_000  # 6 % fast
    assert stamps_unusable(receive, fast) == "the stamps' clock runs at 0.943x ours"
    np.testing.assert_array_equal(sample_times(start, fast), start)
    assert stamps_unusable(receive, np.zeros(n, dtype=np.int64)) == "unset stamps"
    assert stamps_unusable(receive, stamps[::-1].copy()) == "stamps not increasing"


def test_a_run_taken_in_bunches_is_fitted_from_its_stamps() -> None:
    """The same through the fit: a short programme whose samples arrived in bunches (the
    start 0.52 s late, two more of 0.3 s) fits as well as its stamps allow: timed by arrival
    it was off by 18 %."""
    programme = StepProgramme((0.5, 0.3, 0.4), 2.0)
    rec = simulate_programme(THESIS_LEFT, THESIS_RIGHT, programme)
    stamps = (1_700_000_000_000_000_000 + np.round(rec.t * 1e9)).astype(np.int64)
    receive = 50.0 + rec.t + 0.003
    for first, last in ((0, 26), (40, 55), (140, 155)):
        receive = held_up(receive, first, last, receive[last] - 0.005)
    times = sample_times(receive, stamps) - 50.0
    timed = Recording(times, rec.pwm_l, rec.pwm_r, rec.v_l, rec.v_r, rec.change_times)
    errors = percent_errors(fit_recording(timed, settle_window_s=0.5), THESIS_LEFT, THESIS_RIGHT)
    assert max_error(errors) < 0.5, errors


def test_recording_csv_round_trip(tmp_path: Path) -> None:
    rec = simulate_programme(THESIS_LEFT, THESIS_RIGHT, StepProgramme(), noise_std=0.03, seed=2)
    rec.save_csv(tmp_path / "run.csv")
    back = Recording.load_csv(tmp_path / "run.csv")
    assert back.change_times == rec.change_times
    np.testing.assert_allclose(back.v_r, rec.v_r, rtol=1e-8)
    assert fit_recording(back).yaml_values() == pytest.approx(fit_recording(rec).yaml_values())
    (tmp_path / "bad.csv").write_text("1,2,3\n4,5,6\n")
    with pytest.raises(CharacterisationError, match="expected 5 columns"):
        Recording.load_csv(tmp_path / "bad.csv")


BB1_YAML = """\
# bb1 motor model and camera calibration
gps_mode: false
performance_car: 0.8602
aL: -2.7
aR: -2.7
bL: 0.8
bR: 0.8
deadbandL: 0.13
deadbandR: 0.13
pixy_ofs: -2.5788
pixy_gain: 0.6178
"""


def fitted_values() -> dict[str, float]:
    rec = simulate_programme(THESIS_LEFT, THESIS_RIGHT, StepProgramme())
    return fit_recording(rec).yaml_values()


def test_yaml_write_keeps_other_keys_and_the_header(tmp_path: Path) -> None:
    path = tmp_path / "bb1.yaml"
    path.write_text(BB1_YAML)
    values = fitted_values()
    update_car_yaml(path, values)
    text = path.read_text()
    assert text.startswith("# bb1 motor model and camera calibration\n")
    doc = yaml.safe_load(text)
    assert doc["gps_mode"] is False
    assert doc["performance_car"] == 0.8602
    assert (doc["pixy_ofs"], doc["pixy_gain"]) == (-2.5788, 0.6178)
    assert {k: doc[k] for k in YAML_KEYS} == values
    assert list(doc)[:2] == ["gps_mode", "performance_car"]  # order kept
    # The controller reads them back as the model.
    left = MotorParams.from_yaml_dict(doc, "L")
    assert left.a == pytest.approx(THESIS_LEFT.a, rel=0.01)
    assert left.deadband == pytest.approx(THESIS_LEFT.deadband, rel=0.01)


def test_yaml_write_into_ros2_parameter_files_and_nested_sections(tmp_path: Path) -> None:
    values = fitted_values()
    ros2 = tmp_path / "ros2.yaml"
    ros2.write_text(yaml.safe_dump({"controller": {"ros__parameters": {"kp": 1.0}}}))
    update_car_yaml(ros2, values)
    params = yaml.safe_load(ros2.read_text())["controller"]["ros__parameters"]
    assert params["kp"] == 1.0 and params["bR"] == values["bR"]
    nested = tmp_path / "nested.yaml"
    nested.write_text(
        yaml.safe_dump({"name": "bb2", "motor_gains": {"aL": -1.0, "gps_mode": True}})
    )
    update_car_yaml(nested, values)
    doc = yaml.safe_load(nested.read_text())
    assert doc["motor_gains"]["aL"] == values["aL"] and doc["motor_gains"]["gps_mode"] is True
    assert "aL" not in doc  # replaced where it was, not duplicated at the top
    fresh = tmp_path / "new.yaml"
    update_car_yaml(fresh, values)
    assert yaml.safe_load(fresh.read_text()) == values


def test_yaml_write_refuses_what_it_cannot_keep(tmp_path: Path) -> None:
    values = fitted_values()
    listy = tmp_path / "list.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(CharacterisationError, match="not a YAML mapping"):
        update_car_yaml(listy, values)
    assert listy.read_text() == "- 1\n- 2\n"
    broken = tmp_path / "broken.yaml"
    broken.write_text("a: [1, 2\n")
    with pytest.raises(CharacterisationError, match="cannot read"):
        update_car_yaml(broken, values)
    with pytest.raises(CharacterisationError, match="is missing"):
        update_car_yaml(tmp_path / "no" / "such.yaml", values)
