"""The car's executor: one per process, rclpy's events executor unless asked otherwise.

Why: rclpy's ``SingleThreadedExecutor`` rebuilds its wait set around every callback it runs,
in Python; at a car's rates (50 Hz sensor frames, 50 Hz camera frames, the 50 Hz tick and its
publications) that was most of a car's CPU (issue 16: 61 % of the controller's time in
``wait_for_ready_callbacks``, 8 % in the tick). ``rclpy.experimental.EventsExecutor`` (in
Jazzy's rclpy since 7.1.4) takes each event from the middleware's callback into a C++ queue
and runs the Python callback from there: the same callbacks, one at a time, in one thread.

Two limits of the pinned rclpy (7.1.6), both measured (``tests/car/test_car_runtime.py``):

- ``EventsExecutor.spin()`` (no deadline) never dispatches a timer (a 50 Hz steady timer:
  0 calls in 20 s) and starves the process's other Python threads (a thread that sleeps
  0.05 s does not wake again), while burning CPU; with a deadline it works. So ``spin`` below
  spins it in deadline slices (``spin_until_future_complete`` on a future that never
  completes, ``SPIN_SLICE_S`` at a time): timers at their rate, other threads unharmed, a
  shutdown ends it at once. That, with the guard condition below, is why a plain switch to
  the EventsExecutor made the SIL's nodes fail to come up: the controller's PWM watchdog
  thread, the hub's and the camera's reader threads never ran again.
- Guard conditions (``Node.create_guard_condition``): "Guard conditions not supported",
  raised from the spin as soon as a node with one is added; so no node of the car has one
  (the camera's reader thread publishes its frames itself, as the hub's does).

Timers on simulated time work: it re-checks a ROS-time clock's timers on every ``/clock``
jump.

``SATS_EXECUTOR`` (``events``, the default, or ``single``) chooses for every node process of
the car and for ``sats-launch car``; the benchmark and ``sats-sim run --processes`` set it to
``single`` for the three-process layout of before, which they compare with.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

EXECUTOR_ENV = "SATS_EXECUTOR"
EXECUTORS = ("events", "single")
DEFAULT_EXECUTOR = "events"
SPIN_SLICE_S = 3600.0  # one deadline an hour: a restart of the events queue, nothing else


def executor_kind(kind: str | None = None) -> str:
    """``kind``, else ``$SATS_EXECUTOR``, else the default; a name not in EXECUTORS raises."""
    value = (kind or os.environ.get(EXECUTOR_ENV) or DEFAULT_EXECUTOR).strip().lower()
    if value not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={value!r}: expected one of {', '.join(EXECUTORS)}")
    return value


def make_executor(kind: str | None = None, context: Any = None) -> Any:
    """An executor of ``executor_kind(kind)`` for ``context`` (default: rclpy's)."""
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415

    if executor_kind(kind) == "single":
        return SingleThreadedExecutor(context=context)
    try:
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415
    except ImportError:  # an rclpy older than Jazzy 7.1.4: the wait-set executor still works
        print(
            "sats: rclpy has no EventsExecutor here; using SingleThreadedExecutor "
            "(more CPU per message)",
            file=sys.stderr,
        )
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def node_executor(prog: str) -> Any | None:
    """A node process's executor (``make_executor()``), or None after saying why on stderr
    (a ``$SATS_EXECUTOR`` it does not know) and shutting rclpy down: the caller exits 2."""
    try:
        return make_executor()
    except ValueError as err:
        import rclpy  # noqa: PLC0415

        print(f"{prog}: error: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return None


def is_events(executor: Any) -> bool:
    return type(executor).__name__ == "EventsExecutor"


def spin(
    executor: Any,
    context: Any = None,
    until: Callable[[], bool] | None = None,
    stop: Any = None,
) -> None:
    """``executor.spin()``, for an EventsExecutor in deadline slices (module docstring).

    Returns, or raises rclpy's ``ExternalShutdownException``, once ``context`` (default:
    rclpy's) has shut down; returns when the executor is shut down and ``until()`` holds
    (for an executor spun in a thread of its own, which its owner shuts down). With ``stop``
    (a ``sats_car_ros.stop_request.StopRequest``), a signal ends it with ``KeyboardInterrupt``
    after the callback it came in (or within ``stop_request.POLL_S`` when none runs), never
    inside a callback.
    """
    import rclpy  # noqa: PLC0415
    from rclpy.task import Future  # noqa: PLC0415

    from sats_car_ros.stop_request import POLL_S  # noqa: PLC0415

    context = context or rclpy.get_default_context()
    events = is_events(executor)
    if not events and stop is None:
        executor.spin()
        return
    slice_s = POLL_S if stop is not None else SPIN_SLICE_S
    never = Future()
    if stop is not None and events:
        # The handler completes the slice's future, which stops the events queue after the
        # callback it interrupted: the spin ends there, as the wait-set executor's does. The
        # slices still bound the wait when no callback runs (Python's handler only runs when
        # the main thread is back in Python).
        stop.on_request = lambda: None if never.done() else never.set_result(True)
    try:
        _spin_slices(executor, context, never, events, slice_s, until, stop)
    finally:
        if stop is not None:
            stop.on_request = None


def _spin_slices(
    executor: Any,
    context: Any,
    never: Any,
    events: bool,
    slice_s: float,
    until: Callable[[], bool] | None,
    stop: Any,
) -> None:
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415

    while context.ok():
        if stop is not None:
            stop.check()
        if until is not None and until():
            return
        if events:
            executor.spin_until_future_complete(never, timeout_sec=slice_s)
        else:
            executor.spin_once(timeout_sec=slice_s)
    if stop is not None:
        stop.check()
    raise ExternalShutdownException()


def one_line(err: BaseException) -> str:
    """An error's message on one line (a multi-line YAML or rclpy message joined)."""
    return " ".join(str(err).split()) or type(err).__name__


def run_nodes(
    prog: str,
    factories: Sequence[Callable[[], Any]],
    *,
    args: Sequence[str] | None = None,
    refuse: Callable[[BaseException], str | None] = lambda _: None,
    executor: str | None = None,
    before_spin: Callable[[Any], None] | None = None,
) -> int:
    """A node process's life, one place for every node of the car (and ``sats-launch car``'s
    three in one): rclpy up with the safe stop (``stop_request``), one executor
    (``make_executor(executor)``), a node from each of ``factories`` in order, spun until a
    signal or a shutdown; then each node's ``close()`` where it has one, in order (the
    controller first: neutral PWM before anything else goes away), the executor (its
    callbacks go before the nodes' entities), the nodes in reverse order, rclpy. Returns the
    exit code.

    ``refuse(err)``: the line (after ``prog: ``) for an error that means "this configuration
    cannot run", raised while the nodes are made: said on stderr, exit code 2, and the nodes
    made before it closed as above. An executor ``$SATS_EXECUTOR`` does not know:
    the same. Any other error from a callback: ``prog: error: Type: message``, exit code 1.
    ``before_spin`` sees the executor once the nodes are on it.
    """
    import rclpy  # noqa: PLC0415
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415

    from sats_car_ros import stop_request  # noqa: PLC0415

    stop = stop_request.init(args)
    nodes: list[Any] = []
    spinner: Any = None
    code = 0
    try:
        try:
            spinner = make_executor(executor)
        except ValueError as err:  # a $SATS_EXECUTOR it does not know
            print(f"{prog}: error: {err}", file=sys.stderr)
            return 2
        try:
            for factory in factories:
                nodes.append(factory())
        except Exception as err:
            line = refuse(err)
            if line is None:
                raise
            print(f"{prog}: {line}", file=sys.stderr)
            return 2
        for node in nodes:
            spinner.add_node(node)
        if before_spin is not None:
            before_spin(spinner)
        spin(spinner, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as err:
        if rclpy.ok():
            # (A signal's shutdown can race the executor's wait: rclpy raises RCLError then,
            # not ExternalShutdownException, and that is a normal stop.)
            print(f"{prog}: error: {type(err).__name__}: {err}", file=sys.stderr)
            code = 1
    finally:
        for node in nodes:
            close = getattr(node, "close", None)
            if close is not None:
                close()
        if spinner is not None:
            spinner.shutdown(timeout_sec=1.0)
        for node in reversed(nodes):
            with contextlib.suppress(Exception):
                node.destroy_node()
        rclpy.try_shutdown()
    return code
