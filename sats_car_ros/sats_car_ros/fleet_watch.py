"""What the station watches of each car besides its status: where it is, and what it runs.

``FleetWatch`` rides on the master node (``MasterNode.watch``) and, for every car the master
has discovered, subscribes to its ``gps`` (the GPS/INS fixes) and its ``sim/truth`` (only in
the software in the loop), and feeds the track map (``track_map.FleetMap``). A car's
``status`` comes from the master's own subscription (``on_status``, called after the master
checked the status' signature): one reader per car, so the map and the station's status
listeners (the web server's history) get every status the station shows and nothing it
refused. (With a reader of its own, created up to a watch period after the master's and
volatile, the history began later than what the page had shown live, and an alarm raised in
between came back after a reload as "on since before"; and a forged status the master
refused went into the history and the map.) It reads the cars' parameters
through their parameter services, in its own small pool with a timeout per car, and follows
later changes on ``/parameter_events``, so that the map knows which car steers on GPS
(``gps_mode``) and the track the leader follows (its ``path_file``; or the master's
``track_file`` parameter, for a station whose cars' files are not on this machine).

Nothing here is on the e-stop's path: its callbacks are in a callback group of their own, its
reads in a pool of their own, and it never takes the master's locks.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import math
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import ParameterEvent
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python

from sats_car_msgs.msg import CarStatus, GpsData
from sats_car_ros import interfaces
from sats_car_ros.car_client import CarClient
from sats_car_ros.params import SPECS
from sats_car_ros.path import GeoPath
from sats_car_ros.qos import PARAMETER_EVENTS_READER_QOS as PARAMETER_EVENTS_QOS
from sats_car_ros.qos import SENSOR_READER_QOS, TRUTH_QOS
from sats_car_ros.track_map import FleetMap

WATCH_PERIOD_S = 0.5  # new cars, parameters not read yet, the track
READ_RETRY_S = 5.0  # a car whose parameters could not be read is asked again after this
READ_TIMEOUT_S = 3.0
READ_WORKERS = 4
MAP_PARAMETERS = ("gps_mode", "path_file")
PARAMETER_NAMES = tuple(spec.name for spec in SPECS)

StatusListener = Callable[[str, float, Mapping[str, Any]], None]


def _stamp_s(msg: Any) -> float:
    return float(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)


def gather(
    futures: Mapping[str, concurrent.futures.Future[dict[str, Any]]],
) -> concurrent.futures.Future[dict[str, dict[str, Any]]]:
    """One future for many, resolved with ``{key: result}`` when the last one is (no thread
    waits for them)."""
    out: concurrent.futures.Future[dict[str, dict[str, Any]]] = concurrent.futures.Future()
    results: dict[str, dict[str, Any]] = {}
    lock = threading.Lock()
    if not futures:
        out.set_result({})
        return out

    def done(key: str, future: concurrent.futures.Future[dict[str, Any]]) -> None:
        try:
            result = future.result()
        except Exception as err:  # a read that raised is that car's error, not everyone's
            result = {"error": f"{type(err).__name__}: {err}"}
        with lock:
            results[key] = result
            last = len(results) == len(futures)
        if last and not out.done():
            out.set_result({k: results[k] for k in futures})

    for key, future in futures.items():
        future.add_done_callback(lambda f, key=key: done(key, f))
    return out


class FleetWatch:
    """See the module docstring. ``cars`` gives the discovered cars in platoon order."""

    def __init__(self, node: Node, cars: Callable[[], list[str]]) -> None:
        self.node = node
        self._cars = cars
        self._lock = threading.Lock()
        self.map = FleetMap()
        self._group = MutuallyExclusiveCallbackGroup()
        self._subs: dict[str, list[Any]] = {}
        self._clients: dict[str, CarClient] = {}
        self._params: dict[str, dict[str, Any]] = {}  # what the map needs, by car
        self._asked: dict[str, float] = {}  # when the map's parameters were last asked for
        self._listeners: list[StatusListener] = []
        self._pool = concurrent.futures.ThreadPoolExecutor(
            READ_WORKERS, thread_name_prefix="read-car"
        )
        self._track_source = ""  # the file the map's track was loaded from ("" none)
        self._track_loading = False
        self.bad_fixes = 0  # fixes that could not be a position (counted, not drawn)
        self.track_param = str(node.declare_parameter("track_file", "").value or "")
        node.create_timer(WATCH_PERIOD_S, self._tick, callback_group=self._group)
        node.create_subscription(
            ParameterEvent,
            interfaces.PARAMETER_EVENTS,
            self._on_parameter_event,
            PARAMETER_EVENTS_QOS,
            callback_group=self._group,
        )

    # Listeners ------------------------------------------------------------------------------

    def add_status_listener(self, listener: StatusListener) -> None:
        """``listener(car, wall_time_s, fields)`` for every status (from the executor)."""
        self._listeners.append(listener)

    # Discovery and subscriptions ------------------------------------------------------------

    def _tick(self) -> None:
        now = time.monotonic()
        for car in self._cars():
            if car not in self._subs:
                self._subscribe(car)
            with self._lock:
                known = all(k in self._params.get(car, {}) for k in MAP_PARAMETERS)
                due = now - self._asked.get(car, -math.inf) >= READ_RETRY_S
            if not known and due:
                with self._lock:
                    self._asked[car] = now
                future = self._pool.submit(self._get, car, MAP_PARAMETERS, READ_TIMEOUT_S)
                future.add_done_callback(lambda f, car=car: self._got_map_params(car, f))
        self._update_track()

    def _subscribe(self, car: str) -> None:
        g = self._group
        self._subs[car] = [
            self.node.create_subscription(
                GpsData, interfaces.GPS.on(car), self._on_fix(car), SENSOR_READER_QOS,
                callback_group=g,
            ),
            self.node.create_subscription(
                GpsData, interfaces.SIM_TRUTH.on(car), self._on_truth(car), TRUTH_QOS,
                callback_group=g,
            ),
        ]  # fmt: skip

    def _on_fix(self, car: str) -> Callable[[GpsData], None]:
        def on_fix(msg: GpsData) -> None:
            with self._lock:
                ok = self.map.add_fix(car, _stamp_s(msg), msg.gps.x, msg.gps.y, msg.ypr.x)
                if not ok:
                    self.bad_fixes += 1

        return on_fix

    def _on_truth(self, car: str) -> Callable[[GpsData], None]:
        def on_truth(msg: GpsData) -> None:
            with self._lock:
                self.map.add_truth(
                    car, _stamp_s(msg), msg.gps.x, msg.gps.y, msg.ypr.x, time.monotonic()
                )

        return on_truth

    def on_status(self, car: str, msg: CarStatus) -> None:
        """One ``status`` of ``car`` that the master took (its signature checked): into the
        map and to every status listener. Called from the master's status callback, outside
        the master's locks."""
        with self._lock:
            self.map.add_status(car, _stamp_s(msg), msg.speed, msg.distance, time.monotonic())
        fields = {
            "speed": msg.speed,
            "distance": msg.distance,
            "path_error": msg.path_error,
            "command_velocity": msg.command_velocity,
            "armed": msg.armed,
            "stopped": msg.stopped,
            "stop_reason": msg.stop_reason,
            "alarms": msg.alarms,
        }
        wall = time.time()
        for listener in list(self._listeners):
            with contextlib.suppress(Exception):  # a listener's bug is not the fleet's
                listener(car, wall, fields)

    # Parameters -----------------------------------------------------------------------------

    def _client(self, car: str) -> CarClient:
        with self._lock:
            client = self._clients.get(car)
            if client is None:
                client = CarClient(self.node, car, watch=False)
                self._clients[car] = client
            return client

    def _get(self, car: str, names: Iterable[str], timeout_s: float) -> dict[str, Any]:
        """``{"parameters": {name: value}, "read_ms": ...}`` or ``{"error": why}``; at most
        ``timeout_s`` (runs in the pool)."""
        start = time.monotonic()
        read = self._client(car).get_parameters(list(names), timeout_s)
        if not read.ok:
            return {"error": read.reason}
        out = {n: v for n, v in read.values.items() if v is not None}  # NOT_SET: left out
        return {"parameters": out, "read_ms": round((time.monotonic() - start) * 1e3, 1)}

    def _got_map_params(self, car: str, future: concurrent.futures.Future[dict[str, Any]]) -> None:
        with contextlib.suppress(Exception):
            values = future.result().get("parameters")
            if values is not None:
                self._remember(car, values)

    def _remember(self, car: str, values: Mapping[str, Any]) -> None:
        with self._lock:
            known = self._params.setdefault(car, {})
            known.update({k: v for k, v in values.items() if k in MAP_PARAMETERS})
            gps_mode = known.get("gps_mode")
            self.map.set_gps_mode(car, bool(gps_mode) if gps_mode is not None else None)

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        car, _, node = event.node.lstrip("/").rpartition("/")
        if node != "controller" or not car:
            return
        values = {}
        for p in list(event.new_parameters) + list(event.changed_parameters):
            if p.name in MAP_PARAMETERS:
                with contextlib.suppress(Exception):
                    values[p.name] = parameter_value_to_python(p.value)
        if values:
            self._remember(car, values)

    def read(
        self, cars: Iterable[str], timeout_s: float = READ_TIMEOUT_S
    ) -> concurrent.futures.Future[dict[str, dict[str, Any]]]:
        """Every controller parameter of each car, read from the car now (each at most
        ``timeout_s``); resolves to ``{car: {"parameters": ...} | {"error": ...}}``."""
        futures = {
            car: self._pool.submit(self._get, car, PARAMETER_NAMES, timeout_s) for car in cars
        }
        for car, future in futures.items():
            future.add_done_callback(lambda f, car=car: self._got_map_params(car, f))
        return gather(futures)

    # The track ------------------------------------------------------------------------------

    def _track_wanted(self) -> str:
        """The file the map should show: the master's ``track_file``, else the path of the
        first car (platoon order) that steers on GPS along one."""
        if self.track_param:
            return self.track_param
        with self._lock:
            params = dict(self._params)
        for car in self._cars():
            p = params.get(car, {})
            if p.get("gps_mode") and p.get("path_file"):
                return str(p["path_file"])
        return ""

    def _update_track(self) -> None:
        wanted = self._track_wanted()
        with self._lock:
            if wanted == self._track_source or self._track_loading:
                return
            self._track_loading = True
        self._pool.submit(self._load_track, wanted)

    def _load_track(self, file: str) -> None:
        path: GeoPath | None = None
        error = ""
        if file:
            try:
                path = GeoPath.from_csv(os.path.expanduser(file))
            except (OSError, ValueError) as err:
                error = f"{file}: {err}"
        with self._lock:
            self.map.set_track(path, file if path is not None else "", error)
            self._track_source = file
            self._track_loading = False

    # Views ----------------------------------------------------------------------------------

    def view(self) -> dict[str, Any]:
        """The map's frame, track identity and every car placed (JSON-ready)."""
        order = self._cars()
        with self._lock:
            out = self.map.view(order, time.monotonic())
            out["bad_fixes"] = self.bad_fixes
        return out

    def track(self) -> dict[str, Any] | None:
        """The track's outline in the map's frame (metres), or None with no track."""
        with self._lock:
            track = self.map.track
            if track is None:
                return None
            return {
                "id": self.map.track_id,
                "file": self.map.track_file,
                "closed": track.closed,
                "length_m": round(track.length_m, 2),
                "frame": track.frame.as_dict(),
                "points": track.outline(),
            }

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
