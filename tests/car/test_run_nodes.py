"""``sats_car_ros.runtime.run_nodes``: the one life of a node process (hub, camera, controller,
``sats-launch car``), each path in a process of its own: its exit code, what it says, and the
order in which it closes what it made."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

from helpers.ros import start_process, stop_process

pytestmark = pytest.mark.dds

PROGRAM = textwrap.dedent(
    """
    import sys
    import rclpy
    from rclpy.node import Node
    from sats_car_ros.runtime import run_nodes

    order = []

    class Part(Node):
        def __init__(self, name, fail=None):
            super().__init__(name)
            if fail == "refused":
                raise ValueError("this configuration cannot run\\n(second line)")
            if fail == "callback":
                self.create_timer(0.05, self.boom)
            print("made", name, flush=True)

        def boom(self):
            raise RuntimeError("a bug in a callback")

        def close(self):
            order.append("close " + self.get_name())

        def destroy_node(self):
            order.append("destroy " + self.get_name())
            super().destroy_node()

    def refuse(err):
        return f"error: {' '.join(str(err).split())}" if isinstance(err, ValueError) else None

    mode = sys.argv[1]
    factories = [lambda: Part("first"), lambda: Part("second", mode)]
    code = run_nodes("sats-test", factories, refuse=refuse)
    print("order:", ", ".join(order), flush=True)
    sys.exit(code)
    """
)


def run(mode: str) -> subprocess.Popen[str]:
    return start_process([sys.executable, "-c", PROGRAM, mode])


def test_a_refused_configuration_says_one_line_exits_2_and_closes_what_was_made() -> None:
    proc = run("refused")
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 2, out
    assert "sats-test: error: this configuration cannot run (second line)" in out
    assert "made first" in out and "made second" not in out
    assert "order: close first, destroy first" in out  # the first node is not left open


def test_a_callback_error_exits_1_and_names_it() -> None:
    proc = run("callback")
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 1, out
    assert "sats-test: error: RuntimeError: a bug in a callback" in out
    assert "order: close first, close second, destroy second, destroy first" in out


def test_a_signal_ends_it_cleanly_closing_in_order() -> None:
    proc = run("none")
    assert proc.stdout is not None
    for _ in range(2):
        assert proc.stdout.readline().startswith("made ")
    time.sleep(0.3)
    out = stop_process(proc)  # SIGTERM
    assert proc.returncode == 0, out
    assert "order: close first, close second, destroy second, destroy first" in out
    assert "Traceback" not in out
