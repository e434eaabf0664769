"""The coordinator: one estimate per frame from sub-swarms running on worker daemons.

``Tracker(cameras, body, config, remote=on_workers(["tcp://h1:5601", ...]))`` hands its
frames to a ``Coordinator``, a ``swarmcap.track.subswarm_set.SubSwarmSet``. It opens a
session on every worker (cameras, body, settings, seed), then per frame spreads the ``config.swarms`` sub-swarm ids over the workers that are up,
sends each of them the observation (compact, see ``swarmcap.net.compact``) or the
images with the re-diversification centre, and returns the best of the answers that
arrived before the deadline (``config.cluster.deadline_ms`` after sending; the first
answer is always awaited). Each answer is already the best of all bests its worker had
received from the others, so that is the best of all bests. An answer whose pose is
outside the joint limits is dropped; the pose chosen is scored again here on the
observation the workers were sent (one evaluation), and when its claimed fitness is
wrong by more than rounding (``FITNESS_TOLERANCE``) the next best answer is taken.

Reaching the workers: a worker that refuses our key (CURVE handshake refused) or speaks
another protocol is known at the handshake and reported at once; one that does not
answer within ``connect_timeout_s`` is reported as silent. The run goes on with the
workers that set up the session (logged, and listed under ``unusable`` in
``summary()``); with none, ``ClusterError`` names each worker and why.

Faults, all counted in ``summary()``:

- a worker that disconnects (seen at once through the socket's events) or falls silent
  for ``timeout_s`` is dropped, and its sub-swarms go to the workers still up: lost in
  the first half of the deadline, the frame in flight is sent again to them with every
  sub-swarm (their work on it so far is abandoned), later it ends with their answers;
  if no answer at all can come any more, the frame is sent again to the workers that are up;
- a worker that comes back (or restarts) is given the session again and rejoins at the
  next frame after it is ready;
- a late answer (for a frame already decided) is dropped and counted;
- a connection to itself is cut at once (counted as ``self_connects``): reconnecting to a
  worker on this host whose port lies in the ephemeral range, the kernel may give the
  socket that very port as its own, and TCP's simultaneous open then joins the socket to
  itself and holds the port, so that the worker could not bind it;
- heartbeats go both ways from a background thread, so that a coordinator that pauses
  between frames keeps its session; a worker drops the session of a coordinator that
  fell silent.

Threads: the caller's thread encodes frames; one I/O thread owns the sockets.
"""
from __future__ import annotations

import collections
import logging
import os
import queue
import secrets
import socket
import struct
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np
import zmq

from ..track.subswarm_set import SetStep
from ..world.pose import LAYOUT
from . import compact
from .protocol import (MAX_ATTEMPTS, MAX_HEADER_BYTES, TO_COORDINATOR, ProtocolError, finite_array, get_int,
                       get_str, pack, pose_layout_id, unpack)
from .security import endpoint_host, is_loopback

log = logging.getLogger(__name__)

#: a claimed fitness may differ from the coordinator's own score of the same pose on the
#: same (decoded) observation by float32 rounding only
FITNESS_TOLERANCE = 1e-4

#: why a worker cannot be used, by the handshake event that told
HANDSHAKE_REASONS = {
    zmq.EVENT_HANDSHAKE_FAILED_AUTH: "refused our key (CURVE handshake refused: is this coordinator's public key "
                                     "in the worker's --allow folder, and --server-key the worker's?)",
    zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL: "wrong protocol (the ZeroMQ handshake failed: not a swarmcap worker, or "
                                         "one with CURVE keys where this coordinator has none, or the reverse)",
    zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL: "wrong protocol (the handshake failed without detail: not a ZeroMQ "
                                          "peer, or keys on one side only)",
}


#: the socket events a coordinator's worker sockets are watched for
MONITOR_EVENTS = (zmq.EVENT_CONNECTED | zmq.EVENT_DISCONNECTED | zmq.EVENT_HANDSHAKE_SUCCEEDED
                  | zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
                  | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL)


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


class ClusterError(RuntimeError):
    """The workers cannot give an estimate (none reachable, none answered, all refused)."""


@dataclass(frozen=True)
class WorkerAnswer:
    """One worker's answer to a frame: its sub-swarm ids, best fitness, each swarm's best
    fitness after the initial evaluation (before any sharing), ms to decode the frame and
    to optimise, evaluations, bests received from peers, seconds spent exchanging."""

    worker: str
    swarm_ids: tuple[int, ...]
    fitness: float
    init_fitness: tuple[float, ...]
    optimise_ms: float
    evaluations: int
    decode_ms: float = float("nan")
    received: int = 0
    exchange_s: float = 0.0


