"""The live page's server: one loopback port serves the page (``GET /``) and a WebSocket
(``/ws``) of the tracking as it goes.

Messages to the page: text JSON ``{"type": "hello", ...}`` once on connecting (joint
names, the skeleton's edges, the cameras' positions), ``{"type": "frame", ...}`` per
estimate (joints in mm, the figures) and ``{"type": "status", ...}`` on events (stalls,
returns, re-learning); binary messages are JPEG pictures of the live view.
From the page: ``{"command": "relearn"}`` only; anything else, or anything over
``MAX_MESSAGE`` bytes, is dropped and counted. A client whose socket backs up beyond
``MAX_BUFFER`` bytes misses messages (counted) instead of slowing the tracking.

Who may read it (``PageAccess``), since browsers let any page open a WebSocket anywhere:

- ``Host`` (against DNS rebinding): a loopback name or address, the address served on,
  an address literal or this machine's name when serving on every interface, or the
  host of an allowed origin; anything else gets 403.
- ``Origin`` of the WebSocket handshake: the page's own (``http://127.0.0.1:PORT``,
  ``http://localhost:PORT``, the served address, the ``Host`` the page was loaded from)
  or one listed in ``[live] allowed_origins``; no ``Origin`` (a script, not a browser)
  only from a loopback peer. Refused: 403, counted per origin, logged once per origin.
- Off loopback a random token, in the page's URL (``/?token=...``), which the page
  passes on to its socket; the page and the socket refuse a request without it.
"""
from __future__ import annotations

import asyncio
import collections
import ipaddress
import json
import logging
import secrets
import socket
import threading
from http import HTTPStatus
from typing import Iterable
from urllib.parse import parse_qs, urlsplit

log = logging.getLogger(__name__)

PATH_PAGE = "/"
PATH_SOCKET = "/ws"
MAX_MESSAGE = 4096          # bytes a client may send in one message
MAX_BUFFER = 1 << 20        # bytes queued to one client before its messages are skipped
COMMANDS = ("relearn",)
WILDCARD_HOSTS = ("", "0.0.0.0", "::")
DEFAULT_PORTS = {"http": 80, "https": 443}
MAX_ORIGINS_KEPT = 64       # refused origins counted (and logged) one by one; the rest together
OTHER_ORIGINS = "(other origins)"


def is_loopback_host(name: str) -> bool:
    """Whether ``name`` (a host name or address, brackets allowed) names this machine's loopback."""
    name = name.strip("[]").lower()
    if name == "localhost" or name.endswith(".localhost"):
        return True
    try:
        address = ipaddress.ip_address(name)
    except ValueError:
        return False
    mapped = getattr(address, "ipv4_mapped", None)
    return (mapped or address).is_loopback


def _is_address(name: str) -> bool:
    try:
        ipaddress.ip_address(name.strip("[]"))
        return True
    except ValueError:
        return False


def parse_origin(text: str) -> tuple[str, str, int]:
    """``"http://host:port"`` -> ``(scheme, host, port)``, lower-case, the scheme's default
    port filled in; ValueError for anything else (a path, a query, another scheme)."""
    try:
        parts = urlsplit(text.strip())
        port = parts.port
    except ValueError:
        raise ValueError(f"origin {text!r} is not scheme://host[:port]") from None
    if parts.scheme not in DEFAULT_PORTS or not parts.hostname or parts.path not in ("", "/") \
            or parts.query or parts.fragment or parts.username is not None:
        raise ValueError(f"origin {text!r} is not http(s)://host[:port] (no path, e.g. http://studio.lan:8765)")
    return parts.scheme, parts.hostname.lower(), port or DEFAULT_PORTS[parts.scheme]


def _split_host(value: str) -> tuple[str, int | None]:
    """A ``Host`` header -> ``(host, port)``; ValueError when it is not one."""
    parts = urlsplit("//" + value.strip())
    port = parts.port                            # ValueError for a bad port
    if not parts.hostname or parts.path or parts.query or parts.username is not None:
        raise ValueError(value)
    return parts.hostname.lower(), port


