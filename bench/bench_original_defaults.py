"""What the original's defaults do to the simulated platoon, beside the port's former ones.

Fast mode (no wall clock: the figures do not depend on the machine's load), one lap of the
recorded track at 2 m/s unless said otherwise, seeds 1-5; prints one table per question:

* the track: the leader's path error on the recorded path.csv and on the generated stadium;
* the EKF: ``ekf_variant`` original vs exact, followers' gap after the start and over the lap,
  starting at the standstill spacing (0.5 m, the simulators' start) and at 1.0 m;
* the steering split: ``wheelbase_coefficient`` 1 (the original code) vs 2 (eq. 6.4, what the
  simulated car needs), the leader's path error;
* the wheel gains: the original's running 0.03/0.01/0.0025 vs params0.yaml's, the speed
  reached after 60 s of a 2 m/s command.

    python bench/bench_original_defaults.py [--seeds 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections.abc import Mapping
from typing import Any

import numpy as np

from sats_car_ros.track import load_track
from sats_sim.fast import FOLLOWER_VALUES, LEADER_VALUES, START_GAP_M, FastSim, Scenario

LAP_S = load_track("recorded").length_m / 2.0


def run(
    seed: int,
    values: Mapping[str, Any],
    track: str = "recorded",
    cars: int = 3,
    duration_s: float = LAP_S,
    initial_gap_m: float = START_GAP_M,
) -> dict[str, Any]:
    sc = Scenario(
        cars=cars,
        initial_gap_m=initial_gap_m,
        duration_s=duration_s,
        seed=seed,
        track_file=track,
        leader_values={**LEADER_VALUES, **values},
        follower_values={**FOLLOWER_VALUES, **values},
    )
    result = FastSim(sc).run()
    s = result.summary(settle_s=10.0)
    start = result.summary(settle_s=0.0)
    speeds = [float(np.mean(t.arrays()["speed"][-20:])) for t in result.traces]
    return {
        "leader_path_error_max_m": s["leader_path_error_max_m"],
        "gap_min_m": s.get("follower_distance_min_m"),
        "gap_max_m": s.get("follower_distance_max_m"),
        "gap_min_from_start_m": start.get("follower_distance_min_m"),
        "collisions": start["collisions"],
        "final_speed_mps": speeds,
    }


def spread(values: list[float]) -> str:
    return f"{statistics.mean(values):.2f} [{min(values):.2f}-{max(values):.2f}]"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    seeds = range(1, args.seeds + 1)
    out: dict[str, Any] = {}

    rows = {}
    for track in ("recorded", "stadium"):
        r = [run(s, {}, track) for s in seeds]
        rows[track] = [x["leader_path_error_max_m"] for x in r]
    out["track"] = rows
    print("leader path error max (m), one lap, 3 cars, mean [min-max] over seeds")
    for k, v in rows.items():
        print(f"  {k:9s} {spread(v)}")

    rows = {}
    for variant, gap in [(v, g) for g in (START_GAP_M, 1.0) for v in ("original", "exact")]:
        r = [run(s, {"ekf_variant": variant}, initial_gap_m=gap) for s in seeds]
        rows[f"{variant}, start {gap} m"] = {
            "gap_min_from_start_m": [x["gap_min_from_start_m"] for x in r],
            "gap_min_m": [x["gap_min_m"] for x in r],
            "gap_max_m": [x["gap_max_m"] for x in r],
            "collisions": [x["collisions"] for x in r],
        }
    out["ekf"] = rows
    print("followers' gap (m): from the start / after 10 s, min and max; collisions")
    for k, v in rows.items():
        print(
            f"  {k:20s} start min {spread(v['gap_min_from_start_m'])}  settled "
            f"{spread(v['gap_min_m'])} .. {spread(v['gap_max_m'])}  collisions "
            f"{sum(v['collisions'])}, seeds with a follower below 1 m after 10 s: "
            f"{sum(g < 1.0 for g in v['gap_min_m'])}"
        )

    rows = {}
    for coefficient in (1.0, 2.0):
        r = [run(s, {"wheelbase_coefficient": coefficient}) for s in seeds]
        rows[str(coefficient)] = [x["leader_path_error_max_m"] for x in r]
    out["steering"] = rows
    print("leader path error max (m) by wheelbase_coefficient (the simulated car turns as if 2x)")
    for k, v in rows.items():
        print(f"  {k:9s} {spread(v)}")

    rows = {}
    gains = {
        "0.03/0.01/0.0025": {"ll_kp": 0.03, "ll_ki": 0.01, "ll_kd": 0.0025},
        "1.35/6.25/0.0008": {"ll_kp": 1.35, "ll_ki": 6.25, "ll_kd": 0.0008},
    }
    for name, values in gains.items():
        r = run(1, values, cars=1, duration_s=60.0)
        rows[name] = r["final_speed_mps"][0]
    out["wheel_gains"] = rows
    print("leader speed after 60 s of a 2 m/s command (m/s), by wheel gains")
    for k, v in rows.items():
        print(f"  {k:17s} {v:.2f}")
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