@dataclass(frozen=True)
class ClusterFrame:
    """How one frame went on the workers.

    answered: workers (endpoints) whose answer arrived in time; missing: workers given
    sub-swarms that did not answer in time; assignment: ``(worker, swarm ids)`` pairs;
    best_worker: whose answer was the estimate; wait_ms: sending to estimate;
    deadline_hit: the deadline ended the frame; bytes_out / bytes_in: control bytes
    sent to / received from the workers for this frame; answers: the answers in time
    (``WorkerAnswer``); resent: the frame was sent a second time.
    """

    frame: int
    answered: tuple[str, ...]
    missing: tuple[str, ...]
    assignment: tuple[tuple[str, tuple[int, ...]], ...]
    best_worker: str
    wait_ms: float
    deadline_hit: bool
    bytes_out: int
    bytes_in: int
    answers: tuple[WorkerAnswer, ...] = ()
    resent: bool = False


def assign(swarms: int, workers: Sequence[str]) -> dict[str, tuple[int, ...]]:
    """Contiguous blocks of the ids ``0..swarms-1`` over ``workers``, sizes differing by at most one."""
    if not workers:
        return {}
    n = min(len(workers), swarms)
    base, extra = divmod(swarms, n)
    out, start = {}, 0
    for i, w in enumerate(workers[:n]):
        size = base + (1 if i < extra else 0)
        out[w] = tuple(range(start, start + size))
        start += size
    return out


def _answer(worker: str, fitness: float, h: dict) -> WorkerAnswer:
    """A ``WorkerAnswer`` from a result header (fields it lacks or garbles become empty / NaN)."""
    def floats(key):
        v = h.get(key)
        return tuple(float(x) for x in v if isinstance(x, (int, float))) if isinstance(v, list) else ()

    def number(table, key, default=float("nan")):
        v = table.get(key) if isinstance(table, dict) else None
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else default

    ms, ex = h.get("ms"), h.get("exchange")
    ev = h.get("evaluations")
    return WorkerAnswer(worker=worker, swarm_ids=tuple(int(i) for i in floats("swarm_ids")), fitness=fitness,
                        init_fitness=floats("init_fitness"), optimise_ms=number(ms, "optimise"),
                        evaluations=int(ev) if isinstance(ev, int) and ev >= 0 else 0,
                        decode_ms=number(ms, "decode"), received=int(number(ex, "received", 0.0)),
                        exchange_s=number(ex, "s", 0.0))


def session_fields(cameras, body, config, preprocess=None) -> dict:
    """The header fields of a ``session`` message: pose layout, settings, seed, rig."""
    c = config.cluster
    fields = {"layout": pose_layout_id(), "dim": LAYOUT.size, "swarm": asdict(config.swarm_config()),
              "fitness": asdict(config.fitness), "scale": float(config.scale), "seed": int(config.seed),
              "sigma": [float(s) for s in config.sigma], "send": c.send, "window": int(c.window),
              "lockstep": bool(c.lockstep), "lockstep_wait_ms": float(c.lockstep_wait_ms),
              "heartbeat_s": float(c.heartbeat_s), "timeout_s": float(c.timeout_s),
              **compact.rig_fields(cameras, body)}
    if c.send == "images":
        from ..vision.preprocess import PreprocessConfig

        fields["preprocess"] = asdict(preprocess or PreprocessConfig())
    return fields


def _check_status(h: dict) -> None:
    """A worker's status must name its bests port, host and key sanely: peers get them."""
    import re

    get_int(h, "publish_port", 1, 65535)
    host = get_str(h, "publish_host", 255)
    if host and not re.fullmatch(r"[A-Za-z0-9_.:\[\]-]+", host):
        raise ProtocolError(f"publish_host {host[:80]!r} is not a host name or address")
    key = h.get("public_key")
    if key is not None and not (isinstance(key, str) and len(key) == 40):
        raise ProtocolError("public_key must be 40 Z85 characters or null")
    get_str(h, "busy_session", 64)


@dataclass
class _Worker:
    endpoint: str
    sock: zmq.Socket
    monitor: zmq.Socket
    state: str = "connecting"       # connecting -> setup -> ready; dead; refused (by us or the worker)
    last_heard: float = 0.0
    last_sent: float = 0.0
    setup_since: float = 0.0
    joined: bool = False
    publish: str | None = None
    public_key: str | None = None
    reason: str = ""
    handshake_failed: bool = False
    self_connected: bool = False    # the connection now ending was joined to itself (cut)
    self_connects: int = 0
    answered: int = 0
    missing: int = 0
    ended: dict | None = None
    status: dict = field(default_factory=dict)


@dataclass
class _Flight:
    frame: int
    center: np.ndarray
    data: dict
    buffers: list
    reply: queue.Queue
    assignment: dict[str, tuple[int, ...]] = field(default_factory=dict)
    sent_at: float = 0.0
    deadline: float = 0.0
    answers: dict = field(default_factory=dict)
    bytes_out: int = 0
    bytes_in: int = 0
    resent: bool = False
    attempt: int = 0
    first_sent: float = 0.0
    deadline_hit: bool = False
    decided_at: float = 0.0


