"""``sats-migrate`` on the original's own files: every key accounted for, the converted values
do what the original did, and everything it does not understand is refused (exit 2, one line
naming the file and the key, nothing written)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
import yaml

from sats_car_ros.migrate import (
    MOTOR_KEYS,
    ORIGINAL_PATH_SPACING_M,
    PARAMS_KEYS,
    PARAMS_UNREAD,
    MigrationError,
    Options,
    lookahead_m,
    migrate,
    path_spacing_m,
)
from sats_car_ros.param_files import load_node_params
from sats_car_ros.params import SPEC_BY_NAME, ControllerConfig

ORIGINAL = Path(__file__).resolve().parents[2] / "launch_scripts" / "config" / "original"
CARS = [ORIGINAL / f"bb{n}_motor.yaml" for n in range(1, 11)]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["sats-migrate", *args], capture_output=True, text=True, timeout=60)


def test_the_originals_here_are_the_originals() -> None:
    shared = Path("/work/shared/data/original-yaml")
    if not shared.is_dir():
        pytest.skip("the project's data folder is not on this machine")
    for f in shared.iterdir():
        assert (ORIGINAL / f.name).read_bytes() == f.read_bytes(), f.name


def test_every_key_of_every_file_is_in_the_table(tmp_path: Path) -> None:
    proc = run(str(ORIGINAL / "params.yaml"), *map(str, CARS), "--out", str(tmp_path), "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    params = yaml.safe_load((ORIGINAL / "params.yaml").read_text())
    shared = {r["key"] for r in report["rows"] if r["source"] == "params.yaml"}
    # every key of the file, every key the original's code read (set or defaulted)
    assert set(params) <= shared and set(PARAMS_KEYS) <= shared
    actions = {r["key"]: r["action"] for r in report["rows"] if r["source"] == "params.yaml"}
    assert actions["lookahead"] == "converted"
    assert {actions[k] for k in ("ll_kp", "ll_ki", "ll_kd")} == {"defaulted"}
    assert {actions[k] for k in (*PARAMS_UNREAD, "sensor_rate")} == {"dropped"}
    for car_file in CARS:
        car = car_file.name.split("_")[0]
        rows = report["cars"][car]["rows"]
        keys = {r["key"] for r in rows}
        assert (
            set(yaml.safe_load(car_file.read_text()))
            <= keys
            <= set(MOTOR_KEYS)
            | {
                "pixy_dist_a",
                "pixy_dist_b",
                "pixy_dist_c",
            }
        )
        assert set(MOTOR_KEYS) <= keys
    bb2 = {r["key"]: r for r in report["cars"]["bb2"]["rows"]}
    assert (
        bb2["pixy_dist_a"]["action"] == "dropped"
        and "commented out" in bb2["pixy_dist_a"]["original"]
    )
    table = (tmp_path / "MIGRATION.md").read_text()
    for word in ("carried", "converted", "moved", "defaulted", "dropped", "fixed", "0.40276"):
        assert word in table


def test_converted_files_hold_what_the_original_ran(tmp_path: Path) -> None:
    m = migrate(ORIGINAL / "params.yaml", CARS)
    by_car = {c.car: c.nodes for c in m.cars}
    c1, c9, c3 = by_car["bb1"], by_car["bb9"], by_car["bb3"]
    # params.yaml comments the wheel gains out: the code defaults ran.
    assert (c1["controller"]["ll_kp"], c1["controller"]["ll_ki"], c1["controller"]["ll_kd"]) == (
        0.03,
        0.01,
        0.0025,
    )
    assert c1["controller"]["ekf_variant"] == "original"
    assert c1["controller"]["wheelbase_coefficient"] == 1.0
    assert c1["camera"]["pixy_ofs"] == -2.5788 and c1["camera"]["pixy_gain"] == 0.6178
    assert c1["sensor_hub"]["performance_car"] == 0.8602 and c1["sensor_hub"]["gps_mode"] == "off"
    assert "path_file" not in c1["controller"]
    # bb9: GPS and a Pixy calibration; bb3: nothing but the motor, so the code defaults.
    assert c9["controller"]["gps_mode"] is True and c9["sensor_hub"]["gps_mode"] == "on"
    assert c9["controller"]["path_file"] == "/home/sats/code/path_norm/path.csv"
    assert c9["camera"]["pixy_gain"] == 0.6178
    assert c3["sensor_hub"]["performance_car"] == 1.0 and c3["camera"]["pixy_gain"] == 0.55
    assert c3["controller"]["gps_mode"] is False
    # Every controller section builds a configuration the core accepts.
    for nodes in by_car.values():
        ControllerConfig.from_values(nodes["controller"])


def test_lookahead_lands_on_the_originals_goal_point() -> None:
    """On the recorded path, the converted lookahead picks the original's index + 20 (and
    params0's -19) at every point but those whose window spans the loop's closing gap."""
    from sats_car_ros.track import load_track

    path = load_track("recorded")
    n = path.lat.size
    for points in (20, -19, -6):
        metres = lookahead_m(points, ORIGINAL_PATH_SPACING_M)
        wrong = [i for i in range(n) if path.index_ahead(i, metres) != (i + points) % n]
        # windows that reach the loop's start: the closing 0.086 m gap counts as a point there
        spans_gap = [i for i in wrong if not 1 <= i + points <= n - 1]
        assert wrong == spans_gap, (points, wrong[:5])
        assert len(wrong) <= abs(points) + 1
    assert lookahead_m(20, ORIGINAL_PATH_SPACING_M) == 7.854


def test_spacing_is_the_recorded_paths() -> None:
    from sats_car_ros.track import recorded_track_file

    assert path_spacing_m(recorded_track_file()) == pytest.approx(ORIGINAL_PATH_SPACING_M, abs=5e-6)


def test_params0_carries_its_wheel_gains_and_converts_its_negative_lookahead(
    tmp_path: Path,
) -> None:
    m = migrate(ORIGINAL / "params0.yaml", [CARS[1]])
    ctrl = m.cars[0].nodes["controller"]
    assert (ctrl["ll_kp"], ctrl["ll_ki"], ctrl["ll_kd"], ctrl["pwm_sat"]) == (
        1.35,
        6.25,
        0.0008,
        0.5,
    )
    assert ctrl["lookahead"] == round(-19.5 * ORIGINAL_PATH_SPACING_M, 3)
    assert ctrl["Plim_th"] == 2000.0 and ctrl["R22"] == 1.0


def test_written_files_load_in_the_nodes_that_read_them(tmp_path: Path) -> None:
    from sats_pixy.config import PARAMETERS, load_config
    from sats_sensor_hub.config import HubConfig

    assert run(str(ORIGINAL / "params.yaml"), str(CARS[8]), "--out", str(tmp_path)).returncode == 0
    f = str(tmp_path / "bb9.yaml")
    controller = load_node_params([f], "/bb9/controller", SPEC_BY_NAME)
    assert ControllerConfig.from_values(controller).gps_mode
    hub = load_node_params([f], "/bb9/sensor_hub", HubConfig.__dataclass_fields__)
    assert HubConfig.from_mapping(hub).wheel_scale == pytest.approx(-0.8602)
    camera = load_node_params([f], "/bb9/camera", {p.name for p in PARAMETERS})
    defaults = {p.name: p.default for p in PARAMETERS}
    assert load_config({**defaults, **camera}).pixy_gain == 0.6178


def test_per_node_layout(tmp_path: Path) -> None:
    proc = run(str(ORIGINAL / "params.yaml"), str(CARS[0]), "--out", str(tmp_path), "--per-node")
    assert proc.returncode == 0, proc.stderr
    files = sorted(p.name for p in (tmp_path / "bb1").iterdir())
    assert files == ["camera.yaml", "controller.yaml", "sensor_hub.yaml"]
    assert list(yaml.safe_load((tmp_path / "bb1" / "camera.yaml").read_text())) == ["/bb1/camera"]


@pytest.mark.parametrize(
    ("params", "car", "name", "needle"),
    [
        ("kp: 1.0\nkpp: 2.0\n", "aL: -2.7\n", "bb1_motor.yaml", "params.yaml: unknown key 'kpp'"),
        ("kp: fast\n", "aL: -2.7\n", "bb1_motor.yaml", "params.yaml: kp: expected a number"),
        ("pwm_sat: 1.5\n", "aL: -2.7\n", "bb1_motor.yaml", "params.yaml: pwm_sat:"),
        ("kp: 1.0\nkp: 2.0\n", "aL: -2.7\n", "bb1_motor.yaml", "duplicate key 'kp'"),
        ("lookahead: 20.5\n", "aL: -2.7\n", "bb1_motor.yaml", "lookahead: 20.5 is no whole"),
        ("kp: 1.0\n", "alphaL: 3.0\n", "bb1_motor.yaml", "bb1_motor.yaml: unknown key 'alphaL'"),
        ("kp: 1.0\n", "gps_mode: maybe\n", "bb1_motor.yaml", "gps_mode: expected True or False"),
        ("kp: 1.0\n", "pixy_gain: 0.0\n", "bb1_motor.yaml", "pixy_gain: 0.0 is outside"),
        ("kp: 1.0\n", "aL: -2.7\n", "car1.yaml", "car1.yaml: not a car file"),
        ("kp: {a: 1}\n", "aL: -2.7\n", "bb1_motor.yaml", "kp: expected one value"),
        ("kp: [1\n", "aL: -2.7\n", "bb1_motor.yaml", "not valid YAML"),
    ],
)
def test_what_it_does_not_understand_is_refused(
    tmp_path: Path, params: str, car: str, name: str, needle: str
) -> None:
    (tmp_path / "params.yaml").write_text(params)
    (tmp_path / name).write_text(car)
    out = tmp_path / "out"
    proc = run(str(tmp_path / "params.yaml"), str(tmp_path / name), "--out", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sats-migrate: error: "), proc.stderr
    assert needle in lines[0], lines[0]
    assert not out.exists()  # nothing written


def test_api_refuses_a_car_given_twice() -> None:
    with pytest.raises(MigrationError, match="bb1: given twice"):
        migrate(ORIGINAL / "params.yaml", [CARS[0], CARS[0]], Options())


def test_missing_file_is_a_one_line_refusal(tmp_path: Path) -> None:
    proc = run(str(tmp_path / "none.yaml"), str(CARS[0]), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "cannot read" in proc.stderr
