"""``ZmqExchange``: the sub-swarms' ``Exchange`` over ZeroMQ PUB/SUB, across processes and nodes.

Each node binds one PUB socket and connects one SUB socket to every peer's PUB. Both
calls are non-blocking, so sharing is asynchronous as in the paper: a swarm that
finishes an iteration goes on with the bests it has, never waiting for a peer.

A received best is kept when it belongs to this node's session and pose layout and to a
frame in ``[current, current + window]`` (``current``: the newest frame this node's
swarms published or collected for) and whose pose lies inside the joint limits. Anything
else is dropped and counted in ``stats`` under its reason (``late`` for an older frame,
``outside_window``, ``wrong_session``, ``layout``, ``outside_limits``, ``malformed``,
``version``, ``oversized``); nothing raises. The SUB socket accepts no message part
larger than a best has (``zmq.MAXMSGSIZE``); a larger one cuts its connection, counted
under ``connection_cut`` (as is a peer that leaves).

With ``lockstep``, a collect instead waits (at most ``wait_s``, after which a missing
swarm is given up for the rest of the frame; at once for the swarms of a peer that
disconnects) until every swarm of ``expect(...)`` has published its best of the same
exchange round, and hands out exactly those bests: the run then does not depend on
timing, so the same seed gives the same poses on any number of processes (at the price
of waiting for the slowest). While it waits, a node publishes its own bests of the frame
again every ``REPUBLISH_S``: PUB/SUB drops what was sent before a subscription was up,
and a peer that joined late would otherwise wait for a best that never comes.

With ``keys`` (a ``swarmcap.net.security.NodeKeys``) the PUB socket is a CURVE server
and every SUB connection a CURVE client; peers are then ``(endpoint, public key)`` pairs.
"""
from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
import zmq

from ..swarm.exchange import BestsBoard
from .protocol import BEST_TOPIC, MAX_BEST_HEADER_BYTES, ProtocolError, decode, encode, pose_layout_id

log = logging.getLogger(__name__)

REPUBLISH_S = 0.02


@dataclass
class ExchangeStats:
    """Counters of one exchange; ``ages_ms``: the latest ages (publication to use, ms) of received bests."""

    sent: int = 0
    send_dropped: int = 0     # the PUB queue was full (high-water mark)
    received: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0
    dropped: collections.Counter = field(default_factory=collections.Counter)
    ages_ms: collections.deque = field(default_factory=lambda: collections.deque(maxlen=20000))
    exchange_s: float = 0.0   # time spent in publish() and collect()
    lockstep_timeouts: int = 0  # swarms given up for the rest of a frame after wait_s
    republished: int = 0        # own bests sent again while waiting in lockstep

    @property
    def malformed(self) -> int:
        return self.dropped["malformed"]

    @property
    def stale(self) -> int:
        return self.dropped["late"]

    def as_dict(self) -> dict:
        ages = np.asarray(self.ages_ms, dtype=float)
        return {"sent": self.sent, "send_dropped": self.send_dropped, "received": self.received,
                "bytes_sent": self.bytes_sent, "bytes_received": self.bytes_received,
                "dropped": dict(self.dropped), "exchange_s": self.exchange_s,
                "lockstep_timeouts": self.lockstep_timeouts, "republished": self.republished, "age_ms": _quantiles(ages)}


def _quantiles(values: np.ndarray) -> dict | None:
    if values.size == 0:
        return None
    q = np.percentile(values, [10, 25, 50, 75, 90])
    return {"count": int(values.size), "p10": q[0], "q1": q[1], "median": q[2], "q3": q[3], "p90": q[4]}




