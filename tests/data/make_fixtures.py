"""Regenerate the bag fixtures of tests/data/ with real nodes and the real recorder.

    source env.sh && python tests/data/make_fixtures.py [--out tests/data] [--drive 16]

What runs (about 30 s; every process is real and talks over DDS in a domain of its own):

* three real ``sats-controller`` processes, ``/bb1`` (leader, GPS path following at 2 m/s) and
  ``/bb2``, ``/bb3`` (followers on lidar and camera), each with a virtual PWM folder;
* this script as the world and the station: the platoon of ``sats_sim.fast`` (vehicle dynamics
  on the track oval and the sensor models, seeded) stepped at 50 Hz on the wall clock, whose
  readings it publishes as each car's ``sensor_data`` (50 Hz), ``camera/blocks`` (25 Hz,
  followers), ``gps`` (10 Hz, leader) and ``sim/truth`` (10 Hz); ``car_command`` (latched),
  ``/master`` (10 Hz) and ``/station/audit``. The motion is the fast simulator's own (open
  loop: it runs the same control core); the controller processes see the same readings and
  their ``controller_command``, ``kalman_data``, ``status`` and ``/diagnostics`` are recorded;
* three ``sats-record`` processes.

Timeline: 1.5 s e-stopped (``/master`` off), armed (off -> on) for ``--drive`` seconds, then
the ``/master`` heartbeat goes silent for 2.5 s (every controller stops: master timeout).

Fixtures written (each <= 1 MB, checked):

* ``platoon3/``: the default topic selection, stopped cleanly (SIGINT);
* ``platoon3_split/``: everything but ``sim/truth`` (the report falls back to GPS), split into
  files of 5 s;
* ``platoon3_killed/``: a recorder SIGKILLed 10 s after arming: truncated, no metadata.yaml;
* ``platoon3.json``: each car's controller parameters and command, and the times of arming,
  of the kill and of the heartbeat loss (ns, system clock), for the tests.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # tests/: conftest's DDS domain reservation

CARS = ("bb1", "bb2", "bb3")
LEADER_SPEED_MPS = 2.0
STEP_S = 0.02
# Robust to a loaded 2-core machine: the data matters here, not the safety limits.
COMMON = {"sensor_timeout": 0.5, "master_timeout": 1.0, "max_missed_ticks": 100}
# What the controllers ran with when the fixtures were made: the defaults before issue #17
# made the original's the defaults (its EKF, wheel gains and steering split, the attack-mode
# reset), written out so that the bags, their replay and a regeneration agree; on the
# generated stadium, the track of the simulators then, from 1 m apart.
RECORDED_WITH = {
    "ll_kp": 1.35,
    "ll_ki": 6.25,
    "ll_kd": 0.0008,
    "wheelbase_coefficient": 2.0,
    "ekf_variant": "exact",
    "atk_mode_reset": False,
    **COMMON,
}
TRACK = "stadium"
INITIAL_GAP_M = 1.0
PARAMS: dict[str, dict[str, Any]] = {
    "bb1": {"gps_mode": True, "lookahead": 8.0, "path_file": "<track>", **RECORDED_WITH},
    "bb2": {"hl_speed_limit": 4.0, **RECORDED_WITH},
    "bb3": {"hl_speed_limit": 4.0, **RECORDED_WITH},
}
COMMANDS: dict[str, dict[str, Any]] = {
    "bb1": {
        "hl_active": True,
        "ll_active": True,
        "vel_mode": True,
        "command_velocity": LEADER_SPEED_MPS,
    },
    "bb2": {"hl_active": True, "ll_active": True},
    "bb3": {"hl_active": True, "ll_active": True},
}
MAX_BYTES = 1 << 20


def ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        args, stdout=log.open("wb"), stderr=subprocess.STDOUT, env=dict(os.environ)
    )


def wait_line(log: Path, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise SystemExit(f"make_fixtures: {log.name} never printed {text!r}:\n{log.read_text()}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(HERE), help="where the fixtures go (default tests/data)")
    p.add_argument("--drive", type=float, default=16.0, help="seconds armed (default 16)")
    args = p.parse_args()
    out = Path(args.out)

    from conftest import reserve_domain

    os.environ["ROS_DOMAIN_ID"] = str(reserve_domain())
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: F401  (recorded type, import check)
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import String

    from sats_car_msgs.msg import Block, BlockInfo, CarCommand, GpsData, MasterCommand, SensorData
    from sats_car_ros.pwm import VirtualPwm
    from sats_car_ros.qos import AUDIT_QOS, COMMAND_QOS
    from sats_car_ros.track import track_file
    from sats_sim.fast import FastSim, Scenario
    from sats_sim.sensors import Reading

    track = str(track_file(TRACK))
    work = Path(tempfile.mkdtemp(prefix="sats-fixtures-"))
    procs: list[subprocess.Popen[bytes]] = []
    bags = {
        "platoon3": [],
        "platoon3_split": ["--exclude", "sim/truth$", "--max-bag-duration", "5"],
        "platoon3_killed": [],
    }
    recorders: dict[str, subprocess.Popen[bytes]] = {}
    for name, extra in bags.items():
        log = work / f"{name}.log"
        recorders[name] = start(["sats-record", "--out", str(work / name), *extra], log)
    for car in CARS:
        VirtualPwm(work / f"pwm_{car}")
        values = {**PARAMS[car], "pwm_root": str(work / f"pwm_{car}")}
        values = {k: (track if v == "<track>" else v) for k, v in values.items()}
        cmd = ["sats-controller", "--ros-args", "-r", f"__ns:=/{car}"]
        for k, v in values.items():
            cmd += ["-p", f"{k}:={ros_value(v)}"]
        procs.append(start(cmd, work / f"controller_{car}.log"))
    procs += recorders.values()

    rclpy.init()
    node = rclpy.create_node("sats_fixture_world")
    sensor = {c: node.create_publisher(SensorData, f"/{c}/sensor_data", qos_profile_sensor_data)
              for c in CARS}  # fmt: skip
    camera = {c: node.create_publisher(BlockInfo, f"/{c}/camera/blocks", qos_profile_sensor_data)
              for c in CARS[1:]}  # fmt: skip
    gps = node.create_publisher(GpsData, f"/{CARS[0]}/gps", qos_profile_sensor_data)
    truth = {c: node.create_publisher(GpsData, f"/{c}/sim/truth", qos_profile_sensor_data)
             for c in CARS}  # fmt: skip
    command = {c: node.create_publisher(CarCommand, f"/{c}/car_command", COMMAND_QOS)
               for c in CARS}  # fmt: skip
    master = node.create_publisher(MasterCommand, "/master", COMMAND_QOS)
    audit = node.create_publisher(String, "/station/audit", AUDIT_QOS)

    def stamp(msg: Any, car: str) -> None:
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.header.frame_id = car

    def publish_master(on: bool) -> None:
        m = MasterCommand()
        stamp(m, "station")
        m.master_on = on
        master.publish(m)

    def publish_audit(operation: str, detail: str) -> None:
        entry = {"t": time.time(), "who": "make_fixtures", "operation": operation,
                 "detail": detail, "ok": True}  # fmt: skip
        audit.publish(String(data=json.dumps(entry)))

    sim = FastSim(
        Scenario(
            cars=len(CARS),
            leader_speed_mps=LEADER_SPEED_MPS,
            seed=7,
            track_file=TRACK,
            initial_gap_m=INITIAL_GAP_M,
            leader_values={k: v for k, v in PARAMS["bb1"].items() if k != "path_file"},
            follower_values=PARAMS["bb2"],
        )
    )
    allowed = {"on": False}
    for core in sim.cores:
        tick = core.tick
        core.tick = lambda t, ok, _tick=tick: _tick(t, ok and allowed["on"])  # type: ignore[method-assign]

    try:
        for name in recorders:
            wait_line(work / f"{name}.log", "recording to", 60.0)
        deadline = time.monotonic() + 60.0
        while any(pub.get_subscription_count() < 1 + len(bags) for pub in sensor.values()):
            if time.monotonic() > deadline:
                raise SystemExit("make_fixtures: controllers/recorders never subscribed")
            time.sleep(0.05)
        for car in CARS:
            c = CarCommand()
            stamp(c, car)
            for k, v in COMMANDS[car].items():
                setattr(c, k, v)
            command[car].publish(c)
        publish_master(False)
        time.sleep(2.0)  # the recorders find the controllers' outputs (discovery every 0.5 s)

        times: dict[str, int] = {}
        idle_s, watchdog_s = 1.5, 2.5
        total = idle_s + args.drive + watchdog_s
        kill_at = idle_s + 10.0
        killed = False
        t_wall0 = time.monotonic()
        step = 0
        while True:
            t = step * STEP_S
            if t >= total:
                break
            delay = t_wall0 + t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            phase_drive = idle_s <= t < idle_s + args.drive
            if phase_drive and "arm_ns" not in times:
                publish_master(False)
                publish_master(True)
                publish_audit("arm", "all cars")
                times["arm_ns"] = time.time_ns()
            if t >= idle_s + args.drive and "heartbeat_lost_ns" not in times:
                times["heartbeat_lost_ns"] = time.time_ns()
            if step % 5 == 0 and t < idle_s + args.drive:
                publish_master(phase_drive)
            if not killed and t >= kill_at:
                recorders["platoon3_killed"].send_signal(signal.SIGKILL)
                times["kill_ns"] = time.time_ns()
                killed = True
            allowed["on"] = phase_drive
            states = [(s.lat_deg, s.lon_deg, s.heading_rad) for s in sim.states]
            sim.step()
            readings = [Reading(*v) for v in sim.readings]  # what each car's sensors gave
            for k, (car, r) in enumerate(zip(CARS, readings, strict=True)):
                m = SensorData()
                stamp(m, car)
                m.left.velocity, m.right.velocity = r.left_speed_mps, r.right_speed_mps
                m.front.distance = r.front_range_m
                sensor[car].publish(m)
                if k and step % 2 == 0:
                    b = BlockInfo()
                    stamp(b, car)
                    b.all_thetas = [float(x) for x in r.bearings_deg]
                    b.target_found = bool(r.bearings_deg)
                    b.target_index = 0 if r.bearings_deg else -1
                    if r.bearings_deg:
                        x = int(min(max(160 + r.bearings_deg[0] * 320 / 75, 0), 319))
                        b.blocks = [Block(signature=1, x=x, y=100, width=40, height=20)]
                        b.target = b.blocks[0]
                        b.theta = float(r.bearings_deg[0])
                    camera[car].publish(b)
                if step % 5 == 0:
                    g = GpsData()
                    stamp(g, car)
                    g.gps.x, g.gps.y = states[k][0], states[k][1]
                    g.ypr.x = math.degrees(states[k][2]) % 360.0
                    truth[car].publish(g)
                    if k == 0:
                        g = GpsData()
                        stamp(g, car)
                        g.gps.x, g.gps.y, g.ypr.x = r.lat_deg, r.lon_deg, r.yaw_deg
                        gps.publish(g)
            step += 1
        time.sleep(0.5)
        for name, proc in recorders.items():
            if name != "platoon3_killed":
                proc.send_signal(signal.SIGINT)
        for proc in recorders.values():
            proc.wait(timeout=30)
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in procs:
            proc.wait(timeout=30)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
        node.destroy_node()
        rclpy.try_shutdown()

    for name in bags:
        dst = out / name
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(work / name, dst)
    meta = {
        "generated_by": "tests/data/make_fixtures.py",
        "track": TRACK,
        "cars": {c: {"params": PARAMS[c], "command": COMMANDS[c]} for c in CARS},
        "leader": CARS[0],
        "seed": 7,
        "idle_s": 1.5,
        "drive_s": args.drive,
        "watchdog_s": 2.5,
        **times,
    }
    (out / "platoon3.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")

    from sats_bag.report import make_report

    summary = make_report(out / "platoon3", work / "report", settle_s=5.0)
    print(json.dumps({k: summary[k] for k in (
        "cars", "followers", "path_error_max_m", "distance_min_m", "distance_max_m",
        "speed_mean_mps", "watchdog_stops")}, indent=2))  # fmt: skip
    problems = []
    for name in bags:
        size = sum(f.stat().st_size for f in (out / name).iterdir())
        print(f"{name}: {size / 1024:.0f} KiB")
        if size > MAX_BYTES:
            problems.append(f"{name} is {size} bytes (> 1 MB)")
    if summary["watchdog_stops"] != len(CARS):
        problems.append(
            f"watchdog_stops {summary['watchdog_stops']} != {len(CARS)}: a car stopped for "
            f"another reason; see the controller logs in {work}"
        )
    # The committed fixture must be one a replay reproduces (tests/bag/test_bag_replay.py).
    from sats_bag.replay import (
        command_agreement,
        recorded_commands,
        replay_controller,
        within_tolerance,
    )
    from sats_car_ros.params import ControllerConfig

    for car in CARS:
        values = {k: (track if v == "<track>" else v) for k, v in PARAMS[car].items()}
        steps = replay_controller(out / "platoon3", car, ControllerConfig.from_values(values))
        bad = within_tolerance(command_agreement(steps, recorded_commands(out / "platoon3", car)))
        if bad:
            problems.append(f"{car}: the replay does not reproduce the node: {bad}")
    if problems:
        print("make_fixtures: " + "; ".join(problems), file=sys.stderr)
        return 1
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