class PageAccess:
    """Who may load the page and open its socket (see the module docstring). ``check`` gives
    None (allowed) or why not; ``refused`` counts the refusals by kind, ``origins`` by origin."""

    def __init__(self, host: str, allowed_origins: Iterable[str] = (), token: str | None = None):
        self.host = host.strip("[]").lower()
        self.port = 0
        self.token = token
        self.allowed = {parse_origin(o) for o in allowed_origins}
        self.refused: collections.Counter = collections.Counter()
        self.origins: collections.Counter = collections.Counter()
        self._names = {socket.gethostname().lower(), socket.getfqdn().lower()} if self.host in WILDCARD_HOSTS else set()

    def _host_ok(self, host: str) -> bool:
        if is_loopback_host(host) or host == self.host or any(host == o[1] for o in self.allowed):
            return True
        return self.host in WILDCARD_HOSTS and (_is_address(host) or host in self._names)

    def own_origins(self, host_header: tuple[str, int | None]) -> set[tuple[str, str, int]]:
        names = {"127.0.0.1", "localhost", "::1"} | ({self.host} if self.host not in WILDCARD_HOSTS else set())
        own = {(scheme, n, self.port) for scheme in ("http", "https") for n in names}
        host, port = host_header
        own |= {("http", host, port or 80), ("https", host, port or 443)}     # the page as the browser loaded it
        return own

    def check(self, path: str, headers, peer) -> str | None:
        """None when the request may go on, else the refusal's kind: ``host``, ``token``,
        ``origin`` or ``no_origin``."""
        hosts = headers.get_all("Host")
        try:
            host = _split_host(hosts[0]) if len(hosts) == 1 else None
        except ValueError:
            host = None
        if host is None or not self._host_ok(host[0]):
            return "host"
        if self.token is not None:
            given = parse_qs(urlsplit(path).query).get("token", [""])
            if len(given) != 1 or not secrets.compare_digest(given[0].encode(), self.token.encode()):
                return "token"
        if urlsplit(path).path != PATH_SOCKET:
            return None
        origins = headers.get_all("Origin")
        if not origins:
            peer_host = peer[0] if isinstance(peer, tuple) and peer else ""
            return None if is_loopback_host(str(peer_host)) else "no_origin"
        try:
            origin = parse_origin(origins[0]) if len(origins) == 1 else None
        except ValueError:
            origin = None
        if origin is not None and (origin in self.allowed or origin in self.own_origins(host)):
            return None
        return "origin"

    def refuse(self, kind: str, headers) -> str:
        """Count the refusal (and log the first from each origin); the text of the 403."""
        self.refused[kind] += 1
        if kind == "origin":
            origin = ",".join(headers.get_all("Origin"))[:200]
            if origin not in self.origins and len(self.origins) >= MAX_ORIGINS_KEPT:
                origin = OTHER_ORIGINS            # a client inventing origins cannot grow the table
            self.origins[origin] += 1
            if self.origins[origin] == 1:
                log.warning("live page: refused a WebSocket from origin %r (not this page's; add it to "
                            "[live] allowed_origins to let that site read the session)", origin)
            return "forbidden: this page's socket serves its own page only\n"
        if self.refused[kind] == 1:
            log.warning("live page: refused a request (%s): %s", kind, {
                "host": f"Host {','.join(headers.get_all('Host'))[:200]!r} is not this server's",
                "token": "no token or a wrong one", "no_origin": "no Origin, from another machine"}[kind])
        return {"host": "forbidden: unknown Host\n", "token": "forbidden: the page's URL carries a token; "
                "use the URL swarmcap live printed\n", "no_origin": "forbidden: no Origin\n"}[kind]


class LiveServer:
    """The page and its WebSocket on ``host:port`` (0: a free port, see ``port``), in a
    thread of its own. ``hello`` is sent to each new client; ``on_command(name)`` is
    called (from the server's thread) for each valid command. allowed_origins: web
    origins besides the page's own whose pages may open the socket
    (``http://host:port``). Off loopback the page and socket need ``token`` (random
    unless given), which ``url`` carries."""

    def __init__(self, host: str, port: int, page: bytes, hello: dict | None = None, on_command=None,
                 allowed_origins: Iterable[str] = (), token: str | None = None):
        self.host, self.port = host, int(port)
        if token is None and not is_loopback_host(host):
            token = secrets.token_urlsafe(24)
        self.access = PageAccess(host, allowed_origins, token)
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
    def token(self) -> str | None:
        return self.access.token

    @property
    def url(self) -> str:
        """The page's address (with its token off loopback; this machine's name when serving
        on every interface)."""
        host = socket.gethostname() if self.host in WILDCARD_HOSTS else self.host
        host = f"[{host}]" if ":" in host else host
        query = f"?token={self.token}" if self.token else ""
        return f"http://{host}:{self.port}{PATH_PAGE}{query}"

    def stats(self) -> dict:
        """Counters for the session's summary: messages sent and skipped, commands refused,
        messages that could not be encoded, requests refused (by kind, and by origin)."""
        return {"clients": len(self.clients), "sent": self.sent, "skipped": self.skipped,
                "commands_refused": self.refused, "unsendable": self.unsendable,
                "requests_refused": dict(self.access.refused), "origins_refused": dict(self.access.origins),
                "token": self.token is not None}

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
            self.port = self.access.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            await self._stop.wait()

    # ------------------------------------------------------------ HTTP and WebSocket
    def _http(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        refused = self.access.check(request.path, request.headers, connection.remote_address)
        if refused is not None:
            return connection.respond(HTTPStatus.FORBIDDEN, self.access.refuse(refused, request.headers))
        path = request.path.split("?", 1)[0]
        if path == PATH_SOCKET:
            return None                    # the WebSocket handshake goes on
        if path in (PATH_PAGE, "/index.html"):
            # no framing by other sites (a click-jacked re-learn), no token in a Referer
            headers = Headers([("Content-Type", "text/html; charset=utf-8"), ("Content-Length", str(len(self.page))),
                               ("Cache-Control", "no-store"), ("Connection", "close"),
                               ("X-Frame-Options", "DENY"), ("Content-Security-Policy", "frame-ancestors 'none'"),
                               ("Referrer-Policy", "no-referrer")])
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
