"""``sats-station``: the web ground station, one aiohttp process with the master node inside.

It runs ``MasterNode`` (``sats_car_ros.master_node``) in a background executor thread and
serves one page and one WebSocket on the asyncio loop of the main thread:

- ``GET /``, ``GET /static/{index.html,app.js,verdict.js,style.css}``: the page (package data).
- ``GET /api/schema``: the configuration form's fields (``schema.form_schema``), as JSON.
- ``GET /api/status``: the master's snapshot (cars, ``master_on``, recent audit), as JSON.
- ``POST /api/estop``: e-stop every car. No token, no Origin or Host check (see security.py).
- ``GET /ws``: status at 10 Hz to the station's own page, audit events, and the operations
  ``estop``, ``auth``, ``arm_request``, ``arm_confirm``, ``push``, ``update_param``.

The e-stop comes first, on every path. Over HTTP the station stops the cars in the very
callback that receives the request's first bytes (``EstopFirst``, before aiohttp parses the
headers, and so also when it then refuses them with 400); the handler only records who asked.
Over the WebSocket a frame is read as an e-stop or not before anything else of it
(``security.read_frame``: not UTF-8, not JSON, not an object, any token). Both call the master
node's ``stop_now`` (one lock, one publication) and log who asked afterwards. Refusals cost a
count (``MasterNode.record_refused``; the audit timer publishes them at a bounded rate), each
connection's frames are taken one per turn of the event loop, and ``/api/status`` is served
from the snapshot the 10 Hz status loop made, so a flood cannot stand in front of an e-stop.

WebSocket protocol (JSON text frames). Client to server: ``{"op": ..., "id": n, "token": ...,
...}``; ``push`` takes ``config`` (field: value) and ``cars`` (``"all"`` or a list of names),
``arm_confirm`` takes the ``challenge`` that ``arm_request`` returned. Server to client:
``hello`` (``trusted``: Origin is the station's page), ``status`` (the snapshot), ``reply``
(``id``, ``ok``, ``error`` or the result), ``push_result`` (``id``, per-car ``results``) and
``audit`` (``entries``: the entries the master published since the last one, summaries
included). One push at a time, station-wide. There is no operation that publishes an
arbitrary topic.

Typed strictly and free of rclpy: ``node.py`` (``sats-station``) creates the master node and
hands it to ``serve``.
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import contextlib
import hashlib
import ipaddress
import itertools
import json
import math
import os
import re
import signal
import socket
import ssl
import subprocess
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from aiohttp import WSMsgType, web
from ament_index_python.packages import get_package_share_directory

from sats_car_ros.station import AuditEntry
from sats_web import schema, security
from sats_web.history import StatusHistory

STATIC = Path(__file__).resolve().parent / "static"
STATIC_TYPES = {
    "index.html": "text/html",
    "app.js": "text/javascript",
    "verdict.js": "text/javascript",
    "security-banner.js": "text/javascript",
    "map.js": "text/javascript",
    "style.css": "text/css",
}
STATUS_PERIOD_S = 0.1  # the page's live status: 10 Hz
SEND_TIMEOUT_S = 2.0  # a client that cannot take a frame in this long is dropped
PUSH_RESULT_TIMEOUT_S = 60.0
MAX_REFUSALS_PER_CONNECTION = 20  # then the connection is closed (keeps the audit log readable)
MAX_MESSAGE_BYTES = 64 * 1024
MAX_ESTOP_BODY_BYTES = 4096  # what of an HTTP e-stop's body is read (after the stop) for the log
ESTOP_BODY_TIMEOUT_S = 1.0  # a body that does not come in this long is not waited for
# aiohttp's limits on a request line and a header (8190 bytes by default): a longer one is
# refused with 400. The e-stop stops before they are read, but its log wants the header.
MAX_HEADER_BYTES = 64 * 1024
DEFAULT_PORT = 8080
# Wrong tokens, station-wide (whatever connection, reconnects included): this many in a row
# and every token is refused for a back-off that doubles with each further wrong one.
WRONG_TOKENS_FREE = 5
BACKOFF_FIRST_S = 1.0
BACKOFF_MAX_S = 60.0
READ_CARS_TIMEOUT_S = (
    3.0  # per car, in parallel: a car that does not answer is named, not waited for
)
MAX_READS_IN_FLIGHT = 2  # GET /api/cars at once; more are told to come back (503)
MAX_READ_CARS = 64
_PLAIN_HOST = re.compile(r"^[A-Za-z0-9.\-]+(:\d{1,5})?$|^\[[0-9A-Fa-f:.]+\](:\d{1,5})?$")


class MasterApi(Protocol):
    """What the server uses of ``MasterNode`` (all thread-safe there)."""

    def stop_now(self) -> float: ...
    def request_arm(self, who: str) -> str: ...
    def confirm_arm(self, challenge: str, who: str) -> bool: ...
    def push(
        self, config: Mapping[str, Any], cars: Iterable[str] | None, who: str
    ) -> concurrent.futures.Future[dict[str, dict[str, str]]]: ...
    def update_param(self, who: str) -> None: ...
    def snapshot(self) -> dict[str, Any]: ...
    def add_audit_listener(self, listener: Callable[[list[AuditEntry]], None]) -> None: ...
    def log(self, who: str, operation: str, detail: str, ok: bool) -> AuditEntry: ...
    def record_refused(self, who: str, operation: str, reason: str) -> AuditEntry: ...
    def map_view(self) -> dict[str, Any]: ...
    def track(self) -> dict[str, Any] | None: ...
    def add_status_listener(
        self, listener: Callable[[str, float, Mapping[str, Any]], None]
    ) -> None: ...
    def read_cars(
        self, cars: Iterable[str], timeout_s: float = ...
    ) -> concurrent.futures.Future[dict[str, dict[str, Any]]]: ...


@dataclass(eq=False)
class Client:
    """One WebSocket connection."""

    ws: web.WebSocketResponse
    peer: str
    origin: str | None
    trusted: bool  # its Origin is the station's own page: it gets status and may control
    refusals: int = 0
    sending: bool = False


def jsonable(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN or inf)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


def dumps(value: Any) -> str:
    return json.dumps(jsonable(value), allow_nan=False, separators=(",", ":"))


def _peer(request: web.BaseRequest) -> str:
    peername = request.transport.get_extra_info("peername") if request.transport else None
    if isinstance(peername, tuple) and len(peername) >= 2:
        return f"{security.url_host(str(peername[0]))}:{peername[1]}"
    return request.remote or "?"


async def _read_at_most(request: web.BaseRequest, limit: int, timeout_s: float) -> bytes:
    """Up to ``limit`` bytes of the body, waiting at most ``timeout_s`` (a client may announce
    a body it never sends); what came by then."""
    chunks: list[bytes] = []
    size = 0
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    with contextlib.suppress(Exception):  # a broken body is a body not read
        while size < limit and not request.content.at_eof():
            left = deadline - loop.time()
            if left <= 0:
                break
            chunk = await asyncio.wait_for(request.content.read(limit - size), left)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    return b"".join(chunks)


def _read_share_text(package: str, relative: str) -> str:
    """A file of an installed ROS package's share folder, or '' when it cannot be found."""
    try:
        return (Path(get_package_share_directory(package)) / relative).read_text(encoding="utf-8")
    except (LookupError, OSError):
        return ""


