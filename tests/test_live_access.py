"""Who may read a live session: the page's server refuses other sites' pages (``Origin``),
DNS rebinding (``Host``) and, off loopback, requests without the page's token.

Browsers let any page open a WebSocket anywhere, so without these checks every page open
in the user's browser could read the poses and the camera pictures and send ``relearn``.
The real page in headless Chromium, and a foreign page beside it, are in tests/test_live.py.
"""
import http.client
import json
import logging
import socket
import time

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from swarmcap.live.config import LiveConfig
from swarmcap.live.websocket import LiveServer, PageAccess

PAGE = b"<!DOCTYPE html><title>swarmcap live</title>"


@pytest.fixture
def server():
    commands = []
    s = LiveServer("127.0.0.1", 0, PAGE, {"joints": ["pelvis"]}, on_command=commands.append).start()
    s.commands = commands
    yield s
    s.close()


def _socket(server, origin=None, query="", host="127.0.0.1"):
    """A WebSocket client of ``server`` sending ``origin``; returns (hello, whether relearn was taken)."""
    kw = {"origin": origin} if origin is not None else {}
    with connect(f"ws://{host}:{server.port}/ws{query}", open_timeout=5, **kw) as ws:
        hello = json.loads(ws.recv(timeout=5))
        ws.send(json.dumps({"command": "relearn"}))
        t0 = time.monotonic()
        while not server.commands and time.monotonic() - t0 < 5:
            time.sleep(0.02)
    return hello


