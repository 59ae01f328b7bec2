"""One car's CPU at nominal rates: the three-process layout of before against one process.

    source env.sh && python bench/bench_car_cpu.py [--seconds 30] [--warmup 8] [--reps 1]
                                                   [--roles follower,leader] [--json]
                                                   [--baseline REV]

A car's three nodes (sensor hub, camera, controller) on virtual hardware that lives in this
process, at the car's nominal rates: the Tiva C sends 50 frames a second (the leader's GPS
frames, of which its hub publishes a fix every 0.1 s: 10 Hz), the Pixy 50 frames a second
with the plate of the car ahead in view (the leader's sees none: its camera node publishes an
empty message every period), and this process
is the station: ``/master`` at 10 Hz (the car arms), one ``car_command`` a second (the
follower on its headway law, the leader on the recorded path at 1 m/s) and a subscriber to
``controller_command`` and ``status``, as the station and the recorder are. Each role runs in
both layouts, one after the other in the same run (``--reps`` times, interleaved):

- ``before``: ``sats-launch car NAME --processes --executor single``, three node processes
  with rclpy's SingleThreadedExecutor (the layout of the SIL and of ``--processes`` before
  issue 16; the launcher process is idle and not counted);
- ``now``: ``sats-launch car NAME``, the default: one process, one EventsExecutor.

- ``baseline`` (with ``--baseline REV``): REV's own three node processes (``git archive``),
  each spun by its own ``main`` as that tree did, with this workspace's messages: for
  ``--baseline 2c521b9``, the tree issue 16 measured (GPS fixes at 50 Hz, the camera's reader
  waking the executor through a guard condition, pyserial reads).

``before`` and ``now`` run today's node code (the camera's reader thread publishes itself
now; before, it woke the executor through a guard condition for every frame, which cost more
again), so their ratio is that of the layout and the executor alone.

Figures over ``--seconds`` after ``--warmup``: CPU-s per s of the car's node processes
(utime + stime from ``/proc``, every thread; 1.0 = one core of this machine), resident and
proportional memory (VmRSS, Pss), the 50 Hz tick's period error (|interval - 20 ms| between
consecutive ``controller_command`` stamps, which the tick takes when it runs) p50/p99/max, and
missed ticks (the controller's own count in ``status``, and the stamps' gaps). The load
average (``os.getloadavg``) before and after each run is printed with it.

Goal (issue 16): the follower's nodes <= 0.12 CPU-s per s now, >= 4x less than the car of
the issue (``baseline``, or ``before`` without ``--baseline``), the leader of the same order.
Exit 1 if the follower misses either.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import rclpy
import yaml  # type: ignore[import-untyped]
from bench_launch import children_of, kib
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from sats_car_msgs.msg import ControllerCommand, MasterCommand
from sats_car_ros.car_client import CarClient
from sats_car_ros.pwm import VirtualPwm
from sats_car_ros.runtime import make_executor, spin
from sats_car_ros.track import default_track_file
from sats_pixy.virtual import PlateProjector, PlateView, VirtualPixy
from sats_sensor_hub.virtual_board import ScriptedProfile, VirtualTivaC

GOAL_CPU_S_PER_S = 0.12
GOAL_RATIO = 4.0
PERIOD_S = 0.02
LAYOUTS = {
    "baseline": {"processes": True, "executor": "single",
                 "label": "3 processes, SingleThreadedExecutor, the --baseline tree's nodes"},
    "before": {"processes": True, "executor": "single",
               "label": "3 processes, SingleThreadedExecutor"},
    "sil": {"processes": False, "executor": "single",
            "label": "1 process, SingleThreadedExecutor (the SIL's)"},
    "now": {"processes": False, "executor": "events", "label": "1 process, EventsExecutor"},
}  # fmt: skip
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """utime + stime of a process (all its threads), seconds; 0 once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def kib_of(pid: int, file: str, key: str) -> int:
    try:
        return kib(Path(f"/proc/{pid}/{file}"), key)
    except OSError:
        return 0


