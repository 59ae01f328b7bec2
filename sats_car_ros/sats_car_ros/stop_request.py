"""SIGINT and SIGTERM as a flag, turned into ``KeyboardInterrupt`` at a safe point of a spin.

Why: with rclpy's own handler Python raises ``KeyboardInterrupt`` between any two bytecodes,
also while pybind11 converts a message for an rclpy callback. That surfaces from the spin as
``RuntimeError: Unable to convert call argument '0' to Python object``, skips the node's clean
exit and makes its exit code 1 (seen from ``sats-sensor-hub`` and ``sats-camera`` on SIGINT,
and from ``sats-characterize`` before it had this). Here the handler only records the signal,
and ``spin`` raises it between two ``spin_once`` calls, where nothing is half done.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any

POLL_S = 0.1  # the longest a signal waits for the spin to notice it


class StopRequest:
    """A SIGINT/SIGTERM handler that records the signal; ``check()`` raises it."""

    def __init__(self) -> None:
        self.requested = False
        # Set by a spin that can end at once on a request (the events executor's), else None.
        self.on_request: Callable[[], None] | None = None

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True
        if self.on_request is not None:
            self.on_request()

    def check(self) -> None:
        if self.requested:
            raise KeyboardInterrupt

    def install(self) -> StopRequest:
        """Handle SIGINT and SIGTERM from now on (in the main thread)."""
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)
        return self


def init(args: Sequence[str] | None = None) -> StopRequest:
    """``rclpy.init`` without rclpy's signal handlers, and a ``StopRequest`` in their place."""
    import rclpy  # noqa: PLC0415
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415

    rclpy.init(
        args=None if args is None else list(args), signal_handler_options=SignalHandlerOptions.NO
    )
    return StopRequest().install()


def spin(executor: Any, stop: StopRequest, poll_s: float = POLL_S) -> None:
    """``executor.spin()`` that ends with ``KeyboardInterrupt`` on a signal (see above), and
    returns when the executor's context shuts down."""
    while executor.context.ok():
        stop.check()
        executor.spin_once(timeout_sec=poll_s)
    stop.check()
