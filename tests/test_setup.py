"""The set-up step, env.sh and .ci/run behave as the README says."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import bootstrap
from fix_wheel_cmake import fix_prefix, rewrite

ROOT = Path(__file__).resolve().parent.parent

CONTAINER_LINE = (
    'INTERFACE_INCLUDE_DIRECTORIES "${_IMPORT_PREFIX}/include;'
    "/opt/python/cp311-cp311/include/python3.11;"
    '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"\n'
)


@pytest.mark.parametrize(
    ("machine", "system", "version", "ok"),
    [
        ("x86_64", "Linux", (3, 11), True),
        ("x86_64", "Linux", (3, 13), True),
        ("x86_64", "Linux", (3, 9), False),
        ("x86_64", "Linux", (3, 14), False),
        ("aarch64", "Linux", (3, 12), False),  # Raspberry Pi
        ("armv7l", "Linux", (3, 11), False),  # BeagleBone Black
        ("x86_64", "Darwin", (3, 11), False),
    ],
)
def test_wheels_supported(machine: str, system: str, version: tuple[int, int], ok: bool) -> None:
    assert bootstrap.wheels_supported(machine, system, version) is ok


def test_unsupported_machine_stops_with_one_sentence_naming_the_readme_section(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(bootstrap, "NATIVE_ROS", tmp_path / "no-ros")
    monkeypatch.setattr(bootstrap.platform, "machine", lambda: "armv7l")
    assert bootstrap.main([]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.endswith(".")
    section = "On a real car (native ROS 2 Jazzy)"
    assert section in err
    assert f"## {section}" in (ROOT / "README.md").read_text()


def test_native_ros_is_preferred_when_present(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    (tmp_path / "setup.bash").write_text("")
    monkeypatch.setattr(bootstrap, "NATIVE_ROS", tmp_path)
    monkeypatch.setattr(bootstrap.platform, "machine", lambda: "aarch64")
    assert bootstrap.make_plan().mode == "native"


def test_cmake_fix_rewrites_both_container_paths_and_is_idempotent(tmp_path: Path) -> None:
    target = tmp_path / "share" / "std_msgs" / "cmake" / "export_std_msgsExport.cmake"
    target.parent.mkdir(parents=True)
    target.write_text(CONTAINER_LINE)
    untouched = tmp_path / "share" / "other" / "cmake" / "otherConfig.cmake"
    untouched.parent.mkdir(parents=True)
    untouched.write_text("set(X 1)\n")

    changed = fix_prefix(tmp_path, "/venv/include/python3.11", "/venv/lib/python3.11/site-packages")
    assert changed == [target]
    text = target.read_text()
    assert "/opt/python" not in text
    assert "/venv/include/python3.11;" in text
    assert "/venv/lib/python3.11/site-packages/numpy/_core/include" in text
    assert fix_prefix(tmp_path, "/a", "/b") == []  # second run: nothing left to fix
    assert untouched.read_text() == "set(X 1)\n"


def test_cmake_fix_handles_other_interpreter_tags() -> None:
    out = rewrite("/opt/python/cp312-cp312/include/python3.12", "/I", "/S")
    assert out == "/I"


def test_the_installed_venv_has_no_container_paths_left() -> None:
    if (ROOT / ".venv" / ".sats-mode").read_text().strip() != "wheels":
        pytest.skip("native ROS 2 set-up: the wheels' defect does not apply")
    leftovers = [
        p
        for p in (ROOT / ".venv" / "share").rglob("*.cmake")
        if "/opt/python/cp3" in p.read_text(errors="replace")
    ]
    assert leftovers == []


def requirement_names(path: Path) -> list[str]:
    names = []
    for line in path.read_text().splitlines():
        if line and not line.startswith("#"):
            names.append(line.split("[")[0].strip().lower().replace("_", "-"))
    return names


def test_constraints_pin_every_requirement_exactly() -> None:
    pins = {}
    for line in (ROOT / "requirements" / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, f"not an exact pin: {line}"
            pins[name.lower().replace("_", "-")] = version
    files = bootstrap.requirement_files("test", "wheels")
    assert files
    for req in files:
        for name in requirement_names(req):
            assert name in pins, f"{req.name}: {name} has no pin in constraints.txt"


# Roles ----------------------------------------------------------------------------------------

# What the car must not download (issue #16): SUMO, Playwright, matplotlib, scipy; nor OpenCV,
# Dask, the station's libraries or the test tools.
NOT_ON_A_CAR = {
    "eclipse-sumo", "playwright", "matplotlib", "scipy", "opencv-python-headless", "dask",
    "distributed", "aiohttp", "mcap", "foxglove-sdk", "pytest", "hypothesis", "ruff", "mypy",
    "rosbags", "ros-jazzy-common-interfaces",
}  # fmt: skip
RESEARCH_AND_TESTS = {
    "eclipse-sumo", "scipy", "opencv-python-headless", "dask", "distributed", "pytest",
    "hypothesis", "ruff", "mypy", "playwright", "rosbags",
}  # fmt: skip


def role_packages(role: str, mode: str = "wheels") -> set[str]:
    return {n for f in bootstrap.requirement_files(role, mode) for n in requirement_names(f)}


def test_each_role_installs_its_files_and_the_smaller_roles() -> None:
    names = [[f.name for f in bootstrap.requirement_files(r, "wheels")] for r in bootstrap.ROLES]
    assert names[0] == ["car.txt", "car-ros.txt"]
    assert names[1] == ["car.txt", "car-ros.txt", "sim.txt", "sim-ros.txt"]
    for smaller, bigger in itertools.pairwise(names):
        assert bigger[: len(smaller)] == smaller and len(bigger) > len(smaller)
    # Native ROS 2: the system's ROS, no wheels.
    assert [f.name for f in bootstrap.requirement_files("car", "native")] == ["car.txt"]
    # Every requirement file belongs to a role: the test role installs them all.
    every = {p.name for p in (ROOT / "requirements").glob("*.txt")} - {"constraints.txt"}
    assert set(names[-1]) == every


def test_the_car_role_is_rclpy_numpy_pyserial_pyyaml_and_the_build_tools() -> None:
    car = role_packages("car")
    assert {"numpy", "pyserial", "pyyaml", "ros-jazzy-rclpy"} <= car
    assert car & NOT_ON_A_CAR == set()
    assert role_packages("car", "native") == {"numpy", "pyserial", "pyyaml"}


def test_make_run_installs_no_research_or_test_package() -> None:
    makefile = (ROOT / "Makefile").read_text()
    recipe = makefile.split("\nrun:", 1)[1].splitlines()[1]
    assert "--role sim" in recipe
    assert role_packages("sim") & RESEARCH_AND_TESTS == set()
    assert role_packages("test") >= RESEARCH_AND_TESTS


@pytest.fixture
def fake_tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of requirements/ as the set-up's, and an empty venv folder beside it."""
    shutil.copytree(ROOT / "requirements", tmp_path / "requirements")
    monkeypatch.setattr(bootstrap, "ROOT", tmp_path)
    monkeypatch.setattr(bootstrap, "REQUIREMENTS", tmp_path / "requirements")
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").write_text("")
    return venv


