"""Simulator benchmark: fast-mode speed and the SIL's CPU. Prints figures, asserts nothing.

    source env.sh && python bench/bench_sim.py [--seconds 60] [--sil-seconds 30] [--no-sil]
        [--baseline REV] [--instructions]

Fast mode: simulated seconds per wall second for 2 and 10 cars (goals: >= 200x real time for
2, >= 50x for 10), and per CPU second of the run, the best of ``--rounds`` runs, each in its own
process. ``--baseline REV`` also times the fast mode of git revision REV (its Python packages,
unpacked into a temporary folder and put first on the path), interleaved run by run with this
tree's, so both see the same load. ``--instructions`` adds each side's instructions per tick
under callgrind, a figure the load does not change. SIL: total CPU time of the simulator and
every node process for a 2-car run, as a share of one core over the run's wall time
(`sats-sim run --no-web`), and per simulated second: the SIL runs on simulated time as fast as
the machine allows, so the share is what it could get, and the CPU per simulated second is its
cost (`bench_sil_load.py`: 2 to 10 cars, with load).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import sats_pixy.virtual
import sats_sim.fast
from sats_sim.fast import Scenario, run_fast

ROOT = Path(__file__).resolve().parent.parent
# The repository folders of the Python packages fast mode imports.
PACKAGES = ("sim", "sats_car_ros", "sats_pixy", "sats_sensor_hub")
CARS = (2, 10)
TICKS_PER_S = 50  # the controller rate fast mode steps at


def fast_speed(cars: int, seconds: float) -> tuple[float, float]:
    """Simulated seconds per wall second and per CPU second of one fast-mode run (no ROS)."""
    started, cpu = time.perf_counter(), time.process_time()
    run_fast(Scenario(cars=cars, duration_s=seconds))
    return seconds / (time.perf_counter() - started), seconds / (time.process_time() - cpu)


def unpack(rev: str, into: Path) -> list[str]:
    """REV's packages into ``into``; the folders to put first on PYTHONPATH."""
    data = subprocess.run(
        ["git", "archive", "--format=tar", rev, *PACKAGES],
        cwd=ROOT,
        check=True,
        capture_output=True,
    ).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    return [str(into / p) for p in PACKAGES]