class Hardware:
    """The car's virtual Tiva C, Pixy and PWM folder, in this process (not counted)."""

    def __init__(self, folder: Path, leader: bool) -> None:
        self.pwm = VirtualPwm(folder / "pwm")
        # The leader's Tiva C sends GPS frames (its hub publishes a fix every 0.1 s, 10 Hz);
        # a follower's has no GPS.
        self.board = VirtualTivaC(ScriptedProfile(), gps=leader, rate_hz=50.0, link=folder / "tiva")
        self.board.start()
        self.pixy = VirtualPixy(PlateProjector(seed=1), rate_hz=50.0)
        self.pixy.set_views([] if leader else [PlateView(range_m=0.6)])
        self.pixy.start()

    def node_params(self, leader: bool) -> dict[str, dict[str, Any]]:
        controller: dict[str, Any] = {"pwm_root": str(self.pwm.root), "pwm_init": False}
        if leader:
            controller.update(
                {"gps_mode": True, "path_file": str(default_track_file()), "lookahead": 8.0}
            )
        return {
            # As the shipped files have it (launch_scripts/config: bb5 'on', bb1 'off').
            "sensor_hub": {"port": self.board.path, "gps_mode": "on" if leader else "off"},
            "camera": {"source": "pixy", "pixy.port": self.pixy.port},
            "controller": controller,
        }

    def close(self) -> None:
        self.board.stop()
        self.pixy.close()


class Station:
    """/master at 10 Hz, a car_command a second, and what the car publishes back."""

    def __init__(self, node: Any) -> None:
        self.node = node
        self.name = ""
        self.leader = False
        self.lock = threading.Lock()
        self.stamps: list[int] = []
        self.beats = 0
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._latched = latched
        self._master = node.create_publisher(MasterCommand, "/master", latched)
        self._car: Any = None  # the car's CarClient
        self._subs: list[Any] = []
        node.create_timer(0.1, self._beat)
        node.create_timer(1.0, self._send_command)

    def attach(self, name: str, leader: bool) -> None:
        with self.lock:
            self.name, self.leader = name, leader
            self.stamps, self.beats = [], 0
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        if self._car is not None:
            self._car.close()
        # As the station talks to a car (latched car_command and status: a transient-local
        # writer also serves the volatile reader of today's controller, and the baseline
        # tree's controller asks for transient local).
        self._car = CarClient(self.node, name, sensor=False)
        self._subs = [
            self.node.create_subscription(
                ControllerCommand, f"/{name}/controller_command", self._on_command, 50
            ),
        ]

    def _beat(self) -> None:
        msg = MasterCommand()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        with self.lock:
            # Off, then on: a car arms only on that transition.
            msg.master_on = self.beats >= 10
            self.beats += 1
        self._master.publish(msg)

    def _send_command(self) -> None:
        if self._car is None:
            return
        self._car.send({"hl_active": True, "ll_active": True, "vel_mode": self.leader,
                        "command_velocity": 1.0 if self.leader else 0.0})  # fmt: skip

    def _on_command(self, msg: Any) -> None:
        with self.lock:
            self.stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def snapshot(self) -> tuple[int, int | None]:
        status = self._car.latest_status if self._car is not None else None
        with self.lock:
            return len(self.stamps), None if status is None else int(status.missed_ticks)