class ZmqExchange:
    """Publish to ``bind`` (e.g. ``tcp://127.0.0.1:5601``), subscribe to each of ``peers``.

    dim: pose size D; window: how many frames ahead of the current one a received best
    is kept for; session: the session id carried and required; layout: pose layout
    fingerprint (default swarmcap's); context: a ``zmq.Context`` to share; keys: CURVE;
    lockstep, wait_s: see the module docstring; lower, upper: the joint limits ``(D,)`` a
    received pose must lie within (default swarmcap's pose layout when ``dim`` is its size).
    """

    def __init__(self, bind: str, peers: Iterable = (), dim: int = 27, window: int = 2,
                 context: zmq.Context | None = None, hwm: int = 1000, session: str = "",
                 layout: str | None = None, keys=None,
                 lockstep: bool = False, wait_s: float = 1.0, lower=None, upper=None):
        from ..world.pose import LAYOUT

        self.dim = int(dim)
        if lower is None and upper is None and self.dim == LAYOUT.size:
            lower, upper = LAYOUT.lower, LAYOUT.upper
        self.lower = np.full(self.dim, -np.inf) if lower is None else np.asarray(lower, dtype=np.float64)
        self.upper = np.full(self.dim, np.inf) if upper is None else np.asarray(upper, dtype=np.float64)
        self.window = int(window)
        self.session = session
        self.layout = layout if layout is not None else pose_layout_id()
        self.keys = keys
        self._ctx = context or zmq.Context.instance()
        self._pub = self._ctx.socket(zmq.PUB)
        self._pub.setsockopt(zmq.SNDHWM, hwm)
        self._pub.setsockopt(zmq.LINGER, 0)
        if keys is not None:
            keys.make_server(self._pub)
        self._pub.bind(bind)
        self.endpoint = self._pub.getsockopt(zmq.LAST_ENDPOINT).decode()
        self._hwm = hwm
        self._sub, self._sub_monitor = self._new_sub()
        self._peers: dict[str, str | None] = {}
        self._peer_ids: dict[str, frozenset[int]] = {}
        self._board = BestsBoard()
        self._rounds: dict[tuple[int, int], dict[int, tuple[np.ndarray, float]]] = {}
        self._current = 0
        self._round = -1
        self._publishing = False
        self._expected: frozenset[int] = frozenset()
        self._gone: set[int] = set()
        self._own: dict[tuple[int, int], tuple[np.ndarray, float]] = {}   # this frame's own bests by (swarm, round)
        self.lockstep = bool(lockstep)
        self.wait_s = float(wait_s)
        self.abort: threading.Event | None = None     # set: a lockstep wait gives up at once (a newer frame came)
        self._lock = threading.Lock()
        self.stats = ExchangeStats()
        self.set_peers(peers)

    def _new_sub(self) -> tuple[zmq.Socket, zmq.Socket]:
        sub = self._ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.RCVHWM, self._hwm)
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.SUBSCRIBE, BEST_TOPIC)
        # the largest part of a best: its header or its pose; nothing larger is received
        sub.setsockopt(zmq.MAXMSGSIZE, max(MAX_BEST_HEADER_BYTES, 8 * self.dim, len(BEST_TOPIC)))
        # a peer that disconnects will publish nothing more: a lockstep wait stops waiting for it
        return sub, sub.get_monitor_socket(zmq.EVENT_DISCONNECTED)

    # ---------------------------------------------------------------- peers and sessions
    def connect(self, peer: str, public_key: str | None = None) -> None:
        if peer in self._peers:
            return
        if self.keys is not None:
            if not public_key:
                raise ValueError(f"peer {peer}: a CURVE exchange needs the peer's public key")
            self.keys.make_client(self._sub, public_key)
        self._sub.connect(peer)
        self._peers[peer] = public_key

    def set_peers(self, peers: Iterable) -> None:
        """Connect to new peers and disconnect from those no longer listed: ``endpoint``,
        ``(endpoint, key)`` or ``(endpoint, key, swarm ids it runs this frame)``."""
        wanted: dict[str, str | None] = {}
        self._peer_ids = {}
        for p in peers:
            endpoint, key = (p, None) if isinstance(p, str) else (p[0], p[1])
            wanted[endpoint] = key
            if not isinstance(p, str) and len(p) > 2:
                self._peer_ids[endpoint] = frozenset(int(i) for i in p[2])
        for endpoint in [e for e in self._peers if e not in wanted or wanted[e] != self._peers[e]]:
            try:
                self._sub.disconnect(endpoint)
            except zmq.ZMQError:
                pass
            del self._peers[endpoint]
        for endpoint, key in wanted.items():
            self.connect(endpoint, key)

    @property
    def peers(self) -> list[str]:
        return list(self._peers)

    def start_session(self, session: str, peers: Sequence = ()) -> None:
        """Forget the previous session's bests and peers; carry ``session`` from now on."""
        with self._lock:
            self._sub_monitor.close(0)
            self._sub.close(0)
            self._sub, self._sub_monitor = self._new_sub()
            self._peers = {}
            self._peer_ids = {}
            self._board.clear()
            self._rounds.clear()
            self._current = 0
            self._round, self._publishing = -1, False
            self._gone = set()
            self._own = {}
            self.session = session
            self.stats = ExchangeStats()
        self.set_peers(peers)

    def expect(self, swarm_ids: Iterable[int]) -> None:
        """The other swarms (on peers) whose bests a lockstep collect waits for."""
        self._expected = frozenset(int(i) for i in swarm_ids)

    # ---------------------------------------------------------------- Exchange protocol
    def publish(self, swarm_id: int, frame: int, pose: np.ndarray, fitness: float) -> None:
        """Send a best to the peers; this node's other swarms see it at once through the local board."""
        t0 = time.perf_counter()
        with self._lock:
            self._advance(int(frame))
            if not self._publishing:      # the first publication after a collect opens a round
                self._round += 1
                self._publishing = True
            rnd = self._round
            pose = np.array(pose, dtype=np.float64)
            self._record(int(swarm_id), int(frame), pose, float(fitness), rnd)
            if self.lockstep:
                self._own[(int(swarm_id), rnd)] = (pose, float(fitness))
        self._send(int(swarm_id), int(frame), pose, float(fitness), rnd)
        self.stats.exchange_s += time.perf_counter() - t0

    def _send(self, swarm_id: int, frame: int, pose: np.ndarray, fitness: float, rnd: int) -> None:
        frames = encode(swarm_id, frame, pose, fitness, self.session, self.layout, time.time(), rnd)
        try:
            self._pub.send_multipart(frames, flags=zmq.NOBLOCK)
            self.stats.sent += 1
            self.stats.bytes_sent += sum(len(f) for f in frames)
        except zmq.Again:
            self.stats.send_dropped += 1

    def collect(self, swarm_id: int, frame: int) -> list[tuple[np.ndarray, float]]:
        """Bests received so far for ``frame`` from swarms other than ``swarm_id``."""
        t0 = time.perf_counter()
        frame = int(frame)
        with self._lock:
            self._advance(frame)
            self._publishing = False
            self._drain()
            if self.lockstep:
                board = self._wait_round(frame, max(self._round, 0))
                out = [(p.copy(), f) for sid, (p, f) in sorted(board.items()) if sid != int(swarm_id)]
            else:
                out = self._board.others(swarm_id, frame)
        self.stats.exchange_s += time.perf_counter() - t0
        return out

    def _wait_round(self, frame: int, rnd: int) -> dict:
        board = self._rounds.setdefault((frame, rnd), {})
        end = time.monotonic() + self.wait_s
        republish = time.monotonic() + REPUBLISH_S
        poller = zmq.Poller()
        poller.register(self._sub, zmq.POLLIN)
        poller.register(self._sub_monitor, zmq.POLLIN)
        while True:
            self._peers_lost()
            missing = self._expected - self._gone - set(board)
            if not missing:
                return board
            if self.abort is not None and self.abort.is_set():
                return board
            now = time.monotonic()
            if now >= republish:
                for (sid, r), (pose, fit) in sorted(self._own.items(), key=lambda kv: kv[0][1]):
                    self._send(sid, frame, pose, fit, r)
                    self.stats.republished += 1
                republish = now + REPUBLISH_S
            left = min(end, republish, now + 0.01 if self.abort is not None else end) - now
            if left <= 0 or not poller.poll(max(1, int(left * 1000))):
                if time.monotonic() >= end:
                    self._gone |= missing
                    self.stats.lockstep_timeouts += len(missing)
                    log.warning("frame %d round %d: no best from swarms %s within %.0f ms; going on without them",
                                frame, rnd, sorted(missing), self.wait_s * 1e3)
                    return board
            self._drain()

    def _peers_lost(self) -> None:
        from zmq.utils.monitor import recv_monitor_message

        while self._sub_monitor.poll(0):
            event = recv_monitor_message(self._sub_monitor)
            endpoint = event.get("endpoint", b"")
            endpoint = endpoint.decode() if isinstance(endpoint, bytes) else str(endpoint)
            self.stats.dropped["connection_cut"] += 1
            ids = self._peer_ids.get(endpoint, frozenset())
            if ids - self._gone:
                self._gone |= ids
                self.stats.dropped["peer_lost"] += 1
                log.warning("peer %s disconnected: not waiting for swarms %s this frame", endpoint, sorted(ids))

    # ---------------------------------------------------------------- internals
    def _advance(self, frame: int) -> None:
        if frame > self._current:
            self._peers_lost()             # once a frame: disconnects (and cut connections) are counted
            self._current = frame
            self._round, self._publishing = -1, False
            self._gone = set()
            self._own = {}
            self._board.forget_before(frame)
            for key in [k for k in self._rounds if k[0] < frame]:
                del self._rounds[key]

    def _drain(self) -> None:
        stats = self.stats
        while True:
            try:
                frames = self._sub.recv_multipart(flags=zmq.NOBLOCK, copy=True)
            except zmq.Again:
                return
            now = time.time()
            stats.bytes_received += sum(len(f) for f in frames)
            try:
                msg = decode(frames, self.dim, self.layout)
            except ProtocolError as exc:
                stats.dropped[exc.reason] += 1
                log.debug("dropped an exchange message (%s): %s", exc.reason, exc)
                continue
            if msg.session != self.session:
                stats.dropped["wrong_session"] += 1
                continue
            if msg.frame < self._current:
                stats.dropped["late"] += 1
                continue
            if msg.frame > self._current + self.window:
                stats.dropped["outside_window"] += 1
                continue
            if not np.all((msg.pose >= self.lower) & (msg.pose <= self.upper)):
                stats.dropped["outside_limits"] += 1
                continue
            stats.received += 1
            if msg.sent > 0:
                stats.ages_ms.append((now - msg.sent) * 1e3)
            self._record(msg.swarm, msg.frame, msg.pose, msg.fitness, msg.round)

    def _record(self, swarm: int, frame: int, pose: np.ndarray, fitness: float, rnd: int) -> None:
        self._board.record(swarm, frame, pose, fitness)
        if self.lockstep:
            self._rounds.setdefault((frame, rnd), {})[swarm] = (pose, fitness)

    def close(self) -> None:
        self._pub.close(0)
        self._sub_monitor.close(0)
        self._sub.close(0)

    def __enter__(self) -> "ZmqExchange":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
