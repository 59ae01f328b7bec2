"""`sats-camera -p source:=opencv` on a Python without OpenCV (a car-role set-up has none): one
line saying what is missing and how to get it, exit 2; no traceback, no half-started node.

OpenCV is made unimportable in the child process only (``sys.modules['cv2'] = None``, which
makes ``import cv2`` raise ImportError as a missing package does), so the test holds whether or
not this venv has it; the same child with OpenCV importable is the control."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.dds

CHILD = """
import sys
if sys.argv[1] == "hide":
    sys.modules["cv2"] = None  # `import cv2` now raises ImportError
sys.argv = ["sats-camera", "--ros-args", "-r", "__ns:=/bbcv", "-p", "source:=opencv",
            "-p", "opencv.device:=/nonexistent/video0"]
from sats_pixy.node import main
sys.exit(main())
"""


def run_camera(mode: str, timeout_s: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", CHILD, mode], capture_output=True, text=True, timeout=timeout_s
    )


def test_opencv_source_without_opencv_says_what_is_missing() -> None:
    proc = run_camera("hide", 60)
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.strip()]
    assert proc.returncode == 2, (proc.returncode, lines)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, lines
    assert lines[0].startswith("sats-camera: error: source:=opencv needs OpenCV"), lines
    assert "opencv-python-headless" in lines[0] and "source:=pixy" in lines[0]


def test_with_opencv_importable_the_same_node_starts() -> None:
    """The control: the error above is about OpenCV, not about the rest of the command."""
    pytest.importorskip("cv2")
    try:
        proc = run_camera("keep", 8)
    except subprocess.TimeoutExpired:
        return  # still running: it started (its device is missing, which it retries)
    pytest.fail(f"the camera ended: {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
