"""``sats-launch car --node-params FILE --executor KIND``: per-node values over everything else
(how the simulator starts its cars), and the executor chosen for every node.

A file the launcher cannot use ends with one line and exit 2 before anything starts; a good
one reaches each node (read back through the nodes' parameter services) in one process.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import pytest
from launch_car_helpers import LaunchedCar
from test_launch_car import RELAXED, get_params

from helpers.ros import SpinningNode

pytestmark = pytest.mark.dds


def launch(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["sats-launch", "car", "bb1", *args], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("- a list\n", "expected a mapping of node names"),
        ("station: {port: 1}\n", "'station' is not one of sensor_hub, camera, controller"),
        ("camera: 3\n", "camera: expected name: value pairs"),
        ("camera: {frame_id: [\n", "--node-params"),
    ],
)
def test_a_bad_node_params_file_is_one_line_and_exit_2(
    tmp_path: Path, text: str, reason: str
) -> None:
    f = tmp_path / "nodes.yaml"
    f.write_text(text)
    result = launch("--node-params", str(f), "--virtual-dir", str(tmp_path / "hw"))
    assert result.returncode == 2, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sats-launch: error: --node-params {f}: ")
    assert reason in lines[0], lines
    assert "virtual hardware" not in result.stdout  # refused before anything was made


def test_a_missing_node_params_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    result = launch("--node-params", str(tmp_path / "none.yaml"))
    assert result.returncode == 2
    assert result.stderr.strip().startswith(f"sats-launch: error: --node-params {tmp_path}")


def test_node_params_reach_each_node_and_the_executor_is_chosen(
    ros_context: Any, tmp_path: Path
) -> None:
    f = tmp_path / "nodes.yaml"
    f.write_text(
        "camera:\n  frame_id: cam_from_file\n"
        "controller:\n  lookahead: 6.5\n"
        "sensor_hub:\n  gps_period_s: 0.2\n"
    )
    car = LaunchedCar(
        tmp_path / "bb1",
        "bb1",
        ["--role", "follower", "--gps-mode", "off", "--node-params", str(f),
         "--executor", "single", *RELAXED],
    )  # fmt: skip
    side = SpinningNode(ros_context, "sats_test_node_params_side")
    try:
        car.wait_running()
        assert car.saw("bb1: running sensor_hub, camera, controller in one process")
        assert car.saw("one SingleThreadedExecutor"), car.output
        assert get_params(side.node, "/bb1/camera", ["frame_id"]) == ["cam_from_file"]
        assert get_params(side.node, "/bb1/controller", ["lookahead"]) == [6.5]
        assert get_params(side.node, "/bb1/sensor_hub", ["gps_period_s", "gps_mode"]) == [
            0.2,
            "off",
        ]
        assert car.stop() == 0, car.output
    finally:
        car.stop()
        side.close()
