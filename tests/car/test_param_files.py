"""Parameter files never lose a key: the pure reader, and the controller process at start-up.

The pure part (``sats_car_ros.param_files``): both layouts, section matching as rcl does it,
unknown keys named with their file, the original's flat ``lookahead`` refused. The process
part: ``params_file`` (several files) applied at start-up under the command line, and every
unknown key (in ``params_file`` or in a ``--params-file`` section) stopping the start with one
line that names the key and the file.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from sats_car_ros.param_files import (
    ParamFileError,
    check_overrides,
    load_node_params,
    parse_param_file,
    section_matches,
    split_files,
)
from sats_car_ros.params import SPEC_BY_NAME

ORIGINAL = Path("/work/shared/data/original-yaml")
FQN = "/bb1/controller"


@pytest.mark.parametrize(
    ("section", "matches"),
    [
        ("/bb1/controller", True),
        ("bb1/controller", True),
        ("/bb2/controller", False),
        ("/**", True),
        ("/**/controller", True),
        ("/*/controller", True),
        ("/bb*/controller", True),
        ("/**/camera", False),
        ("controller", True),  # a bare node name: that node in any namespace
        ("camera", False),
        ("/bb1/**", True),
    ],
)
def test_section_matching(section: str, matches: bool) -> None:
    assert section_matches(section, FQN) is matches


def test_ros2_layout_flattens_and_takes_only_this_nodes_sections() -> None:
    text = """
/**:
  ros__parameters: {kp: 0.9}
/bb1/controller:
  ros__parameters:
    kd: 1.5
/bb1/camera:
  ros__parameters:
    pixy: {port: /dev/ttyS1, baud: 19200}
    pixy_ofs: -2.5788
"""
    f = parse_param_file(text, "bb1.yaml")
    assert f.values_for(FQN) == {"kp": 0.9, "kd": 1.5}
    assert f.values_for("/bb1/camera") == {
        "kp": 0.9,
        "pixy.port": "/dev/ttyS1",
        "pixy.baud": 19200,
        "pixy_ofs": -2.5788,
    }


def test_unknown_key_names_the_key_the_file_and_the_way_out(tmp_path: Path) -> None:
    motor = tmp_path / "bb1_motor.yaml"
    motor.write_text((ORIGINAL / "bb1_motor.yaml").read_text())
    with pytest.raises(ParamFileError) as err:
        load_node_params([str(motor)], FQN, SPEC_BY_NAME)
    message = str(err.value)
    assert message.startswith(f"{motor}: unknown key 'performance_car'")
    assert "sensor hub" in message and "sats-migrate" in message and "\n" not in message


def test_original_flat_lookahead_is_refused_not_read_as_metres(tmp_path: Path) -> None:
    flat = tmp_path / "p.yaml"
    flat.write_text("kp: 1.0\nlookahead: 20\n")
    with pytest.raises(ParamFileError, match=r"counts path points.*sats-migrate"):
        load_node_params([str(flat)], FQN, SPEC_BY_NAME)
    ros2 = tmp_path / "q.yaml"
    ros2.write_text("/bb1/controller:\n  ros__parameters: {lookahead: 8.06}\n")
    assert load_node_params([str(ros2)], FQN, SPEC_BY_NAME) == {"lookahead": 8.06}


def test_several_files_later_wins_and_every_key_checked(tmp_path: Path) -> None:
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("kp: 1.0\nkd: 2.0\n")
    b.write_text("/**/controller:\n  ros__parameters: {kd: 0.5}\n")
    assert split_files(f"{a}, {b}") == [str(a), str(b)] == split_files([str(a), str(b)])
    assert load_node_params(split_files(f"{a},{b}"), FQN, SPEC_BY_NAME) == {"kp": 1.0, "kd": 0.5}


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("kp: [1, 2", "not valid YAML"),
        ("- kp\n", "expected a mapping"),
        ("/bb1/controller:\n  kp: 1\n", "without ros__parameters"),
        ("/bb1/controller:\n  ros__parameters: {}\nkp: 1\n", "'kp' is not a node section"),
    ],
)
def test_malformed_files_are_one_line_errors(text: str, problem: str) -> None:
    with pytest.raises(ParamFileError, match=problem) as err:
        parse_param_file(text, "x.yaml")
    assert str(err.value).startswith("x.yaml: ") and "\n" not in str(err.value)