class Coordinator:
    """Sessions on ``workers`` (endpoints such as ``tcp://10.0.0.2:5601``) for one tracking run.

    cameras: full-size ``CameraGroup``; body: ``Body``; config: ``TrackerConfig`` (its
    ``cluster`` table sets deadline, heartbeats, what is sent); backgrounds, preprocess:
    for ``send = "images"`` (the workers subtract the backgrounds); keys: a
    ``swarmcap.net.security.ClientKeys`` for CURVE (None: plain TCP, loopback only
    unless ``insecure``); score: ``score(observation, poses (N, D)) -> (N,)``, the
    fitness that checks the pose chosen per frame (None: answers are taken as claimed).
    """

    def __init__(self, workers: Sequence[str], cameras, body, config, backgrounds=None, preprocess=None,
                 keys=None, insecure: bool = False, context: zmq.Context | None = None, score=None):
        workers = [w.strip() for w in workers if w.strip()]
        if not workers:
            raise ValueError("workers: give at least one endpoint, e.g. tcp://127.0.0.1:5601")
        if len(set(workers)) != len(workers):
            raise ValueError(f"workers: an endpoint is listed twice in {workers}")
        if keys is None and not insecure:
            remote = [w for w in workers if not is_loopback(w)]
            if remote:
                raise ValueError(f"workers {', '.join(remote)} are not on loopback: give keys (--key and "
                                 "--server-key, see `swarmcap keys`) or allow plain TCP with --insecure")
        self.config = config
        self.cluster = config.cluster
        self.cameras = cameras
        self.session = secrets.token_hex(16)
        self.keys = keys
        self.needs = self.cluster.send
        self._score = score
        # what a worker sends: a JSON header and at most one pose; nothing larger is received
        self.max_frame_bytes = max(MAX_HEADER_BYTES, 8 * LAYOUT.size)
        self.max_bytes = min(int(self.cluster.max_message_mb * 1024 * 1024), MAX_HEADER_BYTES + 8 * LAYOUT.size)
        self._session_fields = session_fields(cameras, body, config, preprocess)
        self._session_buffers: list[bytes] = []
        if self.cluster.send == "images" and backgrounds is not None:
            self._session_buffers = [compact._png(b) for b in backgrounds]
        self._ctx = context or zmq.Context()
        self._own_ctx = context is None
        self._workers: dict[str, _Worker] = {}
        for endpoint in workers:
            self._workers[endpoint] = self._connect(endpoint)
        self._wake_addr = f"inproc://swarmcap-coordinator-{id(self)}"
        self._wake_in = self._ctx.socket(zmq.PAIR)
        self._wake_in.bind(self._wake_addr)
        self._wake_out = self._ctx.socket(zmq.PAIR)
        self._wake_out.connect(self._wake_addr)
        self._wake_lock = threading.Lock()
        self._commands: queue.Queue = queue.Queue()
        self._flight: _Flight | None = None
        self._stop = threading.Event()
        self._setup_done = threading.Event()
        self._first_ready: float | None = None
        self.counters: collections.Counter = collections.Counter()
        self.dropped: collections.Counter = collections.Counter()
        self.frames: list[ClusterFrame] = []
        self._started = time.monotonic()
        self.setup_unusable: dict[str, str] = {}
        self._io = threading.Thread(target=self._io_loop, name="swarmcap-coordinator-io", daemon=True)
        self._io.start()
        self._wait_for_setup()

    # ---------------------------------------------------------------- sockets
    def _connect(self, endpoint: str) -> _Worker:
        sock = self._ctx.socket(zmq.DEALER)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.IMMEDIATE, 1)          # never queue for a worker that is not connected
        sock.setsockopt(zmq.RECONNECT_IVL, 100)
        sock.setsockopt(zmq.RECONNECT_IVL_MAX, 1000)
        sock.setsockopt(zmq.MAXMSGSIZE, self.max_frame_bytes)     # larger: the connection is cut (counted)
        sock.setsockopt(zmq.SNDHWM, 4)
        if self.keys is not None:
            self.keys.make_client(sock)
        monitor = sock.get_monitor_socket(MONITOR_EVENTS)
        sock.connect(endpoint)
        return _Worker(endpoint=endpoint, sock=sock, monitor=monitor)

    def _send(self, w: _Worker, kind: str, fields: dict | None = None, buffers=()) -> int:
        frames = pack(kind, self.session, fields, buffers)
        try:
            w.sock.send_multipart(frames, flags=zmq.NOBLOCK)
        except zmq.Again:
            if kind in ("frame", "session"):
                self.counters["send_failed"] += 1
            return 0
        w.last_sent = time.monotonic()
        return sum(len(f) for f in frames)

    def _wake(self) -> None:
        with self._wake_lock:
            self._wake_out.send(b"")

    # ---------------------------------------------------------------- public API
    @property
    def workers(self) -> list[str]:
        return list(self._workers)

    def states(self) -> dict[str, str]:
        return {e: w.state for e, w in self._workers.items()}

    def unusable(self) -> dict[str, str]:
        """Workers that could not be used, with why (refused our key, no answer, wrong protocol, ...)."""
        return {e: w.reason or w.state for e, w in self._workers.items() if w.state != "ready"}

    def _wait_for_setup(self) -> None:
        c = self.cluster
        self._setup_done.wait(max(c.setup_timeout_s, c.connect_timeout_s) + 1.0)
        if not self._ready():
            reasons = "; ".join(f"{e}: {why}" for e, why in self.unusable().items())
            self.close()
            raise ClusterError(f"no usable worker: {reasons}")
        bad = self.unusable()
        if bad:
            log.warning("going on with %d of %d workers; not usable: %s", len(self._ready()), len(self._workers),
                        "; ".join(f"{e}: {why}" for e, why in bad.items()))
        self.setup_unusable = bad

    def step(self, frame: int, center: np.ndarray, observation=None, images=None, masks=None) -> SetStep:
        """One frame: send the observation (or images) and ``center (D,)``, return the estimate."""
        if self._stop.is_set():
            raise ClusterError("the coordinator is closed")
        if self.cluster.send == "observation":
            if observation is None:
                raise ValueError("send = 'observation' needs the frame's observation")
            data, buffers = compact.encode_observation(observation, self.config.fitness.d_max, self.cluster.compress)
        else:
            if images is None:
                raise ValueError("send = 'images' needs the frame's images")
            data, buffers = compact.encode_images(images, masks)
        reply: queue.Queue = queue.Queue()
        center = np.ascontiguousarray(center, dtype="<f8")
        flight = _Flight(frame=int(frame), center=center, data=data, buffers=buffers, reply=reply)
        self._commands.put(flight)
        self._wake()
        seen = None
        if self._score is not None and self.cluster.send == "observation":
            # made while the workers optimise: the very observation they score on
            seen = compact.as_received(observation, self.config.fitness.d_max)
        out = reply.get()
        if isinstance(out, Exception):
            raise out
        return self._choose(out, seen)

    def _choose(self, f: _Flight, seen) -> SetStep:
        """The estimate of a decided frame: the best answer whose claimed fitness holds up
        when scored here on ``seen`` (the decoded observation; None: taken as claimed)."""
        order = sorted(f.answers, key=lambda e: f.answers[e][0])
        best, checked = order[0], 0
        fitness, pose, _ = f.answers[best]
        if seen is not None:
            rescored = {}
            for e in order:
                claimed, p, _ = f.answers[e]
                own = float(self._score(seen, p[None])[0])
                checked += 1
                rescored[e] = own
                if abs(own - claimed) <= FITNESS_TOLERANCE * max(1.0, abs(own)):
                    best, fitness, pose = e, claimed, p
                    break
                self.counters["fitness_mismatches"] += 1
                log.warning("frame %d: %s claimed fitness %.6f, scored here %.6f; taking the next answer",
                            f.frame, e, claimed, own)
            else:
                best = min(rescored, key=rescored.get)
                fitness, pose = rescored[best], f.answers[best][1]
        self.counters["rescored"] += checked
        missing = tuple(e for e in f.assignment if e not in f.answers)
        for e in missing:
            self._workers[e].missing += 1
        answers = tuple(_answer(e, fit, h) for e, (fit, _, h) in f.answers.items())
        evaluations = sum(a.evaluations for a in answers) + checked
        report = ClusterFrame(frame=f.frame, answered=tuple(e for e in f.assignment if e in f.answers),
                              missing=missing, assignment=tuple(f.assignment.items()), best_worker=best,
                              wait_ms=(f.decided_at - f.sent_at) * 1e3, deadline_hit=f.deadline_hit,
                              bytes_out=f.bytes_out, bytes_in=f.bytes_in, answers=answers, resent=f.resent)
        self.frames.append(report)
        return SetStep(pose=pose, fitness=fitness, evaluations=evaluations, report=report)

    def summary(self) -> dict:
        """Counters of the run for ``summary.json``."""
        frames = self.frames
        out = {
            "session": self.session, "workers": self.workers, "swarms": self.config.swarms,
            "deadline_ms": self.cluster.deadline_ms, "send": self.cluster.send, "compress": self.cluster.compress,
            "frames": len(frames),
            "frames_with_missing_worker": sum(1 for f in frames if f.missing),
            "frames_resent": sum(1 for f in frames if f.resent),
            "deadline_hits": sum(1 for f in frames if f.deadline_hit),
            "late_answers": self.counters["late_answers"],
            "rejoins": self.counters["rejoins"],
            "workers_lost": {k[5:]: v for k, v in self.counters.items() if k.startswith("lost_")},
            "sessions_refused": self.counters["refused"],
            "unusable": dict(self.setup_unusable),
            "answers_outside_limits": self.dropped["outside_limits"],
            "fitness_mismatches": self.counters["fitness_mismatches"],
            "rescored": self.counters["rescored"],
            "auth_failures": self.counters["auth_failures"],
            "send_failed": self.counters["send_failed"],
            "self_connects": self.counters["self_connects"],
            "dropped": dict(self.dropped),
            "bytes_per_frame": {
                "out_median": float(np.median([f.bytes_out for f in frames])) if frames else None,
                "in_median": float(np.median([f.bytes_in for f in frames])) if frames else None,
            },
            "per_worker": {e: {"state": w.state, "answered": w.answered, "missing": w.missing,
                               "reason": w.reason or None, "worker": w.ended} for e, w in self._workers.items()},
        }
        return out

    def close(self) -> None:
        """End the session on every worker (they answer with their counters), stop the I/O thread."""
        if self._stop.is_set():
            return
        self._commands.put("close")
        self._wake()
        self._io.join(timeout=10.0)
        self._stop.set()
        for w in self._workers.values():
            w.sock.close(0)
            w.monitor.close(0)
        self._wake_in.close(0)
        self._wake_out.close(0)
        if self._own_ctx:
            self._ctx.term()

    def __enter__(self) -> "Coordinator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------------- the I/O thread
    def _ready(self) -> list[str]:
        return [e for e, w in self._workers.items() if w.state == "ready"]

    def _publish_endpoint(self, w: _Worker) -> str | None:
        port = w.status.get("publish_port")
        if not isinstance(port, int):
            return None
        host = w.status.get("publish_host") or endpoint_host(w.endpoint)[1]
        return f"tcp://{host}:{port}"

    def _mark_lost(self, w: _Worker, how: str) -> None:
        if w.state in ("ready", "setup"):
            self.counters[f"lost_{how}"] += 1
            log.warning("worker %s lost (%s)", w.endpoint, how)
        w.state = "dead"

    def _on_message(self, w: _Worker, frames: list[bytes]) -> None:
        try:
            msg = unpack(frames, TO_COORDINATOR, self.max_bytes)
        except ProtocolError as exc:
            self.dropped[exc.reason] += 1
            if exc.reason == "version" and w.state == "connecting":
                w.reason = f"wrong protocol ({exc})"
            return
        now = time.monotonic()
        if msg.kind == "status":
            self._on_status(w, msg, now)
            return
        if msg.session != self.session:
            self.dropped["wrong_session"] += 1
            return
        w.last_heard = now
        handler = self._HANDLERS.get(msg.kind)
        if handler is not None:
            handler(self, w, msg, frames)

    def _on_status(self, w: _Worker, msg, now: float) -> None:
        try:
            _check_status(msg.header)
        except ProtocolError as exc:
            self.dropped[exc.reason] += 1
            log.warning("worker %s: bad status: %s", w.endpoint, exc)
            return
        w.last_heard = now
        w.status = msg.header
        theirs = msg.header.get("busy_session")
        if theirs == self.session:
            if w.state in ("dead", "connecting"):
                w.state = "ready"
                self.counters["rejoins"] += 1
        elif w.state == "setup" and not theirs:
            # our session is on its way (the worker answered an earlier message first), unless
            # it has had ample time: then the session message was lost, and goes again
            if now - w.setup_since > max(1.0, 2 * self.cluster.heartbeat_s):
                w.setup_since = now
                self._send(w, "session", self._session_fields, self._session_buffers)
        elif not theirs:
            if w.state == "ready":
                self._mark_lost(w, "session")     # it lost our session (restarted): set it up again
            w.state, w.setup_since, w.reason = "setup", now, ""
            self._send(w, "session", self._session_fields, self._session_buffers)
        else:
            w.state, w.reason = "refused", f"busy with session {theirs}"

    def _on_ready(self, w: _Worker, msg, frames) -> None:
        if w.state != "ready":
            if w.joined:
                self.counters["rejoins"] += 1
            w.state, w.joined, w.reason = "ready", True, ""
            log.info("worker %s ready (%.0f ms)", w.endpoint, msg.header.get("setup_ms", 0.0))
            if self._first_ready is None:
                self._first_ready = time.monotonic()

    def _on_refused(self, w: _Worker, msg, frames) -> None:
        w.state, w.reason = "refused", "refused the session: " + str(msg.header.get("reason", ""))[:500]
        self.counters["refused"] += 1
        log.error("worker %s %s", w.endpoint, w.reason)

    def _on_leaving(self, w: _Worker, msg, frames) -> None:
        self._mark_lost(w, "left")

    def _on_ended(self, w: _Worker, msg, frames) -> None:
        w.ended = {k: msg.header.get(k) for k in ("frames", "exchange", "counters")}

    def _on_heartbeat(self, w: _Worker, msg, frames) -> None:
        return None                           # last_heard is already updated

    def _on_result(self, w: _Worker, msg, frames) -> None:
        f = self._flight
        frame, attempt = msg.header.get("frame"), msg.header.get("attempt")
        if f is None or frame != f.frame or attempt != f.attempt or w.endpoint not in f.assignment \
                or w.endpoint in f.answers:
            self.counters["late_answers"] += 1
            return
        try:
            pose = finite_array(msg.buffers[0] if msg.buffers else b"", "<f8", (LAYOUT.size,), "best pose")
            fitness = float(msg.header["fitness"])
            if not np.isfinite(fitness):
                raise ProtocolError("fitness is not finite")
            if not LAYOUT.within(pose):
                raise ProtocolError("best pose is outside the joint limits", "outside_limits")
        except (ProtocolError, KeyError, TypeError, ValueError) as exc:
            self.dropped[getattr(exc, "reason", "malformed")] += 1
            log.warning("worker %s: answer to frame %s dropped: %s", w.endpoint, frame, exc)
            return
        f.answers[w.endpoint] = (fitness, pose, msg.header)
        f.bytes_in += sum(len(b) for b in frames)
        w.answered += 1

    #: control kinds from a worker (other than ``status``) and their handlers
    _HANDLERS = {"ready": _on_ready, "refused": _on_refused, "leaving": _on_leaving, "ended": _on_ended,
                 "heartbeat": _on_heartbeat, "result": _on_result}

    def _on_monitor(self, w: _Worker) -> None:
        from zmq.utils.monitor import recv_monitor_message

        message = recv_monitor_message(w.monitor)
        event = message["event"]
        if event == zmq.EVENT_CONNECTED:
            w.self_connected = cut_self_connection(message["value"])
            if w.self_connected:
                self.counters["self_connects"] += 1
                w.self_connects += 1
                if w.self_connects == 1:
                    log.warning("worker %s: the connection joined itself (nothing listens at that port yet, and "
                                "it is in the ephemeral range); cut at once each time, and tried again", w.endpoint)
        elif event == zmq.EVENT_DISCONNECTED:
            if w.self_connected:
                w.self_connected = False
                return
            self._mark_lost(w, "disconnect")
        elif w.self_connected:
            return                            # the handshake with itself, on the connection being cut
        elif event == zmq.EVENT_HANDSHAKE_SUCCEEDED:
            if w.state in ("connecting", "dead") or (w.state == "refused" and w.handshake_failed):
                w.state, w.handshake_failed = "connecting", False
                self._send(w, "hello")
        else:
            self.counters["auth_failures"] += 1
            reason = HANDSHAKE_REASONS.get(event, f"handshake failed ({zmq.Event(event).name})")
            if w.reason != reason:
                log.warning("worker %s: %s", w.endpoint, reason)
            w.reason = reason
            if w.state in ("connecting", "dead"):
                w.state, w.handshake_failed = "refused", True

    def _dispatch(self, f: _Flight, workers: list[str]) -> None:
        f.assignment = assign(self.config.swarms, workers)
        f.sent_at = time.monotonic()
        if not f.first_sent:          # the deadline counts from the first sending
            f.first_sent = f.sent_at
            f.deadline = f.sent_at + self.cluster.deadline_ms / 1e3
        endpoints = {e: self._publish_endpoint(self._workers[e]) for e in workers}
        for e, ids in f.assignment.items():
            peers = [[endpoints[o], self._workers[o].status.get("public_key"), list(f.assignment.get(o, ()))]
                     for o in workers if o != e and endpoints[o]]
            fields = {"frame": f.frame, "attempt": f.attempt, "swarm_ids": list(ids), "peers": peers, "data": f.data}
            f.bytes_out += self._send(self._workers[e], "frame", fields, [f.center, *f.buffers])

    def _finish(self, f: _Flight, deadline_hit: bool) -> None:
        """The frame is decided: hand its answers to the caller's thread (``_choose``)."""
        self._flight = None
        f.deadline_hit, f.decided_at = deadline_hit, time.monotonic()
        f.reply.put(f)

    def _check_flight(self, now: float) -> None:
        f = self._flight
        if f is None:
            return
        if not f.assignment:
            ready = self._ready()
            if ready:
                self._dispatch(f, ready)
            elif now - f.sent_at > self.cluster.timeout_s:
                self._flight = None
                f.reply.put(ClusterError(f"frame {f.frame}: no worker is up ({self._describe()})"))
            return
        alive = [e for e in f.assignment if self._workers[e].state == "ready" and e not in f.answers]
        lost = [e for e in f.assignment if self._workers[e].state != "ready" and e not in f.answers]
        ready = self._ready()
        if lost and ready and f.attempt + 1 < MAX_ATTEMPTS and now - f.first_sent < self.cluster.deadline_ms / 2e3:
            # a worker died in the first half of the frame: its sub-swarms move to the others for
            # this frame too, which start it again with every sub-swarm (so nothing of it is lost)
            log.warning("frame %d: %s lost; sending the frame again to %s", f.frame, ", ".join(lost), ", ".join(ready))
            self._resend(f, ready)
            return
        if f.answers and (not alive or now >= f.deadline):
            self._finish(f, deadline_hit=bool(alive))
            return
        if not f.answers and not alive:
            if not ready and not self._hopeful():
                self._flight = None
                f.reply.put(ClusterError(f"frame {f.frame}: no worker can answer any more ({self._describe()})"))
                return
            if ready and f.attempt + 1 < MAX_ATTEMPTS:
                log.warning("frame %d: no answer can come from %s; sending it to %s", f.frame,
                            ", ".join(f.assignment), ", ".join(ready))
                self._resend(f, ready)
            elif now - f.sent_at > self.cluster.timeout_s + self.cluster.setup_timeout_s:
                self._flight = None
                f.reply.put(ClusterError(f"frame {f.frame}: no worker is up ({self._describe()})"))
            return
        if not f.answers and now >= f.deadline + self.cluster.timeout_s:
            self._flight = None
            f.reply.put(ClusterError(f"frame {f.frame}: no worker answered within "
                                     f"{self.cluster.deadline_ms / 1e3 + self.cluster.timeout_s:g} s ({self._describe()})"))

    def _resend(self, f: _Flight, ready: list[str]) -> None:
        f.attempt += 1
        f.resent = True
        f.answers.clear()
        self._dispatch(f, ready)

    def _hopeful(self) -> bool:
        """Whether a worker not ready now may still be (reconnecting, setting up, or busy for a while)."""
        return any(w.state in ("connecting", "setup", "dead") or (w.state == "refused" and w.reason.startswith("busy"))
                   for w in self._workers.values())

    def _describe(self) -> str:
        return "; ".join(f"{e}: {w.state}{' (' + w.reason + ')' if w.reason else ''}" for e, w in self._workers.items())

    def _timers(self, now: float) -> None:
        c = self.cluster
        for w in self._workers.values():
            if w.state in ("ready", "setup") and now - w.last_heard > c.timeout_s:
                self._mark_lost(w, "heartbeat")
            if w.state == "setup" and now - w.setup_since > c.setup_timeout_s:
                w.reason = "no answer to the session"
                self._mark_lost(w, "setup")
            if w.state in ("ready", "setup"):
                if now - w.last_sent >= c.heartbeat_s:
                    self._send(w, "heartbeat")
            elif w.state in ("connecting", "dead") and now - w.last_sent >= c.heartbeat_s:
                self._send(w, "hello")
                w.last_sent = now
            elif w.state == "refused" and w.reason.startswith("busy") and now - w.last_sent >= 4 * c.heartbeat_s:
                self._send(w, "hello")
                w.last_sent = now
        if not self._setup_done.is_set():
            silent = now - self._started > c.connect_timeout_s
            for w in self._workers.values():
                if w.state == "connecting" and silent and not w.reason:
                    w.reason = f"no answer within {c.connect_timeout_s:g} s (nothing listening there, or unreachable)"
            # settled: set up, refused, or silent past the connect timeout
            settled = [w.state in ("ready", "refused") or (w.state == "connecting" and silent)
                       for w in self._workers.values()]
            grace = min(5.0, c.setup_timeout_s)
            if all(settled):
                self._setup_done.set()
            elif self._first_ready is not None and now - self._first_ready > grace:
                self._setup_done.set()
            elif now - self._started > c.setup_timeout_s:
                self._setup_done.set()

    def _io_loop(self) -> None:
        poller = zmq.Poller()
        poller.register(self._wake_in, zmq.POLLIN)
        by_sock = {}
        for w in self._workers.values():
            poller.register(w.sock, zmq.POLLIN)
            poller.register(w.monitor, zmq.POLLIN)
            by_sock[w.sock] = (w, False)
            by_sock[w.monitor] = (w, True)
        closing_since = None
        try:
            while True:
                now = time.monotonic()
                timeout = self.cluster.heartbeat_s / 2
                if self._flight is not None and self._flight.assignment:
                    timeout = max(0.0, min(timeout, self._flight.deadline - now))
                for sock, _ in poller.poll(max(1, int(timeout * 1000))):
                    if sock is self._wake_in:
                        self._wake_in.recv()
                        continue
                    w, is_monitor = by_sock[sock]
                    if is_monitor:
                        self._on_monitor(w)
                    else:
                        self._on_message(w, sock.recv_multipart())
                while closing_since is None:
                    try:
                        cmd = self._commands.get_nowait()
                    except queue.Empty:
                        break
                    if cmd == "close":
                        closing_since = time.monotonic()
                        for w in self._workers.values():
                            if w.state in ("ready", "setup"):
                                self._send(w, "end")
                    else:
                        cmd.sent_at = time.monotonic()
                        self._flight = cmd
                        ready = self._ready()
                        if ready:
                            self._dispatch(cmd, ready)
                now = time.monotonic()
                if closing_since is not None:
                    waiting = [w for w in self._workers.values() if w.state in ("ready", "setup") and w.ended is None]
                    if not waiting or now - closing_since > 2.0:
                        return
                    continue
                self._check_flight(now)
                self._timers(now)
        except Exception as exc:     # never leave the caller waiting
            log.exception("coordinator I/O thread failed")
            if self._flight is not None:
                self._flight.reply.put(ClusterError(f"coordinator I/O failed: {exc}"))
            self._setup_done.set()


