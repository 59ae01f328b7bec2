"""The main job on simulated time: the same lap for 2 to 10 cars, and the same with load.

    source env.sh && python bench/bench_sil_load.py [--cars 2,3,5,10] [--loaded 3]
                                                    [--burners 2] [--duration S] [--out DIR]

For each ``--cars`` count it runs ``sats-sim run --cars N --no-web`` (one lap at 2 m/s by
default, every car's three real nodes in one process, the world in lockstep with them) and prints
what the run's own summary says: ok, alarms, the leader's path error, the followers' distance
range, the real-time factor reached and the wall time, with the load average before and
after (the machine is shared: the factors depend on it, the figures must not). Then the
``--loaded`` count once more with ``--burners`` CPU-burning processes beside it (same
priority), and the differences of its figures from the unloaded run of that count.

Tolerance of "the same figures": 1 mm (``TOLERANCE_M``). On simulated time in lockstep the
figures do not depend on the load at all (the runs here agree to the last digit); the
tolerance only allows for a report sample at the edge of the settling window.

It exits non-zero when a run is not ok, a figure leaves the 2-car run's bounds (those of
``tests/sim/test_sil.py``: leader path error <= 1 m, follower distance 0.5-3 m) or the loaded
run differs by more than the tolerance; otherwise it only prints figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

FIGURES = ("leader_path_error_max_m", "follower_distance_min_m", "follower_distance_max_m")
TOLERANCE_M = 0.001
LEADER_MAX_M = 1.0
BAND_M = (0.5, 3.0)


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"{one:.1f}/{five:.1f}"


def run(cars: int, out: Path, duration: float | None, burners: int = 0) -> dict[str, Any]:
    args = ["sats-sim", "run", "--cars", str(cars), "--no-web", "--out", str(out)]
    if duration:
        args += ["--duration", str(duration)]
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(burners)]
    before = load()
    t0 = time.monotonic()
    try:
        proc = subprocess.run(args, check=False, capture_output=True, text=True, timeout=7200)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    out.mkdir(parents=True, exist_ok=True)
    (out / "run.log").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    summary: dict[str, Any] = json.loads(lines[-1]) if lines else {"ok": False}
    if not lines:
        summary["problems"] = [f"no summary (exit {proc.returncode}): {proc.stderr[-500:]}"]
    summary.update({"load_before": before, "load_after": load(), "wall_s": time.monotonic() - t0})
    summary["exit_code"] = proc.returncode
    return summary


def row(label: str, s: dict[str, Any]) -> str:
    def f(key: str) -> str:
        v = s.get(key)
        return "–" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v)

    return (
        f"| {label} | {'yes' if s.get('ok') else 'NO'} | {f('alarms')} "
        f"| {f('leader_path_error_max_m')} | {f('follower_distance_min_m')} "
        f"| {f('follower_distance_max_m')} | {f('real_time_factor')} "
        f"| {s.get('sim_time_s', 0):.0f} | {s['wall_s']:.0f} "
        f"| {s['load_before']} → {s['load_after']} |"
    )


def within_bounds(s: dict[str, Any]) -> bool:
    lead = s.get("leader_path_error_max_m")
    lo, hi = s.get("follower_distance_min_m"), s.get("follower_distance_max_m")
    return (
        lead is not None
        and lead <= LEADER_MAX_M
        and lo is not None
        and hi is not None
        and BAND_M[0] <= lo <= hi <= BAND_M[1]
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cars", default="2,3,5,10", help="car counts, comma separated")
    p.add_argument("--loaded", type=int, default=3, help="car count run again under load")
    p.add_argument("--burners", type=int, default=2, help="CPU-burning processes beside it")
    p.add_argument("--duration", type=float, help="simulated seconds (default: one lap)")
    p.add_argument("--out", help="folder for the runs (default: a temporary one)")
    p.add_argument("--json", action="store_true", help="also print every summary as JSON")
    args = p.parse_args()
    if "ROS_DOMAIN_ID" not in os.environ:  # one of the suite's own domain locks
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
        from conftest import reserve_domain  # noqa: PLC0415

        os.environ["ROS_DOMAIN_ID"] = str(reserve_domain())
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out = Path(args.out or tempfile.mkdtemp(prefix="sats-bench-sil-"))
    counts = [int(c) for c in args.cars.split(",") if c]
    print(f"machine: {os.cpu_count()} cores, shared; ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}")
    print(
        "| cars | ok | alarms | leader path error max (m) | follower distance min (m) "
        "| follower distance max (m) | real-time factor | simulated s | wall s "
        "| load avg 1/5 min before → after |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|", flush=True)
    results: dict[str, dict[str, Any]] = {}
    failed = False
    for n in counts:
        s = run(n, out / f"cars{n}", args.duration)
        results[str(n)] = s
        print(row(str(n), s), flush=True)
        if not (s.get("ok") and within_bounds(s)):
            failed = True
            print(f"  NOT OK: {s.get('problems')}", flush=True)
    if args.loaded:
        s = run(args.loaded, out / f"cars{args.loaded}-loaded", args.duration, args.burners)
        results[f"{args.loaded}-loaded"] = s
        print(row(f"{args.loaded} + {args.burners} burners", s), flush=True)
        base = results.get(str(args.loaded)) or run(args.loaded, out / "base", args.duration)
        diffs = {
            k: (s[k] - base[k]) if s.get(k) is not None and base.get(k) is not None else None
            for k in FIGURES
        }
        print(
            f"loaded - unloaded ({args.loaded} cars): "
            + ", ".join(f"{k} {d:+.6f} m" if d is not None else f"{k} –" for k, d in diffs.items())
            + f" (tolerance {TOLERANCE_M * 1000:g} mm)"
        )
        if not s.get("ok") or any(d is None or abs(d) > TOLERANCE_M for d in diffs.values()):
            failed = True
            print(f"  NOT the same: {s.get('problems')}", flush=True)
    if args.json:
        print(json.dumps(results))
    print(f"runs in {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