def timed_run(cars: int, seconds: float, path: list[str] | None) -> tuple[float, float]:
    """One fast-mode run in a fresh interpreter: this tree's, or the one on ``path``."""
    env = dict(os.environ)
    if path:
        env["PYTHONPATH"] = os.pathsep.join([*path, env.get("PYTHONPATH", "")])
    out = subprocess.run(
        [sys.executable, __file__, "--worker", str(cars), str(seconds)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    result = json.loads(out.splitlines()[-1])
    if path:
        # The baseline must really be the other revision's code, not this tree's.
        assert all(p.startswith(tuple(path)) for p in result["modules"]), result["modules"]
    return float(result["speed"]), float(result["cpu_speed"])


def instructions_per_tick(cars: int, path: list[str] | None) -> int:
    """Instructions per controller tick (callgrind, which the machine's load does not change):
    the difference of a 14 s and a 4 s run, so start-up and the first seconds cancel out.
    One hash seed and one BLAS thread: string hashes and a spinning BLAS thread otherwise move
    the count by a few per cent from run to run."""
    env = {**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"}
    if path:
        env["PYTHONPATH"] = os.pathsep.join([*path, env.get("PYTHONPATH", "")])
    counts = []
    with tempfile.TemporaryDirectory() as tmp:
        for seconds in (4.0, 14.0):
            err = subprocess.run(
                ["valgrind", "--tool=callgrind", "--trace-children=yes",
                 f"--callgrind-out-file={tmp}/out.%p",
                 sys.executable, __file__, "--worker", str(cars), str(seconds)],
                env=env, check=True, capture_output=True, text=True,
            ).stderr  # fmt: skip
            counts.append(int(re.findall(r"Collected : (\d+)", err)[-1]))
    return round((counts[1] - counts[0]) / (10.0 * TICKS_PER_S))


def sil_cpu(seconds: float) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as out:
        started = time.monotonic()
        subprocess.run(
            ["sats-sim", "run", "--cars", "2", "--duration", str(seconds), "--no-web",
             "--out", out],
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        wall = time.monotonic() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall


def worker(cars: int, seconds: float) -> None:
    speed, cpu_speed = fast_speed(cars, seconds)
    modules = [sats_sim.fast.__file__, sats_pixy.virtual.__file__]
    print(json.dumps({"speed": speed, "cpu_speed": cpu_speed, "modules": modules}))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated fast-mode time")
    parser.add_argument("--rounds", type=int, default=3, help="runs of each, the best counts")
    parser.add_argument("--baseline", metavar="REV", help="also time git revision REV")
    parser.add_argument("--sil-seconds", type=float, default=30.0, help="SIL driving time")
    parser.add_argument("--no-sil", action="store_true")
    parser.add_argument(
        "--instructions",
        action="store_true",
        help="also count instructions per tick under callgrind (slow: minutes)",
    )
    parser.add_argument("--worker", nargs=2, metavar=("CARS", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(int(args.worker[0]), float(args.worker[1]))
        return 0
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start")
    with tempfile.TemporaryDirectory() as tmp:
        sides: dict[str, list[str] | None] = {"this tree": None}
        if args.baseline:
            sides[f"baseline {args.baseline}"] = unpack(args.baseline, Path(tmp))
        best: dict[tuple[str, int], tuple[float, float]] = {}
        runs: dict[tuple[str, int], list[float]] = {}
        for k in range(args.rounds):
            for cars in CARS:
                # This machine's speed drifts within a call (it was seen rising by a third over
                # a few minutes): the order alternates round by round (A B, B A, ...), and the
                # ratio is also taken round by round, so a drift favours neither side.
                order = list(sides.items())
                for name, path in order if k % 2 == 0 else order[::-1]:
                    wall, cpu = timed_run(cars, args.seconds, path)
                    old_wall, old_cpu = best.get((name, cars), (0.0, 0.0))
                    best[name, cars] = (max(old_wall, wall), max(old_cpu, cpu))
                    runs.setdefault((name, cars), []).append(cpu)
    print(f"fast mode, best of {args.rounds} runs of {args.seconds:.0f} s simulated:")
    for cars in CARS:
        for name in sides:
            wall, cpu = best[name, cars]
            line = f"  {cars:2d} cars, {name}: {wall:6.1f}x real time"
            if args.baseline and name == "this tree":
                base_wall, base_cpu = best[f"baseline {args.baseline}", cars]
                line += f" ({wall / base_wall:.2f} times the baseline; per CPU-s "
                line += f"{cpu / base_cpu:.2f} times"
                pairs = sorted(
                    a / b
                    for a, b in zip(
                        runs["this tree", cars],
                        runs[f"baseline {args.baseline}", cars],
                        strict=True,
                    )
                )
                line += f"; round by round {pairs[0]:.2f} to {pairs[-1]:.2f}, median "
                line += f"{pairs[len(pairs) // 2]:.2f})"
            # Simulated seconds per CPU second: less at the mercy of the other work on the
            # machine than the wall clock (it still shares caches and cores with it).
            print(line + f", {cpu:6.1f} simulated s per CPU-s")
    print(f"load average {os.getloadavg()[0]:.1f} at the end of fast mode")
    if args.instructions:
        if shutil.which("valgrind") is None:
            print("instructions: valgrind is not installed", file=sys.stderr)
            return 1
        with tempfile.TemporaryDirectory() as tmp:
            if args.baseline:
                sides[f"baseline {args.baseline}"] = unpack(args.baseline, Path(tmp))
            print("instructions per tick (callgrind, 4 s to 14 s simulated):")
            for cars in CARS:
                for name, path in sides.items():
                    count = instructions_per_tick(cars, path)
                    print(f"  {cars:2d} cars, {name}: {count / 1000:7.0f} k")
    if not args.no_sil:
        cpu, wall = sil_cpu(args.sil_seconds)
        print(
            f"SIL, 2 cars, {args.sil_seconds:.0f} s driving: {cpu:.1f} CPU-s over {wall:.1f} s "
            f"wall = {100 * cpu / wall:.0f}% of one core, {cpu / args.sil_seconds:.2f} CPU-s per "
            "simulated s (start-up and report included)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