class EstopFirst(asyncio.Protocol):
    """aiohttp's protocol for one connection, with the e-stop taken before aiohttp sees it.

    When the first bytes of a request are ``POST /api/estop``, ``on_estop`` runs (it stops
    the cars) and only then are the bytes handed on; aiohttp may still refuse the headers
    (400), and the station logs the e-stop either way (``Station._estop_seen``). A request is
    recognised at the start of the connection and at the start of each later read (clients
    write a request head at once); one split or pipelined otherwise still stops once aiohttp
    has parsed it (the handler calls ``stop_now`` again for it).
    """

    def __init__(
        self,
        inner: asyncio.Protocol,
        on_estop: Callable[[asyncio.BaseTransport], None],
        on_lost: Callable[[asyncio.BaseTransport], None],
    ) -> None:
        self.inner = inner
        self._on_estop = on_estop
        self._on_lost = on_lost
        self._transport: asyncio.BaseTransport | None = None
        self._partial = b""  # a read too short to tell, e.g. b"POS"

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport
        self.inner.connection_made(transport)

    def data_received(self, data: bytes) -> None:
        head = self._partial + data[:64] if self._partial else data[:64]
        self._partial = b""
        if security.estop_request_line(head) and self._transport is not None:
            # A master that cannot publish (the process stopping) must not cost the request:
            # the handler then tries again and answers for it.
            with contextlib.suppress(Exception):
                self._on_estop(self._transport)
        elif security.could_be_estop_request_line(head):
            self._partial = head
        self.inner.data_received(data)

    def eof_received(self) -> bool | None:
        return self.inner.eof_received()

    def connection_lost(self, exc: Exception | None) -> None:
        self.inner.connection_lost(exc)
        if self._transport is not None:
            self._on_lost(self._transport)

    def pause_writing(self) -> None:
        self.inner.pause_writing()

    def resume_writing(self) -> None:
        self.inner.resume_writing()