def _status(port, path="/", host=None, origin=None, upgrade=False):
    """The status of a plain HTTP request (a WebSocket handshake when ``upgrade``) with these headers."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    headers = {}
    if upgrade:
        headers.update({"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Version": "13",
                        "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="})
    if origin:
        headers["Origin"] = origin
    if host is not None:
        conn.putrequest("GET", path, skip_host=True)
        conn.putheader("Host", host)
    else:
        conn.putrequest("GET", path)
    for k, v in headers.items():
        conn.putheader(k, v)
    conn.endheaders()
    try:
        return conn.getresponse().status
    finally:
        conn.close()


def test_a_foreign_origin_is_refused_counted_and_logged_once(server, caplog):
    with caplog.at_level(logging.WARNING, logger="swarmcap.live.websocket"):
        for _ in range(3):
            with pytest.raises(InvalidStatus) as refused:
                _socket(server, origin="http://evil.example")
            assert refused.value.response.status_code == 403
        # another port of this very host is another site
        with pytest.raises(InvalidStatus):
            _socket(server, origin=f"http://127.0.0.1:{server.port + 1}")
        with pytest.raises(InvalidStatus):
            _socket(server, origin="null")             # a sandboxed frame, a file:// page
    assert server.commands == [], "a refused client's relearn was taken"
    stats = server.stats()
    assert stats["origins_refused"] == {"http://evil.example": 3, f"http://127.0.0.1:{server.port + 1}": 1, "null": 1}
    assert stats["requests_refused"] == {"origin": 5}
    logged = [r.getMessage() for r in caplog.records if "origin" in r.getMessage()]
    assert len(logged) == 3 and sum("evil.example" in m for m in logged) == 1, logged


def test_a_client_inventing_origins_cannot_grow_the_counts_without_bound(server):
    from swarmcap.live.websocket import MAX_ORIGINS_KEPT, OTHER_ORIGINS

    for k in range(MAX_ORIGINS_KEPT + 20):
        assert _status(server.port, "/ws", origin=f"http://site{k}.example", upgrade=True) == 403
    origins = server.stats()["origins_refused"]
    assert len(origins) == MAX_ORIGINS_KEPT + 1 and origins[OTHER_ORIGINS] == 20
    assert server.stats()["requests_refused"] == {"origin": MAX_ORIGINS_KEPT + 20}


def test_the_pages_own_origins_a_listed_one_and_a_local_script_are_accepted():
    commands = []
    s = LiveServer("127.0.0.1", 0, PAGE, {"joints": ["pelvis"]}, on_command=commands.append,
                   allowed_origins=["https://studio.example:8443"]).start()
    s.commands = commands
    try:
        for origin in (f"http://127.0.0.1:{s.port}", f"http://localhost:{s.port}", "https://studio.example:8443",
                       None):
            commands.clear()
            assert _socket(s, origin=origin)["joints"] == ["pelvis"]
            assert commands == ["relearn"], origin
        assert _socket(s, origin=f"http://localhost:{s.port}", host="localhost")["type"] == "hello"
        assert s.stats()["requests_refused"] == {}
    finally:
        s.close()


def test_a_rebinding_host_is_refused_for_the_page_and_the_socket(server):
    port = server.port
    own = f"http://127.0.0.1:{port}"
    assert _status(port) == 200
    assert _status(port, host=f"localhost:{port}") == 200
    assert _status(port, host=f"[::1]:{port}") == 200
    # a DNS-rebinding page is same-origin with its own name: the browser sends that name as Host
    assert _status(port, host=f"evil.example:{port}") == 403
    assert _status(port, host="evil.example") == 403
    assert _status(port, "/ws", host=f"evil.example:{port}", origin=f"http://evil.example:{port}", upgrade=True) == 403
    assert _status(port, "/ws", host=f"127.0.0.1:{port}", origin=own, upgrade=True) == 101
    assert server.stats()["requests_refused"] == {"host": 3}


def test_off_loopback_the_page_and_the_socket_need_the_token():
    commands = []
    s = LiveServer("0.0.0.0", 0, PAGE, {"joints": ["pelvis"]}, on_command=commands.append).start()
    s.commands = commands
    try:
        token = s.token
        assert token and len(token) >= 32
        assert s.url.endswith(f":{s.port}/?token={token}")
        port, own = s.port, f"http://127.0.0.1:{s.port}"
        assert _status(port) == 403
        assert _status(port, "/?token=" + "x" * len(token)) == 403
        assert _status(port, f"/?token={token}&token={token}") == 403
        assert _status(port, f"/?token={token}") == 200
        assert _status(port, "/ws", origin=own, upgrade=True) == 403
        with pytest.raises(InvalidStatus):
            _socket(s, origin=own)
        assert commands == []
        assert _socket(s, origin=own, query=f"?token={token}")["type"] == "hello"
        assert commands == ["relearn"]
        assert s.stats()["requests_refused"] == {"token": 5}
        assert s.stats()["token"] is True
    finally:
        s.close()
    # on loopback there is none
    s = LiveServer("127.0.0.1", 0, PAGE).start()
    try:
        assert s.token is None and "token" not in s.url
    finally:
        s.close()


class _Headers(dict):
    def get_all(self, key):
        return [v for k, v in self.items() if k.lower() == key.lower()]


def test_a_socket_with_no_origin_is_allowed_from_loopback_only():
    access = PageAccess("0.0.0.0", token="t")
    access.port = 8765
    headers = _Headers(Host="192.0.2.10:8765")
    assert access.check("/ws?token=t", headers, ("127.0.0.1", 50000)) is None
    assert access.check("/ws?token=t", headers, ("::ffff:127.0.0.1", 50000, 0, 0)) is None
    assert access.check("/ws?token=t", headers, ("192.0.2.7", 50000)) == "no_origin"
    headers["Origin"] = "http://192.0.2.10:8765"        # the page as loaded from the machine's address
    assert access.check("/ws?token=t", headers, ("192.0.2.7", 50000)) is None
    # a machine name that is not this one's, when serving on every interface
    assert access.check("/?token=t", _Headers(Host="evil.example:8765"), ("192.0.2.7", 1)) == "host"
    assert access.check("/?token=t", _Headers(Host=f"{socket.gethostname()}:8765"), ("192.0.2.7", 1)) is None


def test_allowed_origins_are_checked_in_the_settings():
    assert LiveConfig.from_table({"allowed_origins": ["http://studio.lan:8765"]}).allowed_origins == \
        ("http://studio.lan:8765",)
    for bad in (["studio.lan:8765"], ["http://studio.lan:8765/live"], ["ftp://studio.lan"], "http://studio.lan"):
        with pytest.raises(ValueError, match=r"live.toml: \[live\] allowed_origins"):
            LiveConfig.from_table({"allowed_origins": bad}, "live.toml")
