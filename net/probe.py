"""Asking workers for their status before a run (``swarmcap track --workers`` does, before
anything is prepared or written), through the same links as the coordinator's."""
from __future__ import annotations

import time
from typing import Sequence

import zmq

from .links import LinkEvent, open_link
from .protocol import MAX_HEADER_BYTES, TO_COORDINATOR, ProtocolError, WorkerStatus, pack, unpack


def probe(endpoints: Sequence[str], keys=None, timeout_s: float = 30.0,
          context: zmq.Context | None = None) -> dict[str, str | None]:
    """Ask each worker for its status as a coordinator would: ``{endpoint: None}`` for one
    that answered, else why it cannot be used (refused our key, wrong protocol, no answer
    within ``timeout_s``). Returns as soon as every worker has answered or failed its
    handshake; nothing else is sent."""
    ctx = context or zmq.Context.instance()
    out: dict[str, str | None] = {}
    links = {}
    poller = zmq.Poller()
    try:
        for e in endpoints:
            links[e] = open_link(ctx, e, keys, MAX_HEADER_BYTES, immediate=False, reconnect_max_ms=None,
                                 send_hwm=None)
            poller.register(links[e].sock, zmq.POLLIN)
            poller.register(links[e].monitor, zmq.POLLIN)
        by = {**{k.sock: (e, False) for e, k in links.items()}, **{k.monitor: (e, True) for e, k in links.items()}}
        end = time.monotonic() + timeout_s
        while len(out) < len(links) and time.monotonic() < end:
            for sock, _ in poller.poll(max(1, int(min(0.2, end - time.monotonic()) * 1000))):
                e, is_monitor = by[sock]
                if is_monitor:
                    _on_event(links[e], out)
                else:
                    _on_answer(e, sock.recv_multipart(), out)
        for e in links:
            out.setdefault(e, f"no answer within {timeout_s:g} s (nothing listening there, or unreachable)")
        return {e: out[e] for e in endpoints}
    finally:
        for link in links.values():
            link.close()


def _on_event(link, out: dict) -> None:
    event, reason = link.event()
    if event is LinkEvent.HANDSHAKE_OK:
        link.sock.send_multipart(pack("hello", ""), flags=zmq.NOBLOCK)
    elif event is LinkEvent.HANDSHAKE_FAILED and link.endpoint not in out:
        out[link.endpoint] = reason


def _on_answer(endpoint: str, frames: list[bytes], out: dict) -> None:
    if endpoint in out:
        return
    try:
        msg = unpack(frames, TO_COORDINATOR, MAX_HEADER_BYTES)
        if msg.kind != "status":
            raise ProtocolError(f"answered a hello with {msg.kind!r}")
        WorkerStatus.parse(msg.header)
        out[endpoint] = None
    except ProtocolError as exc:
        out[endpoint] = f"wrong protocol ({exc})"