class Station:
    """The web application around one master node. Runs on one asyncio loop."""

    def __init__(self, master: MasterApi, policy: security.OriginPolicy, token: str) -> None:
        self.master = master
        self.policy = policy
        self.token = token
        self.clients: set[Client] = set()
        self._schema = dumps(
            schema.form_schema(
                _read_share_text("sats_car_msgs", "msg/CarCommand.msg"),
                _read_share_text("sats_car_msgs", "msg/CarStatus.msg"),
            )
        )
        self._tasks: set[asyncio.Task[Any]] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping = False
        # HTTP e-stops stopped on their first bytes whose handler has not run yet, by
        # connection, with the peer and when (EstopFirst).
        self._estops_seen: dict[asyncio.BaseTransport, tuple[str, float]] = {}
        # The last snapshot (made at most once per status period, for the pages and for
        # /api/status alike) and when it was made, loop time.
        self._snapshot_text = ""
        self._snapshot_at = -math.inf
        # One push at a time, station-wide: MasterNode runs a push and its per-car parts on one
        # pool of 4 workers, so 4 pushes at once would hold every worker waiting for parts that
        # can never start (a deadlock of every later push). Also keeps pushes in order.
        self._push_in_flight = False
        # Wrong tokens in a row, station-wide, and until when every token is refused.
        self._wrong_tokens = 0
        self._token_blocked_until = -math.inf
        # The last 10 minutes of every car's status, for a page that opens late (history.py).
        self.history = StatusHistory()
        self._reads_in_flight = 0
        self.app = web.Application(middlewares=[self._guard], client_max_size=MAX_MESSAGE_BYTES)
        self.app.router.add_get("/", self._index)
        self.app.router.add_get("/static/{name}", self._static)
        self.app.router.add_get("/favicon.ico", self._no_content)
        self.app.router.add_get("/api/schema", self._api_schema)
        self.app.router.add_get("/api/status", self._api_status)
        self.app.router.add_post("/api/estop", self._api_estop)
        self.app.router.add_get("/ws", self._ws)
        self.app.router.add_get("/api/track", self._api_track)
        self.app.router.add_get("/api/history", self._api_history)
        self.app.router.add_get("/api/cars", self._api_cars)
        self.app.on_startup.append(self._on_startup)
        self.app.on_shutdown.append(self._on_shutdown)

    # Lifecycle ------------------------------------------------------------------------------

    async def _on_startup(self, app: web.Application) -> None:
        self._loop = asyncio.get_running_loop()
        self.master.add_audit_listener(self._audit_from_any_thread)
        self.master.add_status_listener(self.history.add)
        self._spawn(self._status_loop())

    async def _on_shutdown(self, app: web.Application) -> None:
        self._stopping = True
        for client in list(self.clients):
            with contextlib.suppress(Exception):
                await client.ws.close(code=1001, message=b"station stopping")
        for task in list(self._tasks):
            task.cancel()

    def _spawn(self, coro: Any) -> None:
        task = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    # HTTP -----------------------------------------------------------------------------------

    @web.middleware
    async def _guard(
        self, request: web.Request, handler: Callable[[web.Request], Any]
    ) -> web.StreamResponse:
        estop = request.method == "POST" and request.path == "/api/estop"
        host = request.headers.get("Host")
        if not estop and not self.policy.host_header_allowed(host):
            return web.Response(
                status=421,
                text=f"sats-station: this station does not answer to Host {host!r}; "
                "open the URL it printed, or start it with --allow-origin\n",
            )
        response: web.StreamResponse = await handler(request)
        if not response.prepared:
            # The Host passed the check above; only a plain host[:port] goes into the policy.
            ws = "wss" if self.policy.scheme == "https" else "ws"
            ws_source = f" {ws}://{host}" if host and _PLAIN_HOST.match(host) else ""

            response.headers.setdefault("Cache-Control", "no-store")
            response.headers.setdefault("X-Content-Type-Options", "nosniff")
            response.headers.setdefault("Referrer-Policy", "no-referrer")
            response.headers.setdefault("X-Frame-Options", "DENY")
            response.headers.setdefault(
                "Content-Security-Policy",
                "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
                f"connect-src 'self'{ws_source}; frame-ancestors 'none'; base-uri 'none'; "
                "form-action 'none'",
            )
        return response

    async def _index(self, request: web.Request) -> web.Response:
        return self._file("index.html")

    async def _static(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in STATIC_TYPES:
            raise web.HTTPNotFound()
        return self._file(name)

    @staticmethod
    def _file(name: str) -> web.Response:
        # Read on every request: with --symlink-install an edited page shows on reload.
        body = (STATIC / name).read_bytes()
        return web.Response(body=body, content_type=STATIC_TYPES[name], charset="utf-8")

    async def _no_content(self, request: web.Request) -> web.Response:
        return web.Response(status=204)

    async def _api_schema(self, request: web.Request) -> web.Response:
        return web.Response(text=self._schema, content_type="application/json")

    def _snapshot(self) -> str:
        """The master's snapshot as JSON, made at most once per status period."""
        loop = asyncio.get_running_loop()
        if loop.time() - self._snapshot_at >= STATUS_PERIOD_S * 0.9 or not self._snapshot_text:
            self._snapshot_text = dumps({**self.master.snapshot(), "map": self.master.map_view()})
            self._snapshot_at = loop.time()
        return self._snapshot_text

    async def _api_status(self, request: web.Request) -> web.Response:
        return web.Response(text=self._snapshot(), content_type="application/json")

    # The map, the history, the cars' values (read-only, like /api/status) ------------------

    async def _api_track(self, request: web.Request) -> web.Response:
        """The map's track outline, metres in the map's frame; ``null`` when there is none."""
        return web.Response(text=dumps(self.master.track()), content_type="application/json")

    async def _api_history(self, request: web.Request) -> web.Response:
        """The last 10 minutes of every car's status, binary (``history.py``)."""
        # In a worker thread: a few milliseconds of copying stay off the loop (the e-stop's).
        body = await asyncio.get_running_loop().run_in_executor(
            None, self.history.encode, time.time()
        )
        return web.Response(body=body, content_type="application/octet-stream")

    async def _api_cars(self, request: web.Request) -> web.Response:
        """``?cars=bb1,bb2``: each car's controller parameters, read from the car now, and the
        command this station last sent it. A car that does not answer within
        ``READ_CARS_TIMEOUT_S`` is named with its error; the e-stop never waits for any of it
        (the reads run in the watch's own pool, this handler only awaits them)."""
        names = [n for n in request.query.get("cars", "").split(",") if n]
        try:
            cars = security.parse_cars(names)
        except ValueError as err:
            return web.json_response({"error": str(err)}, status=400)
        if not isinstance(cars, list) or not 0 < len(cars) <= MAX_READ_CARS:
            return web.json_response({"error": f"name 1 to {MAX_READ_CARS} cars"}, status=400)
        if self._reads_in_flight >= MAX_READS_IN_FLIGHT:
            return web.json_response({"error": "busy: try again"}, status=503)
        self._reads_in_flight += 1
        try:
            future = self.master.read_cars(cars, READ_CARS_TIMEOUT_S)
            results = await asyncio.wait_for(
                asyncio.wrap_future(future), READ_CARS_TIMEOUT_S * 2 + 1.0
            )
        except (asyncio.TimeoutError, RuntimeError) as err:
            return web.json_response({"error": f"read failed: {err!r}"}, status=504)
        finally:
            self._reads_in_flight -= 1
        return web.Response(
            text=dumps({"time_s": time.time(), "cars": results}), content_type="application/json"
        )

    # E-stop over HTTP -----------------------------------------------------------------------

    def _estop_seen(self, transport: asyncio.BaseTransport) -> None:
        """EstopFirst saw ``POST /api/estop``: stop now; who asked is logged later."""
        stopped_s = self.master.stop_now()
        peername = transport.get_extra_info("peername")
        peer = (
            f"{security.url_host(str(peername[0]))}:{peername[1]}"
            if isinstance(peername, tuple) and len(peername) >= 2
            else "?"
        )
        self._estops_seen[transport] = (peer, stopped_s)

    def _connection_lost(self, transport: asyncio.BaseTransport) -> None:
        """A connection closed with an e-stop no handler took: aiohttp refused the request."""
        seen = self._estops_seen.pop(transport, None)
        if seen is not None:
            peer, _ = seen
            self.master.log(
                security.who("http", peer, "unread"),
                "estop",
                "all cars; not understood: the request after its first line "
                "(refused by the HTTP parser, or the client left first)",
                True,
            )

    async def _api_estop(self, request: web.Request) -> web.Response:
        """E-stop for anyone who reaches the port: no token, any Origin (logged with both).

        The cars are stopped before anything of the request is read: by EstopFirst on its
        first bytes, else here, first. Then the token (``Authorization: Bearer T``, or
        ``token`` in a JSON body), the Origin and the body are read, each as well as it goes,
        and the e-stop is logged with what could not be read.
        """
        seen = self._estops_seen.pop(request.transport, None) if request.transport else None
        stopped_s = seen[1] if seen is not None else self.master.stop_now()
        notes: list[str] = []
        try:
            who = await self._http_estop_who(request, notes)
        except Exception as err:  # nothing of the request may fail the e-stop's answer
            who = security.who("http", _peer(request), "unread")
            notes.append(f"request: {type(err).__name__}")
        detail = "all cars" + ("; not understood: " + "; ".join(notes) if notes else "")
        self.master.log(who, "estop", detail, True)
        return web.Response(
            text=dumps({"ok": True, "time_s": stopped_s, "not_understood": notes}),
            content_type="application/json",
        )

    async def _http_estop_who(self, request: web.Request, notes: list[str]) -> str:
        given, note = security.bearer(request.headers.get("Authorization"))
        if note:
            notes.append(note)
        body = await _read_at_most(request, MAX_ESTOP_BODY_BYTES, ESTOP_BODY_TIMEOUT_S)
        if given is None and body.strip():
            frame = security.read_frame(body)
            if frame.problem:
                notes.append("body: " + frame.problem.replace("frame ", "", 1))
            given = frame.data.get("token")
            note = security.token_note(given)
            if note:
                notes.append(note)
        state = security.token_state(given, self.token) if given is not None else "none"
        origin = request.headers.get("Origin")
        foreign = origin if origin is not None and not self.policy.origin_allowed(origin) else None
        return security.who("http", _peer(request), state, foreign)

    # WebSocket ------------------------------------------------------------------------------

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        origin = request.headers.get("Origin")
        trusted = self.policy.origin_allowed(origin)
        # Text frames as bytes: one that is not UTF-8 is read here (an e-stop in it still
        # stops) instead of aiohttp closing the connection on it.
        ws = web.WebSocketResponse(
            heartbeat=10.0, max_msg_size=MAX_MESSAGE_BYTES, decode_text=False
        )
        await ws.prepare(request)
        client = Client(ws, _peer(request), origin, trusted)
        self.clients.add(client)
        try:
            await self._send(
                client,
                {
                    "type": "hello",
                    "trusted": trusted,
                    "note": "" if trusted else "foreign origin: e-stop only, no status",
                },
            )
            async for msg in ws:
                if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    await self._on_message(client, msg.data, msg.type == WSMsgType.BINARY)
                if client.refusals >= MAX_REFUSALS_PER_CONNECTION:
                    await ws.close(code=1008, message=b"too many refused operations")
                # One frame per connection per turn of the loop: a connection with many queued
                # frames does not hold the loop (and another connection's e-stop) meanwhile.
                await asyncio.sleep(0)
        finally:
            self.clients.discard(client)
        return ws

    def _token_backoff_s(self) -> float:
        return max(0.0, self._token_blocked_until - time.monotonic())

    def _wrong_token(self) -> None:
        """One more wrong token: past ``WRONG_TOKENS_FREE`` in a row, every token is refused
        for a back-off that doubles each time (1 s, 2 s, ... 60 s), whichever connection
        asks: reconnecting does not reset it (the probe guessed ~295 tokens a second)."""
        self._wrong_tokens += 1
        extra = self._wrong_tokens - WRONG_TOKENS_FREE
        if extra >= 0:
            wait = min(BACKOFF_MAX_S, BACKOFF_FIRST_S * 2.0 ** min(extra, 16))
            self._token_blocked_until = time.monotonic() + wait

    def _who(self, client: Client, token: str) -> str:
        origin = None if client.trusted else (client.origin or "-")
        return security.who("ws", client.peer, token, origin)

    async def _on_message(self, client: Client, raw: bytes | str, binary: bool = False) -> None:
        frame = security.read_frame(raw)
        if frame.estop:
            # First: any client, any origin, any token, any shape. Then who, as it came.
            stopped_s = self.master.stop_now()
            await self._ws_estop_logged(client, frame, stopped_s)
            return
        data = frame.data
        if binary:
            await self._send(client, {"type": "reply", "ok": False, "error": "text only"})
            return
        if frame.problem:
            client.refusals += 1
            self.master.record_refused(self._who(client, "none"), "?", frame.problem)
            error = "expected a JSON object"
            await self._send(client, {"type": "reply", "ok": False, "error": error})
            return
        op = data.get("op")
        req_id = data.get("id") if isinstance(data.get("id"), int | str) else None

        async def reply(ok: bool, **fields: Any) -> None:
            await self._send(client, {"type": "reply", "id": req_id, "op": op, "ok": ok, **fields})

        token = security.token_state(data.get("token"), self.token)
        backoff = self._token_backoff_s()
        if op not in security.CONTROL_OPS:
            reason = "unknown operation"
        elif not client.trusted:
            reason = f"foreign origin {client.origin!r}" if client.origin else "no Origin header"
        elif backoff > 0.0 and token != "missing":
            # Station-wide, before the token is compared: guessing gains nothing meanwhile.
            reason = f"too many wrong tokens: every token refused for {backoff:.1f} s more"
        elif token != "ok":
            reason = f"token {token}"
            if token == "wrong":
                self._wrong_token()
        else:
            reason = ""
            self._wrong_tokens = 0
        if reason:
            client.refusals += 1
            who = self._who(client, token)
            self.master.record_refused(who, security.short_op(op), reason)
            await reply(False, error=f"refused: {reason}")
            return
        who = self._who(client, token)
        if op == "auth":
            await reply(True)
        elif op == "arm_request":
            challenge = self.master.request_arm(who)
            await reply(True, challenge=challenge)
        elif op == "arm_confirm":
            given = data.get("challenge")
            ok = isinstance(given, str) and self.master.confirm_arm(given, who)
            await reply(ok, **({} if ok else {"error": "challenge wrong or lapsed: request again"}))
        elif op == "update_param":
            self.master.update_param(who)
            await reply(True)
        elif op == "push":
            await self._push(client, data, who, reply, req_id)

    async def _ws_estop_logged(
        self, client: Client, frame: security.Frame, stopped_s: float
    ) -> None:
        """After a WebSocket e-stop: log who asked and what could not be read; reply."""
        data = frame.data
        req_id = data.get("id") if isinstance(data.get("id"), int | str) else None
        notes = [frame.problem] if frame.problem else []
        if "token" in data:
            token = security.token_state(data["token"], self.token)
            note = security.token_note(data["token"])
            if note:
                notes.append(note)
        else:
            token = "none"
        detail = "all cars" + ("; not understood: " + "; ".join(notes) if notes else "")
        self.master.log(self._who(client, token), "estop", detail, True)
        reply = {"type": "reply", "id": req_id, "op": "estop", "ok": True, "time_s": stopped_s}
        await self._send(client, reply)

    async def _push(
        self,
        client: Client,
        data: dict[str, Any],
        who: str,
        reply: Callable[..., Any],
        req_id: int | str | None,
    ) -> None:
        try:
            cars = security.parse_cars(data.get("cars"))
            config = security.parse_config(data.get("config"))
        except ValueError as err:
            self.master.log(who, "push", f"rejected before sending: {err}", False)
            await reply(False, error=str(err))
            return
        if self._push_in_flight:
            reason = "another push is in progress: wait for its results"
            self.master.record_refused(who, "push", reason)
            await reply(False, error=f"refused: {reason}")
            return
        try:
            future = self.master.push(config, cars, who)  # logs its own refusal
        except ValueError as err:
            await reply(False, error=str(err))
            return
        self._push_in_flight = True
        future.add_done_callback(self._push_done_from_any_thread)
        await reply(True, accepted=True)
        # The results arrive later (parameter services); the connection keeps serving, so an
        # e-stop on it is never queued behind a push.
        self._spawn(self._push_result(client, req_id, future))

    async def _push_result(
        self,
        client: Client,
        req_id: int | str | None,
        future: concurrent.futures.Future[dict[str, dict[str, str]]],
    ) -> None:
        try:
            results = await asyncio.wait_for(asyncio.wrap_future(future), PUSH_RESULT_TIMEOUT_S)
            message: dict[str, Any] = {"type": "push_result", "id": req_id, "results": results}
        except Exception as err:  # the push itself failed: say so instead of staying silent
            message = {"type": "push_result", "id": req_id, "error": f"{type(err).__name__}: {err}"}
        await self._send(client, message)

    # Sending --------------------------------------------------------------------------------

    async def _send(self, client: Client, message: Mapping[str, Any]) -> None:
        await self._send_text(client, dumps(message))

    async def _send_text(self, client: Client, text: str) -> None:
        if client.ws.closed:
            return
        try:
            await asyncio.wait_for(client.ws.send_str(text), SEND_TIMEOUT_S)
        except (ConnectionError, RuntimeError, asyncio.TimeoutError):
            self.clients.discard(client)
            with contextlib.suppress(Exception):
                await client.ws.close(code=1011, message=b"too slow")

    def _broadcast(self, text: str) -> None:
        """Queue ``text`` to every trusted client; one that is still sending skips a frame."""
        for client in list(self.clients):
            if client.trusted and not client.sending:
                client.sending = True
                self._spawn(self._send_then_clear(client, text))

    async def _send_then_clear(self, client: Client, text: str) -> None:
        try:
            await self._send_text(client, text)
        finally:
            client.sending = False

    async def _status_loop(self) -> None:
        loop = asyncio.get_running_loop()
        next_at = loop.time()
        while True:
            if any(c.trusted for c in self.clients):
                # The cached snapshot's text with two fields in front (not dumped again).
                snapshot = self._snapshot()
                rest = "," + snapshot[1:] if len(snapshot) > 2 else "}"
                self._broadcast(f'{{"type":"status","time_s":{time.time()!r}{rest}')
            next_at += STATUS_PERIOD_S
            delay = next_at - loop.time()
            if delay < 0:  # fell behind (a loaded machine): restart the schedule, no burst
                next_at, delay = loop.time(), 0.0
            await asyncio.sleep(delay)

    def _push_done_from_any_thread(self, future: concurrent.futures.Future[Any]) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop closed under us at shutdown
                loop.call_soon_threadsafe(self._push_finished)

    def _push_finished(self) -> None:
        self._push_in_flight = False

    def _audit_from_any_thread(self, entries: list[AuditEntry]) -> None:
        """The master published a batch of audit entries (at most 5 a second): one frame."""
        loop = self._loop
        if loop is None or self._stopping:
            return
        text = dumps({"type": "audit", "entries": [e.as_dict() for e in entries]})
        with contextlib.suppress(RuntimeError):  # the loop closed under us at shutdown
            loop.call_soon_threadsafe(self._broadcast, text)


# The command line ---------------------------------------------------------------------------


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="sats-station",
        description="The sats web ground station: master node (/master heartbeat, e-stop, "
        "arming, pushes) and its page. Prints the page URL and the token on its first lines.",
    )
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 serves the "
        "lab network)",
    )
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help="TCP port (default 8080; 0 picks one)"
    )
    parser.add_argument(
        "--token",
        default=None,
        help="the control token (default: $SATS_STATION_TOKEN, else a random one). "
        "A token on the command line is visible to other users in `ps`",
    )
    parser.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="also accept this page origin for control, e.g. http://localhost:9000 for an "
        "SSH tunnel (repeatable)",
    )
    parser.add_argument(
        "--command-key-file",
        default="",
        metavar="FILE",
        help="the fleet's command key (default: $SATS_COMMAND_KEY_FILE, $SATS_COMMAND_KEY, "
        "else ~/.config/sats/command.key, made on first start); every car needs the same key",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="run without a command key, as the original: anyone on the DDS domain can arm, "
        "command and reconfigure the cars (the page shows a red banner)",
    )
    tls = parser.add_mutually_exclusive_group()
    tls.add_argument(
        "--tls",
        action="store_true",
        default=None,
        help="HTTPS with a self-signed certificate made on first start (its fingerprint is "
        "printed); the default when serving beyond loopback",
    )
    tls.add_argument(
        "--no-tls", dest="tls", action="store_false", help="plain HTTP, also beyond loopback"
    )
    parser.add_argument(
        "--fleet-cars",
        default="",
        metavar="bb1,bb2",
        help="the fleet file's cars (sats-launch passes them): no other is shown as a car",
    )
    args = parser.parse_args(argv)
    if not 0 <= args.port <= 65535:
        parser.error(f"--port: {args.port} is not a TCP port (0..65535)")
    if args.token is None:
        args.token = os.environ.get("SATS_STATION_TOKEN") or security.new_token()
    if not args.token.isprintable() or " " in args.token:
        parser.error("--token: printable characters, no spaces")
    if security.token_bits(args.token) < security.MIN_TOKEN_BITS:
        parser.error(
            f"--token: too weak ({security.token_bits(args.token):.0f} bits; at least "
            f"{security.MIN_TOKEN_BITS}: 22 random URL-safe characters, or leave it out and "
            "the station makes one)"
        )
    if args.tls is None:
        args.tls = not security.is_loopback(args.host)
    if args.insecure and args.command_key_file:
        parser.error("--insecure and --command-key-file: choose one")
    args.fleet_cars = [c for c in (args.fleet_cars or "").split(",") if c] or None
    bad_cars = [c for c in args.fleet_cars or [] if not security.CAR_NAME.match(c)]
    if bad_cars:
        parser.error(f"--fleet-cars: not a car name: {bad_cars[0]}")
    bad = [o for o in args.allow_origin if security.parse_origin(o) is None]
    if bad:
        parser.error(f"--allow-origin: not an origin (scheme://host[:port]): {bad[0]}")
    return args