def period_figures(stamps: list[int]) -> dict[str, float]:
    intervals = [(b - a) * 1e-9 for a, b in itertools.pairwise(stamps)]
    errors = sorted(abs(d - PERIOD_S) * 1e3 for d in intervals)
    if not errors:
        return {"period_err_p50_ms": float("nan"), "period_err_p99_ms": float("nan"),
                "period_err_max_ms": float("nan"), "missed_from_stamps": 0}  # fmt: skip
    return {
        "period_err_p50_ms": round(errors[len(errors) // 2], 3),
        "period_err_p99_ms": round(errors[min(len(errors) - 1, int(0.99 * len(errors)))], 3),
        "period_err_max_ms": round(errors[-1], 3),
        "missed_from_stamps": sum(max(0, round(d / PERIOD_S) - 1) for d in intervals),
    }


# The published Python figure this machine is compared with (README, "The car budget"): the
# N-body simulation of the solar system's outer planets, 5 000 000 steps, 158.3 s on a
# Raspberry Pi 4 (Cortex-A72, 1.5 GHz, performance governor),
# https://chaitanyamehta.github.io/projects/performance-analysis-of-programming-languages
RPI4_NBODY_S = 158.3
NBODY_STEPS = 5_000_000
# Dhrystone per MHz (ARM's figures): Cortex-A72 4.72, Cortex-A8 2.0; the BeagleBone Black's
# AM3358 runs its A8 at 1 GHz, the Raspberry Pi 4 its A72 at 1.5 GHz.
A72_OVER_A8 = (4.72 * 1500) / (2.0 * 1000)


def nbody_seconds(steps: int = NBODY_STEPS) -> float:
    """CPU seconds of the N-body reference (Sun, Jupiter, Saturn, Uranus, Neptune; a 0.01 step
    of symplectic Euler), written here for the comparison; pure Python floats, one core."""
    days = 365.24
    solar = 4.0 * math.pi * math.pi
    planets = [
        (4.84143144246472090e00, -1.16032004402742839e00, -1.03622044471123109e-01,
         1.66007664274403694e-03, 7.69901118419740425e-03, -6.90460016972063023e-05,
         9.54791938424326609e-04),
        (8.34336671824457987e00, 4.12479856412430479e00, -4.03523417114321381e-01,
         -2.76742510726862411e-03, 4.99852801234917238e-03, 2.30417297573763929e-05,
         2.85885980666130812e-04),
        (1.28943695621391310e01, -1.51111514016986312e01, -2.23307578892655734e-01,
         2.96460137564761618e-03, 2.37847173959480950e-03, -2.96589568540237556e-05,
         4.36624404335156298e-05),
        (1.53796971148509165e01, -2.59193146099879641e01, 1.79258772950371181e-01,
         2.68067772490389322e-03, 1.62824170038242295e-03, -9.51592254519715870e-05,
         5.15138902046611451e-05),
    ]  # fmt: skip
    bodies = [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, solar]]
    for x, y, z, vx, vy, vz, m in planets:
        bodies.append([x, y, z, vx * days, vy * days, vz * days, m * solar])
    px = py = pz = 0.0
    for b in bodies:
        px, py, pz = px + b[3] * b[6], py + b[4] * b[6], pz + b[5] * b[6]
    sun = bodies[0]
    sun[3], sun[4], sun[5] = -px / solar, -py / solar, -pz / solar
    pairs = list(itertools.combinations(bodies, 2))
    dt = 0.01
    started = time.process_time()
    for _ in range(steps):
        for b1, b2 in pairs:
            dx, dy, dz = b1[0] - b2[0], b1[1] - b2[1], b1[2] - b2[2]
            d2 = dx * dx + dy * dy + dz * dz
            mag = dt / (d2 * math.sqrt(d2))
            m1, m2 = b1[6] * mag, b2[6] * mag
            b1[3] -= dx * m2
            b1[4] -= dy * m2
            b1[5] -= dz * m2
            b2[3] += dx * m1
            b2[4] += dy * m1
            b2[5] += dz * m1
        for b in bodies:
            b[0] += dt * b[3]
            b[1] += dt * b[4]
            b[2] += dt * b[5]
    return time.process_time() - started


# The node entry points (every tree since the sensor hub, the camera and the controller became
# three console scripts has them).
NODE_MAINS = {
    "sensor_hub": "sats_sensor_hub.node",
    "camera": "sats_pixy.node",
    "controller": "sats_car_ros.controller_node",
}
# Where each of those modules' package lives in a source tree.
NODE_PACKAGES = ("sats_sensor_hub", "sats_pixy", "sats_car_ros")


def baseline_tree(rev: str, folder: Path) -> Path:
    """The source of revision ``rev`` of this repository, unpacked into ``folder``."""
    root = Path(__file__).resolve().parents[1]
    tree = folder / f"baseline-{rev}"
    tree.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(root), "archive", "--format=tar", rev],
                             check=True, capture_output=True).stdout  # fmt: skip
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return tree


def baseline_processes(
    tree: Path, name: str, params: dict[str, dict[str, Any]], log: Any
) -> list[subprocess.Popen[bytes]]:
    """The three nodes of ``tree`` as three processes, each on its own rclpy spin as that tree
    ran them (its ``main``), with this workspace's messages (a field added since is left at
    its default by the old code)."""
    env = dict(os.environ)
    # The layout's executor: a tree from before issue 16 has only that one and ignores the
    # variable; a later tree's nodes default to the EventsExecutor and take it from here (the
    # label said SingleThreadedExecutor for those too, and they ran events).
    env["SATS_EXECUTOR"] = "single"
    paths = [str(tree / pkg) for pkg in NODE_PACKAGES]
    env["PYTHONPATH"] = os.pathsep.join([*paths, env.get("PYTHONPATH", "")])
    procs = []
    for node, module in NODE_MAINS.items():
        argv = [sys.executable, "-c", f"import sys; from {module} import main; sys.exit(main())",
                "--ros-args", "-r", f"__ns:=/{name}"]  # fmt: skip
        for key, value in params[node].items():
            argv += ["-p", f"{key}:={value if not isinstance(value, bool) else str(value).lower()}"]
        procs.append(
            subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=tree)
        )
    return procs