WHEELS = bootstrap.Plan(mode="wheels", python=sys.executable)


def stale(role: str, venv: Path) -> list[str]:
    return [f.name for f in bootstrap.stale_files(role, WHEELS, venv)]


def test_fingerprints_per_role_install_only_what_is_missing(fake_tree: Path) -> None:
    venv = fake_tree
    assert stale("car", venv) == ["car.txt", "car-ros.txt"]
    assert bootstrap.default_role(venv) == "test"  # a fresh clone: the whole workspace
    bootstrap.record_installed("car", WHEELS, venv)
    assert stale("car", venv) == []
    assert stale("sim", venv) == ["sim.txt", "sim-ros.txt"]  # make run on a car's venv
    assert bootstrap.default_role(venv) == "car"  # a bare make setup keeps a car a car
    bootstrap.record_installed("test", WHEELS, venv)
    assert all(stale(role, venv) == [] for role in bootstrap.ROLES)  # make run after make test
    bootstrap.record_installed("sim", WHEELS, venv)
    assert bootstrap.default_role(venv) == "test"  # a smaller role does not shrink it

    research = bootstrap.REQUIREMENTS / "research.txt"
    research.write_text(research.read_text() + "# a comment is a change\n")
    assert stale("test", venv) == ["research.txt"]
    assert stale("sim", venv) == []  # make run does not install the research role's change

    constraints = bootstrap.REQUIREMENTS / "constraints.txt"
    constraints.write_text(constraints.read_text() + "# re-pinned\n")
    assert stale("car", venv) == ["car.txt", "car-ros.txt"]  # new pins: everything again
    bootstrap.record_installed("car", WHEELS, venv)
    assert stale("car", venv) == []
    assert stale("test", venv) == [
        "sim.txt", "sim-ros.txt", "station.txt", "research.txt", "test.txt"
    ]  # fmt: skip