def local_addresses() -> tuple[str, ...]:
    """This machine's own IP addresses: its names' addresses, every interface's (Linux:
    ``/proc/net/fib_trie``'s local IPv4 entries, ``/proc/net/if_inet6``), and the ones it
    routes out with."""
    found: set[str] = set()
    for name in (socket.gethostname(), socket.getfqdn()):
        with contextlib.suppress(OSError):
            found.update(str(info[4][0]) for info in socket.getaddrinfo(name, None))
    with contextlib.suppress(OSError):
        lines = Path("/proc/net/fib_trie").read_text().splitlines()
        for previous, line in itertools.pairwise(lines):
            if "/32 host LOCAL" in line:
                found.add(previous.strip().lstrip("|-+` ").strip())
    with contextlib.suppress(OSError):
        for row in Path("/proc/net/if_inet6").read_text().splitlines():
            raw = row.split()[0]
            found.add(str(ipaddress.ip_address(bytes.fromhex(raw))))
    for family, probe in ((socket.AF_INET, "192.0.2.1"), (socket.AF_INET6, "2001:db8::1")):
        with contextlib.suppress(OSError), socket.socket(family, socket.SOCK_DGRAM) as udp:
            udp.connect((probe, 9))  # no packet leaves: it only picks the outgoing address
            found.add(str(udp.getsockname()[0]))
    return tuple(sorted(a.split("%")[0] for a in found))


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host``:``port`` (0: a free port). Raises OSError.

    Bound before the master node exists, so that a port already taken fails the start without
    a second master ever publishing on ``/master``.
    """
    family, kind, proto, _, address = socket.getaddrinfo(
        host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
    )[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(128)
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


class Site:
    """A serving station: its aiohttp runner and the listening server around it."""

    def __init__(self, runner: web.AppRunner, server: asyncio.AbstractServer) -> None:
        self.runner = runner
        self.server = server

    async def cleanup(self) -> None:
        self.server.close()  # no new connection; the runner closes the open ones
        await self.runner.cleanup()


async def start_site(
    master: MasterApi,
    host: str,
    sock: socket.socket,
    token: str,
    allow_origin: tuple[str, ...] = (),
    tls: ssl.SSLContext | None = None,
) -> tuple[Site, str]:
    """Start serving the station on ``sock`` (HTTPS with ``tls``); returns the site (to clean
    up) and the URL."""
    port = int(sock.getsockname()[1])
    local = security.names([socket.gethostname(), socket.getfqdn()])
    scheme = "https" if tls is not None else "http"
    policy = security.OriginPolicy(host, port, local, allow_origin, local_addresses(), scheme)
    station = Station(master, policy, token)
    runner = web.AppRunner(
        station.app,
        handle_signals=False,
        access_log=None,
        max_line_size=MAX_HEADER_BYTES,
        max_field_size=MAX_HEADER_BYTES,
    )
    await runner.setup()
    handler_factory = runner.server
    assert handler_factory is not None
    # Not web.SockSite: every connection's protocol is wrapped so that an e-stop is seen on
    # its first bytes (EstopFirst). The runner still tracks and closes the connections.
    server = await asyncio.get_running_loop().create_server(
        lambda: EstopFirst(handler_factory(), station._estop_seen, station._connection_lost),
        sock=sock,
        backlog=128,
        ssl=tls,
    )
    wildcard = host in security.WILDCARD_HOSTS
    shown = security.url_host(socket.gethostname() if wildcard else host)
    return Site(runner, server), f"{scheme}://{shown}:{port}/"


TLS_DAYS = 825


def tls_folder() -> Path:
    """Where the station keeps its certificate: ``$XDG_CONFIG_HOME/sats/tls``."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "sats" / "tls"