def one_run(station: Station, role: str, layout: str, args: argparse.Namespace) -> dict[str, Any]:
    leader = role == "leader"
    name = f"bcpu{os.getpid() % 1000}{role[0]}{layout[:2]}"
    folder = Path(tempfile.mkdtemp(prefix=f"bench-car-cpu-{name}-"))
    hardware = Hardware(folder, leader)
    params = folder / "nodes.yaml"
    params.write_text(yaml.safe_dump(hardware.node_params(leader)), encoding="utf-8")
    spec = LAYOUTS[layout]
    station.attach(name, leader)
    load_before = os.getloadavg()
    log = (folder / "car.log").open("wb")
    if layout == "baseline":
        procs = baseline_processes(args.baseline_tree, name, hardware.node_params(leader), log)
    else:
        argv = ["sats-launch", "car", name, "--node-params", str(params),
                "--executor", str(spec["executor"])]  # fmt: skip
        if spec["processes"]:
            argv.append("--processes")
        procs = [subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)]
    proc = procs[0]
    try:
        deadline = time.monotonic() + 90.0
        while station.snapshot()[0] < 50:
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                raise RuntimeError(f"{role}/{layout}: no controller_command; see {folder}/car.log")
            time.sleep(0.1)
        time.sleep(args.warmup)
        if layout == "baseline":
            pids = [p.pid for p in procs]
        else:
            pids = children_of(proc.pid) if spec["processes"] else [proc.pid]
        if spec["processes"] and len(pids) != 3:
            raise RuntimeError(f"{role}/{layout}: {len(pids)} node processes, not 3")
        n0, missed0 = station.snapshot()
        cpu0 = sum(cpu_s(p) for p in pids)
        t0 = time.monotonic()
        time.sleep(args.seconds)
        cpu1 = sum(cpu_s(p) for p in pids)
        t1 = time.monotonic()
        n1, missed1 = station.snapshot()
        rss = sum(kib_of(p, "status", "VmRSS") for p in pids) / 1024
        pss = sum(kib_of(p, "smaps_rollup", "Pss") for p in pids) / 1024
        if any(p.poll() is not None for p in procs):
            raise RuntimeError(f"{role}/{layout}: the car stopped; see {folder}/car.log")
        with station.lock:
            stamps = station.stamps[n0:n1]
        row: dict[str, Any] = {
            "role": role,
            "layout": layout,
            "label": spec["label"],
            "processes": len(pids),
            "cpu_s_per_s": round((cpu1 - cpu0) / (t1 - t0), 4),
            "rss_mb": round(rss, 1),
            "pss_mb": round(pss, 1),
            "ticks": len(stamps),
            **period_figures(stamps),
            "missed_ticks": None if missed0 is None or missed1 is None else missed1 - missed0,
            "load_before": [round(v, 2) for v in load_before],
            "load_after": [round(v, 2) for v in os.getloadavg()],
        }
        return row
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()
        hardware.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="measured window, s")
    parser.add_argument("--warmup", type=float, default=8.0, help="s after the first ticks")
    parser.add_argument("--reps", type=int, default=1, help="runs of each layout, interleaved")
    parser.add_argument("--roles", default="follower,leader")
    parser.add_argument(
        "--only", default="", help="only these layouts (comma separated: for profiling; no ratio)"
    )
    parser.add_argument(
        "--baseline",
        metavar="REV",
        default="",
        help="also run REV's three node processes (git archive of this repository), e.g. "
        "2c521b9, the tree issue 16 measured",
    )
    parser.add_argument("--json", action="store_true", help="only the summary, as JSON")
    parser.add_argument(
        "--bbb",
        action="store_true",
        help="also time the N-body reference (about a minute) and give the figures in "
        "BeagleBone Black cores (README, 'The car budget')",
    )
    args = parser.parse_args()
    roles = [r for r in args.roles.split(",") if r]
    if not roles or set(roles) - {"follower", "leader"}:
        parser.error("--roles: follower and/or leader")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randrange(100, 200)))
    layouts = tuple(k for k in LAYOUTS if k != "baseline" or args.baseline)
    if args.only:
        layouts = tuple(k for k in layouts if k in args.only.split(","))
    scratch = tempfile.TemporaryDirectory(prefix="bench-car-cpu-")
    if args.baseline:
        try:
            args.baseline_tree = baseline_tree(args.baseline, Path(scratch.name))
        except subprocess.CalledProcessError as err:
            print(f"bench_car_cpu: --baseline {args.baseline}: {err.stderr.decode().strip()}",
                  file=sys.stderr)  # fmt: skip
            return 1
    rclpy.init()
    node = rclpy.create_node("bench_car_cpu_station")
    station = Station(node)
    executor = make_executor("events")
    executor.add_node(node)
    done = threading.Event()
    spinner = threading.Thread(target=spin, args=(executor,), kwargs={"until": done.is_set},
                               daemon=True)  # fmt: skip
    spinner.start()
    rows: list[dict[str, Any]] = []
    print(f"bench_car_cpu: load average {os.getloadavg()} at the start, "
          f"{os.cpu_count()} cores", flush=True)  # fmt: skip
    try:
        for role in roles:
            for _ in range(args.reps):
                for layout in layouts:
                    rows.append(one_run(station, role, layout, args))
                    if not args.json:
                        print(json.dumps(rows[-1]), flush=True)
    except RuntimeError as err:
        print(f"bench_car_cpu: {err}", file=sys.stderr)
        return 1
    finally:
        done.set()
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.try_shutdown()

    def med(role: str, layout: str, key: str) -> float:
        values = [r[key] for r in rows if r["role"] == role and r["layout"] == layout]
        values = [v for v in values if v is not None]
        return round(statistics.median(values), 4) if values else float("nan")

    summary: dict[str, Any] = {"reps": args.reps, "seconds": args.seconds}
    for role in roles:
        before, now = med(role, "before", "cpu_s_per_s"), med(role, "now", "cpu_s_per_s")
        keys = ("cpu_s_per_s", "rss_mb", "pss_mb", "period_err_p99_ms", "period_err_max_ms",
                "missed_ticks", "missed_from_stamps")  # fmt: skip
        summary[role] = {
            layout: {key: med(role, layout, key) for key in keys} for layout in layouts
        }
        summary[role]["ratio"] = round(before / now, 2) if before > 0 and now > 0 else None
        if "baseline" in layouts:
            base = med(role, "baseline", "cpu_s_per_s")
            summary[role]["ratio_baseline"] = round(base / now, 2) if base > 0 and now > 0 else None
    f = summary.get("follower")
    goal = None
    if f is not None and "now" in layouts and ({"baseline", "before"} & set(layouts)):
        # The "4x less than today": against the tree it measured when one is given.
        against = "ratio_baseline" if "baseline" in layouts else "ratio"
        goal = bool(f["now"]["cpu_s_per_s"] <= GOAL_CPU_S_PER_S and (f[against] or 0) >= GOAL_RATIO)
        summary["goal"] = {"cpu_s_per_s_max": GOAL_CPU_S_PER_S, "ratio_min": GOAL_RATIO,
                           "against": args.baseline or "before", "met": goal}  # fmt: skip
    summary["load_end"] = [round(v, 2) for v in os.getloadavg()]
    if args.bbb:
        here = nbody_seconds()
        # One BBB core does what this fraction of one of this machine's cores does.
        bbb = here / (RPI4_NBODY_S * A72_OVER_A8)
        summary["bbb"] = {
            "nbody_s_here": round(here, 1),
            "nbody_s_rpi4": RPI4_NBODY_S,
            "a72_over_a8": round(A72_OVER_A8, 2),
            "this_core_in_bbb_cores": round(1 / bbb, 1),
            **{
                f"{role}_now_bbb_core_share": round(summary[role]["now"]["cpu_s_per_s"] / bbb, 2)
                for role in roles
            },
            **{
                f"{role}_before_bbb_core_share": round(
                    summary[role]["before"]["cpu_s_per_s"] / bbb, 2
                )
                for role in roles
            },
        }
    if not args.json:
        print()
        print("| role | layout | CPU-s/s | RSS MB | PSS MB | period err p99 ms | "
              "max ms | missed ticks |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|")
        for role in roles:
            for layout in layouts:
                r = summary[role][layout]
                print(f"| {role} | {LAYOUTS[layout]['label']} | {r['cpu_s_per_s']:.3f} | "
                      f"{r['rss_mb']:.1f} | {r['pss_mb']:.1f} | {r['period_err_p99_ms']:.2f} | "
                      f"{r['period_err_max_ms']:.2f} | {r['missed_ticks']} |")  # fmt: skip
            if summary[role]["ratio"] is not None:
                print(f"| {role} | before / now | {summary[role]['ratio']}x | | | | | |")
            if summary[role].get("ratio_baseline") is not None:
                print(f"| {role} | {args.baseline} / now | {summary[role]['ratio_baseline']}x "
                      "| | | | | |")  # fmt: skip
        print()
    print(json.dumps(summary), flush=True)
    if goal is False:
        print(
            f"bench_car_cpu: goal NOT met: the follower needs <= {GOAL_CPU_S_PER_S} CPU-s/s "
            f"and >= {GOAL_RATIO}x less than {args.baseline or 'before'}",
            file=sys.stderr,
        )
        return 1
    if goal is None:
        print("bench_car_cpu: goal not judged (needs the follower, now, and before or --baseline)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
