"""A test's ``sats-sim run``: its summary (the last JSON line), or a failure with its output."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any


def run_sil(
    out: Path, *extra: str, duration_s: float = 30.0, prefix: tuple[str, ...] = ()
) -> dict[str, Any]:
    """2 cars for ``duration_s`` of simulated time, no web page, into ``out``."""
    proc = subprocess.run(
        [*prefix, "sats-sim", "run", "--cars", "2", "--duration", str(duration_s), "--no-web",
         "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=600,
    )  # fmt: skip
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert proc.returncode == 0 and lines, f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    summary: dict[str, Any] = json.loads(lines[-1])
    return summary