def tls_context(folder: Path, names: Iterable[str]) -> tuple[ssl.SSLContext, str, bool]:
    """The station's TLS context from ``folder/cert.pem`` and ``key.pem``, a self-signed
    certificate for ``names`` (host names and addresses) made with ``openssl`` when there is
    none; ``(context, SHA-256 fingerprint, made now)``. Raises OSError with one line."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    made = False
    if not (cert.exists() and key.exists()):
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        alt = ",".join(
            f"IP:{n}" if security.is_ip(n) else f"DNS:{n}" for n in dict.fromkeys(names) if n
        )
        old = os.umask(0o077)  # the private key is the station's only
        try:
            result = subprocess.run(
                ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
                 "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", str(key), "-out",
                 str(cert), "-days", str(TLS_DAYS), "-subj", "/CN=sats-station",
                 "-addext", f"subjectAltName={alt}"],
                capture_output=True, text=True, timeout=60, check=False,
            )  # fmt: skip
        except (OSError, subprocess.TimeoutExpired) as err:
            raise OSError(f"--tls: cannot run openssl to make a certificate: {err}") from None
        finally:
            os.umask(old)
        if result.returncode != 0:
            last = (result.stderr.strip().splitlines() or ["failed"])[-1]
            raise OSError(f"--tls: openssl could not make a certificate: {last}")
        made = True
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        context.load_cert_chain(str(cert), str(key))
    except (OSError, ssl.SSLError) as err:
        raise OSError(f"--tls: {cert}: {err}") from None
    der = ssl.PEM_cert_to_DER_cert(cert.read_text())
    digest = hashlib.sha256(der).hexdigest().upper()
    fingerprint = ":".join(digest[i : i + 2] for i in range(0, len(digest), 2))
    return context, fingerprint, made


async def serve(master: MasterApi, args: argparse.Namespace, sock: socket.socket) -> int:
    """Serve on ``sock`` until SIGINT or SIGTERM; print the URL and the token first."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    port = int(sock.getsockname()[1])
    tls = getattr(args, "tls_context", None)
    site, url = await start_site(master, args.host, sock, args.token, tuple(args.allow_origin), tls)
    try:
        print(f"sats-station: {url}", flush=True)
        print(f"token: {args.token}", flush=True)
        print(f"page with the token: {url}#token={args.token}", flush=True)
        print(f"e-stop without a token: curl -X POST {url}api/estop", flush=True)
        key_note = getattr(args, "key_note", "")
        if key_note:
            print(key_note, flush=True)
        tls_note = getattr(args, "tls_note", "")
        if tls_note:
            print(tls_note, flush=True)
        if not security.is_loopback(args.host):
            print(
                f"serving beyond this machine ({args.host}): anyone who reaches port {port} can "
                "watch and e-stop; every other operation needs the token"
                + (
                    ""
                    if tls is not None
                    else " (plain HTTP: --no-tls, the token crosses the network in clear)"
                ),
                flush=True,
            )
        await stop.wait()
    finally:
        await site.cleanup()
    return 0


class BackgroundStation:
    """The page served from a thread of its own, for a process whose main thread is busy
    (the simulator's main job). Same app, same rules; loopback unless told otherwise."""

    def __init__(
        self, master: MasterApi, host: str = "127.0.0.1", port: int = 0, token: str | None = None
    ) -> None:
        self.master_api = master
        self.token = token or security.new_token()
        self._sock = bind_socket(host, port)
        self._host = host
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self.url = ""
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="sats-web", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout=30.0) or self._error is not None:
            raise RuntimeError(f"the web station did not start: {self._error}")

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._main())

    async def _main(self) -> None:
        self._stop = asyncio.Event()
        try:
            site, self.url = await start_site(self.master_api, self._host, self._sock, self.token)
        except Exception as err:  # reported to the constructor, which raises it
            self._error = err
            self._ready.set()
            return
        self._ready.set()
        try:
            await self._stop.wait()
        finally:
            await site.cleanup()

    def stop(self) -> None:
        if self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=10.0)
        self._sock.close()