def probe(endpoints: Sequence[str], keys=None, timeout_s: float = 30.0,
          context: zmq.Context | None = None) -> dict[str, str | None]:
    """Ask each worker for its status as a coordinator would: ``{endpoint: None}`` for one
    that answered, else why it cannot be used (refused our key, wrong protocol, no answer
    within ``timeout_s``). Returns as soon as every worker has answered or failed its
    handshake; nothing else is sent."""
    ctx = context or zmq.Context.instance()
    out: dict[str, str | None] = {}
    socks, monitors = {}, {}
    joined_itself: set[str] = set()
    poller = zmq.Poller()
    try:
        for e in endpoints:
            sock = ctx.socket(zmq.DEALER)
            sock.setsockopt(zmq.LINGER, 0)
            sock.setsockopt(zmq.MAXMSGSIZE, MAX_HEADER_BYTES)
            sock.setsockopt(zmq.RECONNECT_IVL, 100)
            if keys is not None:
                keys.make_client(sock)
            monitors[e] = sock.get_monitor_socket(MONITOR_EVENTS)
            sock.connect(e)
            socks[e] = sock
            poller.register(sock, zmq.POLLIN)
            poller.register(monitors[e], zmq.POLLIN)
        by = {**{s: (e, False) for e, s in socks.items()}, **{m: (e, True) for e, m in monitors.items()}}
        end = time.monotonic() + timeout_s
        while len(out) < len(socks) and time.monotonic() < end:
            for sock, _ in poller.poll(max(1, int(min(0.2, end - time.monotonic()) * 1000))):
                e, is_monitor = by[sock]
                if is_monitor:
                    from zmq.utils.monitor import recv_monitor_message

                    message = recv_monitor_message(sock)
                    event = message["event"]
                    if event == zmq.EVENT_CONNECTED:
                        if cut_self_connection(message["value"]):
                            joined_itself.add(e)
                        else:
                            joined_itself.discard(e)
                    elif event == zmq.EVENT_DISCONNECTED:
                        joined_itself.discard(e)
                    elif e in joined_itself:
                        continue                         # the handshake with itself, on the connection cut
                    elif event == zmq.EVENT_HANDSHAKE_SUCCEEDED:
                        socks[e].send_multipart(pack("hello", ""), flags=zmq.NOBLOCK)
                    elif e not in out:
                        out[e] = HANDSHAKE_REASONS.get(event, f"handshake failed ({zmq.Event(event).name})")
                    continue
                frames = sock.recv_multipart()
                if e in out:
                    continue
                try:
                    msg = unpack(frames, TO_COORDINATOR, MAX_HEADER_BYTES)
                    if msg.kind != "status":
                        raise ProtocolError(f"answered a hello with {msg.kind!r}")
                    _check_status(msg.header)
                    out[e] = None
                except ProtocolError as exc:
                    out[e] = f"wrong protocol ({exc})"
        for e in socks:
            out.setdefault(e, f"no answer within {timeout_s:g} s (nothing listening there, or unreachable)")
        return {e: out[e] for e in endpoints}
    finally:
        for m in monitors.values():
            m.close(0)
        for sock in socks.values():
            sock.close(0)


@dataclass(frozen=True)
class WorkerSet:
    """Worker daemons for a ``Tracker``: ``Tracker(..., remote=on_workers(endpoints, keys=...))``.

    Called by the tracker with ``(cameras, body, config, backgrounds, preprocess, score)``,
    it opens a ``Coordinator`` session on ``endpoints``.
    """

    endpoints: tuple[str, ...]
    keys: object = None
    insecure: bool = False

    def __call__(self, cameras, body, config, backgrounds, preprocess, score) -> Coordinator:
        return Coordinator(self.endpoints, cameras, body, config, backgrounds=backgrounds, preprocess=preprocess,
                           keys=self.keys, insecure=self.insecure, score=score)


def on_workers(endpoints: Sequence[str], keys=None, insecure: bool = False) -> WorkerSet:
    """The sub-swarms of a ``Tracker`` on the worker daemons at ``endpoints`` (e.g.
    ``["tcp://10.0.0.2:5601"]``); keys: ``swarmcap.net.security.ClientKeys`` for CURVE;
    insecure: allow plain TCP beyond loopback."""
    if isinstance(endpoints, str):
        endpoints = [endpoints]
    return WorkerSet(tuple(endpoints), keys, insecure)