def test_check_overrides_names_the_file_and_spares_wildcard_sections(tmp_path: Path) -> None:
    f = tmp_path / "car.yaml"
    f.write_text(
        "/**:\n  ros__parameters: {use_sim_time: false, for_another_node: 1}\n"
        "/bb1/controller:\n  ros__parameters: {kp: 1.0, lookahed: 8.0}\n"
    )
    declared = [*SPEC_BY_NAME, "use_sim_time"]
    argv = ["sats-controller", "--ros-args", "--params-file", str(f)]
    with pytest.raises(ParamFileError, match=r"unknown key 'lookahed'") as err:
        check_overrides(declared, ["kp", "lookahed", "for_another_node"], FQN, argv)
    assert f"{f} (section /bb1/controller)" in str(err.value)
    check_overrides(declared, ["kp", "for_another_node"], FQN, argv)  # only in /**: fine
    # A -p reaches every node of its process (sats-launch car runs three): not judged here.
    check_overrides(declared, ["max_age_s"], FQN, ["sats-launch", "-p", "max_age_s:=0.5"])


# The controller process ---------------------------------------------------------------------


def _run_controller(tmp_path: Path, *ros_args: str, timeout_s: float = 60.0) -> tuple[int, str]:
    from helpers.ros import TESTS

    proc = subprocess.run(
        ["sats-controller", "--ros-args", "-r", "__ns:=/bbt", "-p",
         f"pwm_root:={tmp_path / 'pwm'}", *ros_args],
        cwd=TESTS, env=dict(os.environ), capture_output=True, text=True, timeout=timeout_s,
    )  # fmt: skip
    return proc.returncode, proc.stdout + proc.stderr


@pytest.mark.dds
@pytest.mark.parametrize("where", ["params_file", "--params-file"])
def test_unknown_key_at_start_up_stops_the_controller(tmp_path: Path, where: str) -> None:
    from sats_car_ros.pwm import VirtualPwm

    VirtualPwm(tmp_path / "pwm")
    f = tmp_path / "bbt.yaml"
    f.write_text("/bbt/controller:\n  ros__parameters:\n    kp: 1.0\n    pixy_gain: 0.6178\n")
    args = ["-p", f"params_file:={f}"] if where == "params_file" else ["--params-file", str(f)]
    code, out = _run_controller(tmp_path, *args)
    lines = [line for line in out.splitlines() if line.startswith("sats-controller: error:")]
    assert code == 2, out[-2000:]
    assert len(lines) == 1 and str(f) in lines[0] and "'pixy_gain'" in lines[0], out[-2000:]
    assert "camera" in lines[0]


@pytest.mark.dds
def test_params_file_is_applied_at_start_up_under_the_command_line(
    ros_context: Any, tmp_path: Path
) -> None:
    """Two files (the original loaded two per car): the later wins over the earlier, and a
    value given with -p wins over both."""
    from helpers.ros import SpinningNode, start_process, stop_process
    from sats_car_ros.car_client import CarClient
    from sats_car_ros.pwm import VirtualPwm

    VirtualPwm(tmp_path / "pwm")
    shared, car = tmp_path / "shared.yaml", tmp_path / "bbt.yaml"
    shared.write_text("kp: 0.8\nkd: 1.2\nll_kp: 1.35\ncontroller_rate: 40.0\n")
    car.write_text("/bbt/controller:\n  ros__parameters: {kd: 1.1, aL: -3.0}\n")
    proc = start_process(
        ["sats-controller", "--ros-args", "-r", "__ns:=/bbt",
         "-p", f"pwm_root:={tmp_path / 'pwm'}", "-p", f"params_file:={shared},{car}",
         "-p", "kp:=0.5"]
    )  # fmt: skip
    side = SpinningNode(ros_context, "sats_test_params")
    try:
        client = CarClient(side.node, "bbt", watch=False)
        assert client.wait_for_parameter_services(30.0)
        names = ["kp", "kd", "ll_kp", "aL", "controller_rate"]
        read = client.get_parameters(names, 10.0)
        assert read.ok, read
        got = [read.values[n] for n in names]
        # controller_rate is read-only (restart): the start-up file still sets it.
        assert got == [0.5, 1.1, 1.35, -3.0, 40.0]
    finally:
        side.close()
        stop_process(proc)
