"""A coordinator's link to one worker: a DEALER socket and the monitor socket that tells
what happens to its connection (``Link.event``).

The coordinator and ``probe`` open their links alike (``open_link``). A connection that
the kernel joined to itself is cut at once: reconnecting to a worker on this host whose
port lies in the ephemeral range, the socket may be given that very port as its own,
and TCP's simultaneous open then connects it to itself, holding the port so that the
worker could not bind it. Its handshake with itself and its end are not reported.
"""
from __future__ import annotations

import enum
import os
import socket
import struct
from dataclasses import dataclass

import zmq
from zmq.utils.monitor import recv_monitor_message

#: why a worker cannot be used, by the handshake event that told
HANDSHAKE_REASONS = {
    zmq.EVENT_HANDSHAKE_FAILED_AUTH: "refused our key (CURVE handshake refused: is this coordinator's public key "
                                     "in the worker's --allow folder, and --server-key the worker's?)",
    zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL: "wrong protocol (the ZeroMQ handshake failed: not a swarmcap worker, or "
                                         "one with CURVE keys where this coordinator has none, or the reverse)",
    zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL: "wrong protocol (the handshake failed without detail: not a ZeroMQ "
                                          "peer, or keys on one side only)",
}

#: the socket events a link is watched for
MONITOR_EVENTS = (zmq.EVENT_CONNECTED | zmq.EVENT_DISCONNECTED | zmq.EVENT_HANDSHAKE_SUCCEEDED
                  | zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
                  | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL)


class LinkEvent(enum.Enum):
    """What a monitor message means for the link."""

    NONE = "none"                    # nothing to act on (a connection made; the handshake follows)
    SELF_CONNECTED = "self"          # joined to itself: cut, and ZeroMQ reconnects through another port
    DISCONNECTED = "disconnected"
    HANDSHAKE_OK = "handshake_ok"
    HANDSHAKE_FAILED = "handshake_failed"


def handshake_reason(event: int) -> str:
    return HANDSHAKE_REASONS.get(event, f"handshake failed ({zmq.Event(event).name})")


def cut_self_connection(fd: int) -> bool:
    """Whether the TCP connection on ``fd`` (the value of a ``zmq.EVENT_CONNECTED``) is joined
    to itself (its local address is its peer's); if so it is shut down, which frees the
    port and makes ZeroMQ reconnect (through another port) after its reconnect interval.
    A descriptor that is no longer a socket (the connection already closed) gives False."""
    try:
        sock = socket.socket(fileno=os.dup(fd))
    except OSError:
        return False
    try:
        if sock.type != socket.SOCK_STREAM or sock.getsockname() != sock.getpeername():
            return False
        # the duplicate shares the connection: with no lingering, ZeroMQ's close (on the end of
        # reading) resets it, which leaves no TIME_WAIT on the port (a FIN would, for 60 s)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        sock.shutdown(socket.SHUT_RD)
        return True
    except OSError:
        return False
    finally:
        sock.close()                          # the duplicate only; ZeroMQ closes its own


@dataclass
class Link:
    """The sockets to one worker; ``self_connects`` counts the connections cut for joining themselves."""

    endpoint: str
    sock: zmq.Socket
    monitor: zmq.Socket
    self_connected: bool = False      # the connection now ending was joined to itself
    self_connects: int = 0

    def event(self) -> tuple[LinkEvent, str]:
        """Read one monitor message: ``(what it means, why the handshake failed or "")``."""
        message = recv_monitor_message(self.monitor)
        event = message["event"]
        if event == zmq.EVENT_CONNECTED:
            self.self_connected = cut_self_connection(message["value"])
            if self.self_connected:
                self.self_connects += 1
                return LinkEvent.SELF_CONNECTED, ""
            return LinkEvent.NONE, ""
        if event == zmq.EVENT_DISCONNECTED:
            if self.self_connected:
                self.self_connected = False
                return LinkEvent.NONE, ""
            return LinkEvent.DISCONNECTED, ""
        if self.self_connected:
            return LinkEvent.NONE, ""         # the handshake with itself, on the connection being cut
        if event == zmq.EVENT_HANDSHAKE_SUCCEEDED:
            return LinkEvent.HANDSHAKE_OK, ""
        return LinkEvent.HANDSHAKE_FAILED, handshake_reason(event)

    def close(self) -> None:
        self.monitor.close(0)
        self.sock.close(0)


def open_link(ctx: zmq.Context, endpoint: str, keys, max_bytes: int, immediate: bool = True,
              reconnect_max_ms: int | None = 1000, send_hwm: int | None = 4) -> Link:
    """A DEALER connecting to ``endpoint`` (CURVE client with ``keys``; None: plain TCP) that
    receives no message part over ``max_bytes`` (a larger one cuts the connection).
    immediate: never queue a message for a worker that is not connected."""
    sock = ctx.socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    if immediate:
        sock.setsockopt(zmq.IMMEDIATE, 1)
    sock.setsockopt(zmq.RECONNECT_IVL, 100)
    if reconnect_max_ms is not None:
        sock.setsockopt(zmq.RECONNECT_IVL_MAX, reconnect_max_ms)
    sock.setsockopt(zmq.MAXMSGSIZE, max_bytes)
    if send_hwm is not None:
        sock.setsockopt(zmq.SNDHWM, send_hwm)
    if keys is not None:
        keys.make_client(sock)
    monitor = sock.get_monitor_socket(MONITOR_EVENTS)
    sock.connect(endpoint)
    return Link(endpoint=endpoint, sock=sock, monitor=monitor)