def test_a_current_role_runs_no_pip(fake_tree: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bootstrap.record_installed("sim", WHEELS, fake_tree)

    def no_commands(cmd: list[str], **_: object) -> None:
        raise AssertionError(f"ran {cmd}")

    monkeypatch.setattr(bootstrap, "run", no_commands)
    assert bootstrap.ensure_venv(WHEELS, "car", fake_tree) is False
    assert bootstrap.ensure_venv(WHEELS, "sim", fake_tree) is False
    with pytest.raises(AssertionError, match="pip"):
        bootstrap.ensure_venv(WHEELS, "station", fake_tree)


def test_the_stamp_survives_garbage(fake_tree: Path) -> None:
    (fake_tree / ".sats-deps").write_text("5f2d5ea\nrole nonsense\n\x00\n")
    assert bootstrap.default_role(fake_tree) == "test"
    assert stale("car", fake_tree) == ["car.txt", "car-ros.txt"]
    (fake_tree / ".sats-deps").write_bytes(b"role car\n\xff\xfe car.txt\n")
    assert bootstrap.default_role(fake_tree) == "test"
    assert stale("car", fake_tree) == ["car.txt", "car-ros.txt"]


def test_second_setup_run_does_nothing() -> None:
    out = subprocess.run(
        ["python3", "tools/bootstrap.py"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    assert "nothing to do" in out


def clean_env() -> dict[str, str]:
    """A login-like environment without anything the test run or a sourced env.sh added."""
    keep = ("HOME", "TMPDIR", "ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    env = {k: os.environ[k] for k in keep if k in os.environ}
    env["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    return env


def test_env_sh_gives_rclpy_and_the_messages_in_a_fresh_shell() -> None:
    code = "import rclpy, sats_car_msgs.msg as m; print(m.CarCommand().hl_active)"
    result = subprocess.run(
        ["bash", "-c", f'set -u; source env.sh && python -c "{code}" && echo "$SATS_ROOT"'],
        cwd=ROOT,
        env=clean_env(),
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["False", str(ROOT)]


def test_env_sh_says_what_to_do_before_set_up(tmp_path: Path) -> None:
    shutil.copy(ROOT / "env.sh", tmp_path / "env.sh")
    result = subprocess.run(
        ["bash", "-c", "source env.sh"],
        cwd=tmp_path,
        env=clean_env(),
        capture_output=True,
        text=True,
    )
    assert result.returncode != 0
    assert "make setup" in result.stderr


@pytest.mark.parametrize(("test_exit", "ci_ok"), [(0, True), (1, False), (5, False)])
def test_ci_run_fails_exactly_when_the_test_command_fails(
    tmp_path: Path, test_exit: int, ci_ok: bool
) -> None:
    """.ci/run propagates `make test`; 5 is pytest's "no tests collected"."""
    (tmp_path / ".ci").mkdir()
    shutil.copy(ROOT / ".ci" / "run", tmp_path / ".ci" / "run")
    (tmp_path / "Makefile").write_text(f"test:\n\t@echo ran-test; exit {test_exit}\n")
    result = subprocess.run(
        ["bash", ".ci/run"], cwd=tmp_path, env=clean_env(), capture_output=True, text=True
    )
    assert "ran-test" in result.stdout
    assert (result.returncode == 0) is ci_ok


def test_readme_test_command_is_what_ci_runs() -> None:
    readme = (ROOT / "README.md").read_text()
    assert "make test" in readme
    assert "make test" in (ROOT / ".ci" / "run").read_text()


# A real car-role install ----------------------------------------------------------------------

CAR_ONLY_SCRIPT = """
set -eu
venv=$1 mode=$2
shift 3  # the venv, the mode, --
if [ "$mode" = native ]; then source "${SATS_NATIVE_ROS:-/opt/ros/jazzy}/setup.bash"; fi
source "$venv/bin/activate"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
set +u; source install/setup.bash; set -u
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
exec python -c 'import sys; from sats_launch.cli import main; sys.exit(main(sys.argv[1:]))' "$@"
"""


def installed_distributions(venv: Path) -> set[str]:
    out = subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "list", "--format=json"],
        capture_output=True,
        text=True,
        check=True,
        env={**clean_env(), "PIP_DISABLE_PIP_VERSION_CHECK": "1"},
    ).stdout
    return {d["name"].lower().replace("_", "-") for d in json.loads(out)}


@pytest.mark.dds
def test_a_car_role_venv_has_the_car_only_and_runs_the_cars_nodes(
    tmp_path: Path, ros_context: Any
) -> None:
    """``ensure_venv`` for the car role into a new venv (pip, from its cache as on CI after the
    full set-up), then the car's three nodes from that venv on virtual hardware, with the
    workspace's build (the same pinned ROS), publishing every topic of the car."""
    from rclpy.qos import qos_profile_sensor_data

    from helpers.ros import SpinningNode, stop_process, wait_for
    from sats_car_msgs.msg import BlockInfo, CarStatus, ControllerCommand, SensorData
    from sats_car_ros.qos import OUTPUT_QOS, STATUS_QOS

    plan = bootstrap.make_plan()
    venv = tmp_path / "car-venv"
    assert bootstrap.ensure_venv(plan, "car", venv) is True
    assert bootstrap.stale_files("car", plan, venv) == []
    have = installed_distributions(venv)
    assert {"numpy", "pyserial", "pyyaml"} <= have
    # colcon-core, which builds the messages on the car too, depends on pytest.
    assert have & NOT_ON_A_CAR == ({"pytest"} if plan.mode == "wheels" else set())
    if plan.mode == "wheels":
        assert {"ros-rclpy", "ros-std-msgs", "ros-geometry-msgs", "ros-diagnostic-msgs"} <= have
        assert {"ros-sensor-msgs", "ros-nav-msgs", "ros-std-srvs"} & have == set()
    for module in ("scipy", "matplotlib", "cv2", "aiohttp", "mcap"):
        missing = subprocess.run(
            [str(venv / "bin" / "python"), "-c", f"import {module}"],
            capture_output=True,
            env=clean_env(),
        )
        assert missing.returncode != 0, f"{module} imports in the car's venv"

    env = {**clean_env(), "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"]}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    args = ["car", "bb7", "--virtual-dir", str(tmp_path / "hw"), "--role", "follower"]
    args += ["--gps-mode", "off", "--ros-args", "-p", "sensor_timeout:=1.0"]
    car = subprocess.Popen(
        ["bash", "-c", CAR_ONLY_SCRIPT, "car-only", str(venv), plan.mode, "--", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    side = SpinningNode(ros_context, "sats_test_car_only")
    got: dict[str, int] = {}
    try:
        for topic, kind, qos in (
            ("sensor_data", SensorData, qos_profile_sensor_data),
            ("camera/blocks", BlockInfo, qos_profile_sensor_data),
            ("controller_command", ControllerCommand, OUTPUT_QOS),
            ("status", CarStatus, STATUS_QOS),
        ):
            got[topic] = 0

            def count(_: Any, t: str = topic) -> None:
                got[t] += 1

            side.node.create_subscription(kind, f"/bb7/{topic}", count, qos)
        arrived = wait_for(
            lambda: all(n >= 3 for n in got.values()) or car.poll() is not None, 60.0
        )
        assert arrived and car.poll() is None, (got, car.poll())
    finally:
        side.close()
        output = stop_process(car)
    assert "bb7: running sensor_hub, camera, controller in one process" in output, output
    assert "bb7: stopped, PWM neutral" in output, output
