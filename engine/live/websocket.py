"""The live page's server: one loopback port serves the page (``GET /``) and a WebSocket
(``/ws``) of the tracking as it goes.

Messages to the page: text JSON ``{"type": "hello", ...}`` once on connecting (joint
names, the skeleton's edges, the cameras' positions), ``{"type": "frame", ...}`` per
estimate (joints in mm, the figures) and ``{"type": "status", ...}`` on events (stalls,
returns, re-learning); binary messages are JPEG pictures of the live view.
From the page: ``{"command": "relearn"}`` only; anything else, or anything over
``MAX_MESSAGE`` bytes, is dropped and counted. A client whose socket backs up beyond
``MAX_BUFFER`` bytes misses messages (counted) instead of slowing the tracking.
"""
from __future__ import annotations

import asyncio
import json
import logging
import threading
from http import HTTPStatus

log = logging.getLogger(__name__)

PATH_PAGE = "/"
PATH_SOCKET = "/ws"
MAX_MESSAGE = 4096          # bytes a client may send in one message
MAX_BUFFER = 1 << 20        # bytes queued to one client before its messages are skipped
COMMANDS = ("relearn",)


class LiveServer:
    """The page and its WebSocket on ``host:port`` (0: a free port, see ``port``), in a
    thread of its own. ``hello`` is sent to each new client; ``on_command(name)`` is
    called (from the server's thread) for each valid command."""

    def __init__(self, host: str, port: int, page: bytes, hello: dict | None = None, on_command=None):
        self.host, self.port = host, int(port)
        self.page = page
        self.hello = json.dumps({"type": "hello", **(hello or {})})
        self.on_command = on_command
        self.clients: set = set()
        self.sent = self.skipped = self.refused = self.unsendable = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="live-server", daemon=True)

    # ------------------------------------------------------------ lifecycle
    def start(self) -> "LiveServer":
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            raise OSError(f"live page: cannot listen on {self.host}:{self.port} ({self._error})")
        return self

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}{PATH_PAGE}"

    def close(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(5)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:            # reported by start()
            self._error = exc
            self._ready.set()

    async def _main(self) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with serve(self._client, self.host, self.port, process_request=self._http, max_size=MAX_MESSAGE,
                         ping_interval=20, ping_timeout=20) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            await self._stop.wait()

    # ------------------------------------------------------------ HTTP and WebSocket
    def _http(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        path = request.path.split("?", 1)[0]
        if path == PATH_SOCKET:
            return None                    # the WebSocket handshake goes on
        if path in (PATH_PAGE, "/index.html"):
            headers = Headers([("Content-Type", "text/html; charset=utf-8"), ("Content-Length", str(len(self.page))),
                               ("Cache-Control", "no-store"), ("Connection", "close")])
            return Response(HTTPStatus.OK.value, "OK", headers, self.page)
        return connection.respond(HTTPStatus.NOT_FOUND, "not found\n")

    async def _client(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed

        self.clients.add(ws)
        try:
            await ws.send(self.hello)
            async for msg in ws:
                self._command(msg)
        except ConnectionClosed:
            pass
        finally:
            self.clients.discard(ws)

    def _command(self, msg) -> None:
        try:
            doc = json.loads(msg) if isinstance(msg, str) else None
            name = doc.get("command") if isinstance(doc, dict) else None
        except (ValueError, UnicodeDecodeError):
            name = None
        if name not in COMMANDS:
            self.refused += 1
            return
        if self.on_command is not None:
            self.on_command(name)

    # ------------------------------------------------------------ sending (any thread)
    def send_json(self, doc: dict) -> None:
        """Send ``doc`` to every client; one JSON cannot encode (NaN, say) is dropped and counted."""
        try:
            text = json.dumps(doc, allow_nan=False)
        except (TypeError, ValueError):
            self.unsendable += 1
            return
        self._send(text)

    def send_binary(self, data: bytes) -> None:
        self._send(bytes(data))

    def _send(self, message) -> None:
        if self._loop is None or not self.clients:
            return
        self._loop.call_soon_threadsafe(self._fan_out, message)

    def _fan_out(self, message) -> None:
        for ws in list(self.clients):
            transport = getattr(ws, "transport", None)
            if transport is not None and transport.get_write_buffer_size() > MAX_BUFFER:
                self.skipped += 1
                continue
            self._loop.create_task(self._send_one(ws, message))

    async def _send_one(self, ws, message) -> None:
        try:
            await ws.send(message)
            self.sent += 1
        except Exception:                     # a client gone mid-send is not the tracker's problem
            self.clients.discard(ws)
