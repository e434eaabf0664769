"""The ``swarmcap worker`` daemon: one node's sub-swarms, session after session.

    swarmcap worker --bind tcp://0.0.0.0:5601 --key worker.key_secret --allow allowed/

A coordinator (``swarmcap track --workers ...``, or ``swarmcap.Tracker(...,
remote=swarmcap.net.on_workers([...]))``) connects to ``--bind`` and opens a session:
cameras, body, settings, seed. Then, frame after frame, it sends the observation (or the images), the re-diversification centre
and the ids of the sub-swarms this worker runs for that frame. The worker optimises
them on its own OpenCL fitness, publishing its bests on ``--publish`` (PUB) as it goes
and folding in its peers' bests from their PUB sockets whenever they have arrived,
never waiting for them (unless the session asks for lockstep); at the end of the frame
it answers with its best. A frame sent again (a later attempt, after a peer was lost)
replaces the earlier attempt.

Two threads: the I/O thread owns the control socket (answers hellos, heartbeats both
ways, drops the session of a coordinator that fell silent, queues jobs); the main
thread computes. A frame that is superseded by a newer one before it is done is
abandoned at the next iteration. Kernels, buffers and the OpenCL context are kept from
session to session. SIGTERM (or Ctrl-C) tells the coordinator that this worker leaves,
closes the sockets and exits 0.

Every control message carries the session id; messages of another session, of another
pose layout, oversized, malformed or of another protocol version are dropped and
counted (``status`` reports the counters), never unpickled.

Limits (``WorkerConfig``, each settable on the command line): a session whose settings
exceed one (``max_particles``, ``max_iterations``, ``max_cameras``, ``max_camera_width``
/ ``max_camera_height``, ``max_threads``) is refused with an answer that names the field
and the limit. The largest part of a control message the socket accepts follows from
them (``zmq.MAXMSGSIZE``; a larger one cuts its connection, counted under
``connections_cut``), and a frame larger than the session's own sizes allow is dropped
under ``dropped_oversized``. Any failure inside a session (bad input, ``MemoryError``, an
OpenCL error) ends that session with a ``refused`` answer naming it; the daemon serves on.
"""
from __future__ import annotations

import argparse
import collections
import json
import logging
import os
import signal
import socket
import sys
import threading
import time
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path

import numpy as np
import zmq

from swarmcap.world.settings import check_keys, field_names

from . import compact
from .exchange import ZmqExchange
from .protocol import (MAX_ATTEMPTS, TO_WORKER, Message, ProtocolError, finite_array, get_float, get_int,
                       get_list, get_str, pack, pose_layout_id, unpack)
from .security import NodeKeys, check_bind, endpoint_host, start_authenticator

log = logging.getLogger(__name__)

_WORKER = tomllib.loads(resources.files("swarmcap").joinpath("data/worker.toml").read_text())["worker"]

#: the highest value each session limit may be set to
LIMIT_CEILINGS = {"max_particles": 1_000_000, "max_iterations": 100_000, "max_cameras": 64,
                  "max_camera_width": 16384, "max_camera_height": 16384, "max_threads": 256}

#: the option that sets each limit
LIMIT_OPTIONS = {name: "--" + name.replace("_", "-") for name in LIMIT_CEILINGS}


def check_limits(session: "_Session", config: WorkerConfig) -> None:
    """Refuse (``ProtocolError`` naming the field) a session whose sizes exceed ``config``'s limits."""
    def over(field: str, value, limit_name: str) -> None:
        limit = getattr(config, limit_name)
        if value > limit:
            raise ProtocolError(f"{field} = {value} exceeds this worker's limit of {limit} "
                                f"(swarmcap worker {LIMIT_OPTIONS[limit_name]})", "limits")

    over("swarm.particles", session.swarm.particles, "max_particles")
    over("swarm.iterations", session.swarm.iterations, "max_iterations")
    over("cameras", len(session.cameras), "max_cameras")
    for c in session.cameras:
        over(f"camera {c.name!r} size[0] (width)", c.size[0], "max_camera_width")
        over(f"camera {c.name!r} size[1] (height)", c.size[1], "max_camera_height")
    over("fitness.band_rows", session.fitness_config.band_rows, "max_camera_height")


@dataclass(frozen=True)
class WorkerConfig:
    """Settings of the daemon (``data/worker.toml``); see ``swarmcap worker --help``."""

    bind: str = _WORKER["bind"]
    publish: str | None = _WORKER.get("publish")
    advertise: str | None = _WORKER.get("advertise")
    key: str | None = _WORKER.get("key")
    allow: str | None = _WORKER.get("allow")
    device: str | None = _WORKER.get("device")
    insecure: bool = _WORKER["insecure"]
    max_message_mb: float = _WORKER["max_message_mb"]
    sessions: int = _WORKER["sessions"]
    max_particles: int = _WORKER["max_particles"]
    max_iterations: int = _WORKER["max_iterations"]
    max_cameras: int = _WORKER["max_cameras"]
    max_camera_width: int = _WORKER["max_camera_width"]
    max_camera_height: int = _WORKER["max_camera_height"]
    max_threads: int = _WORKER["max_threads"]

    def __post_init__(self) -> None:
        endpoint_host(self.bind)
        if self.publish is not None:
            endpoint_host(self.publish)
        if not self.max_message_mb > 0:
            raise ValueError(f"max_message_mb must be > 0, got {self.max_message_mb}")
        if self.sessions < 0:
            raise ValueError(f"sessions must be >= 0, got {self.sessions}")
        for name, high in LIMIT_CEILINGS.items():
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= high):
                raise ValueError(f"{name} must be an integer in [1, {high}], got {v!r}")

    def largest_part(self) -> int:
        """Bytes of the largest message part a session within these limits sends: a header,
        a frame's edge distances of every view (deflated at worst a little larger), or one
        view as PNG (3 bytes a pixel, a filter byte a row, chunk overheads)."""
        from .protocol import MAX_HEADER_BYTES

        pixels = self.max_camera_width * self.max_camera_height
        observation = self.max_cameras * pixels
        png = 3 * pixels + self.max_camera_height
        return int(max(MAX_HEADER_BYTES, max(observation, png) * 1.01 + 65536))

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> "WorkerConfig":
        """Defaults with a TOML file's ``[worker]`` table merged over them."""
        if path is None:
            return cls()
        try:
            data = tomllib.loads(Path(path).read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{path}: cannot read worker settings: {exc}") from None
        table = data.get("worker", {})
        try:
            check_keys(data, {"worker"}, "tables")
            check_keys(table, field_names(cls), "[worker] keys")
            return replace(cls(), **table)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None

    def with_(self, **changes) -> "WorkerConfig":
        return replace(self, **changes)


def publish_endpoint(bind: str) -> str:
    """Default exchange endpoint: the control endpoint's host, port + 1 (any free port for ``*``)."""
    transport, rest = bind.split("://", 1)
    if transport != "tcp":
        return f"{bind}.best"
    host, _, port = rest.rpartition(":")
    if port in ("*", "0"):
        return f"tcp://{host}:*"
    return f"tcp://{host}:{int(port) + 1}"


# ---------------------------------------------------------------- jobs between the threads
@dataclass
class _Job:
    kind: str                 # "session", "frame", "end"
    session: str
    message: Message | None = None
    notify: bool = True       # "end": answer the coordinator (False when it fell silent)

    @property
    def key(self) -> tuple[int, int]:
        """(frame, attempt): a frame sent again supersedes its earlier attempt."""
        if self.message is None:
            return (-1, -1)
        return int(self.message.header["frame"]), int(self.message.header.get("attempt", 0))


class _Jobs:
    """Session and end jobs in order; at most one pending frame, the newest."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._fifo: collections.deque[_Job] = collections.deque()
        self._frame: _Job | None = None
        self.running: _Job | None = None

    def put(self, job: _Job) -> None:
        with self._cv:
            if job.kind == "end":
                self._frame = None
            self._fifo.append(job)
            self._cv.notify()

    def put_frame(self, job: _Job) -> tuple[bool, bool]:
        """Queue a frame; returns (a pending frame was replaced, the running frame is older)."""
        with self._cv:
            replaced = self._frame is not None
            self._frame = job
            running = self.running
            self._cv.notify()
            return replaced, running is not None and running.kind == "frame" and running.key < job.key

    def get(self, timeout: float) -> _Job | None:
        with self._cv:
            if not self._fifo and self._frame is None:
                self._cv.wait(timeout)
            if self._fifo:
                job = self._fifo.popleft()
            elif self._frame is not None:
                job, self._frame = self._frame, None
            else:
                return None
            self.running = job
            return job

    def done(self) -> None:
        with self._cv:
            self.running = None


class _Superseded(Exception):
    """A newer frame (or the end of the session) arrived while this one was being optimised."""


# ---------------------------------------------------------------- one session on this worker
class _Session:
    """What the compute thread keeps of a session: settings, observation pipeline, optimisers."""

    def __init__(self, msg: Message, daemon: "WorkerDaemon"):
        from swarmcap.fitness.host import FitnessConfig
        from swarmcap.swarm import SwarmConfig
        from swarmcap.world.pose import LAYOUT

        h = msg.header
        self.id = msg.session
        if get_str(h, "layout", 64) != pose_layout_id() or get_int(h, "dim") != LAYOUT.size:
            raise ProtocolError(f"pose layout {h.get('layout')!r} of {h.get('dim')!r} values; this worker uses "
                                f"{pose_layout_id()!r} of {LAYOUT.size}", "layout")
        self.swarm = compact.dataclass_from(SwarmConfig, h.get("swarm"), "swarm settings")
        self.fitness_config = compact.dataclass_from(FitnessConfig, h.get("fitness"), "fitness settings")
        self.scale = get_float(h, "scale", 1e-3, 1.0)
        self.seed = get_int(h, "seed")
        self.sigma = np.array(get_list(h, "sigma", (int, float), LAYOUT.size), dtype=np.float64)
        if self.sigma.shape != (LAYOUT.size,) or not np.all(np.isfinite(self.sigma)) or np.any(self.sigma <= 0):
            raise ProtocolError(f"sigma must be {LAYOUT.size} positive numbers")
        self.send = get_str(h, "send", 16, ("observation", "images"))
        self.window = get_int(h, "window", 0, 100)
        self.lockstep = h.get("lockstep")
        if not isinstance(self.lockstep, bool):
            raise ProtocolError("header field 'lockstep' must be true or false")
        self.lockstep_wait_s = get_float(h, "lockstep_wait_ms", 0.0, 3.6e6) / 1e3
        self.cameras = compact.cameras_from(h)
        self.body = compact.body_from(h)
        if self.swarm.swarms > self.swarm.particles:
            raise ProtocolError("swarm.swarms exceeds swarm.particles")
        check_limits(self, daemon.config)
        self.rig_key = json.dumps([h["cameras"], h["body"], compact.dataclass_fields(self.fitness_config)],
                                  sort_keys=True)
        self.fitness, self.reused = daemon.fitness_for(self)
        self.preprocessor = None
        if self.send == "images":
            from swarmcap.vision.preprocess import PreprocessConfig, Preprocessor

            pre = compact.dataclass_from(PreprocessConfig, h.get("preprocess"), "preprocess settings")
            if pre.threads > daemon.config.max_threads:
                raise ProtocolError(f"preprocess.threads = {pre.threads} exceeds this worker's limit of "
                                    f"{daemon.config.max_threads} (swarmcap worker --max-threads)", "limits")
            plates = None
            if msg.buffers:
                plates = [compact.decode_png(b, c.size, f"background of {c.name}")
                          for b, c in zip(msg.buffers, self.cameras)]
                if len(plates) != len(self.cameras):
                    raise ProtocolError(f"{len(msg.buffers)} backgrounds for {len(self.cameras)} cameras")
            self.preprocessor = Preprocessor(self.cameras, scale=self.scale, backgrounds=plates, config=pre)
        self.sizes = _split(self.swarm.particles, self.swarm.swarms)
        self.periodic = LAYOUT.periodic
        self.optimisers: dict[tuple[int, ...], object] = {}
        self.frames = 0

    def optimiser(self, ids: tuple[int, ...], exchange):
        """The SubSwarms of ``ids`` (made once per id set; their sizes are the session's split)."""
        from swarmcap.swarm import SubSwarms
        from swarmcap.world.pose import LAYOUT

        opt = self.optimisers.get(ids)
        if opt is None:
            sizes = [self.sizes[i] for i in ids]
            cfg = self.swarm.with_(particles=sum(sizes), swarms=len(ids))
            opt = SubSwarms(cfg, len(ids), exchange, dim=LAYOUT.size, lower=LAYOUT.lower, upper=LAYOUT.upper,
                            periodic=self.periodic, swarm_ids=list(ids))
            if opt.sizes != sizes:
                raise RuntimeError(f"sub-swarm sizes {opt.sizes} differ from the session's split {sizes}")
            self.optimisers[ids] = opt
        return opt

    def frame_bytes(self) -> int:
        """The largest frame message of this session: header, centre pose, and the
        observation (silhouette bits and edge distances, deflated at worst a little larger)
        or the views as PNG (with masks)."""
        from .protocol import MAX_HEADER_BYTES

        pixels = [c.size[0] * c.size[1] for c in self.cameras.scaled(self.scale)] if self.send == "observation" \
            else [c.size[0] * c.size[1] for c in self.cameras]
        if self.send == "observation":
            data = sum(p + p // 8 + 64 for p in pixels)
        else:
            data = 2 * sum(4 * p + 65536 for p in pixels)
        return int(MAX_HEADER_BYTES + 8 * len(self.sigma) + data * 1.01 + 65536)

    def close(self) -> None:
        if self.preprocessor is not None:
            self.preprocessor.close()


def _split(total: int, count: int) -> list[int]:
    from swarmcap.swarm.subswarms import split_particles

    return split_particles(total, count)


# ---------------------------------------------------------------- the daemon
class WorkerDaemon:
    """A worker bound to ``config.bind`` (control) and ``config.publish`` (bests).

    ``serve()`` runs until ``stop()`` (or SIGTERM through ``main``); ``endpoints``
    gives the bound addresses.
    """

    def __init__(self, config: WorkerConfig, context: zmq.Context | None = None):
        from swarmcap.world.pose import LAYOUT

        self.config = config
        self.keys = NodeKeys.load(config.key) if config.key else None
        publish = config.publish or publish_endpoint(config.bind)
        for endpoint in (config.bind, publish):
            check_bind(endpoint, self.keys, config.allow, config.insecure)
        self.max_bytes = int(config.max_message_mb * 1024 * 1024)
        self.ctx = context or zmq.Context()
        self._own_ctx = context is None
        self.auth = start_authenticator(self.ctx, config.allow) if self.keys is not None else None
        self.control = self.ctx.socket(zmq.ROUTER)
        self.control.setsockopt(zmq.LINGER, 0)
        # no part larger than a session within the limits sends is ever received (a larger
        # one cuts its connection: counted under connections_cut)
        self.control.setsockopt(zmq.MAXMSGSIZE, min(self.max_bytes, config.largest_part()))
        self._frame_limit = self.max_bytes     # the current session's largest frame message
        self.control.setsockopt(zmq.ROUTER_HANDOVER, 1)
        if self.keys is not None:
            self.keys.make_server(self.control)
        self.control.bind(_zmq_endpoint(config.bind))
        self.control_endpoint = self.control.getsockopt(zmq.LAST_ENDPOINT).decode()
        self.monitor = self.control.get_monitor_socket(zmq.EVENT_HANDSHAKE_FAILED_AUTH
                                                       | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
                                                       | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                                                       | zmq.EVENT_DISCONNECTED)
        self.exchange = ZmqExchange(_zmq_endpoint(publish), dim=LAYOUT.size, context=self.ctx, keys=self.keys)
        self.cancel = threading.Event()
        self.exchange.abort = self.cancel      # a superseded frame stops waiting for its peers, too
        self._outbox_addr = f"inproc://swarmcap-worker-{id(self)}"
        self._outbox_pull = self.ctx.socket(zmq.PULL)
        self._outbox_pull.bind(self._outbox_addr)
        self._outbox = self.ctx.socket(zmq.PUSH)
        self._outbox.connect(self._outbox_addr)
        self.jobs = _Jobs()
        self._stop = threading.Event()
        self.counters: collections.Counter = collections.Counter()
        self.session: _Session | None = None
        self.sessions_served = 0
        self._fitness = None        # (rig key, device spec, Fitness) of the last session
        self._io = threading.Thread(target=self._io_loop, name="swarmcap-worker-io", daemon=True)
        # state of the I/O thread
        self._owner: bytes | None = None
        self._owner_session = ""
        self._heartbeat_s = 0.5
        self._timeout_s = 3.0
        self._last_heard = 0.0
        self._last_sent = 0.0
        self._last_ended: tuple[bytes | None, str] = (None, "")

    # ---------------------------------------------------------------- addresses
    @property
    def publish_port(self) -> int:
        return int(self.exchange.endpoint.rsplit(":", 1)[1])

    def publish_host(self) -> str:
        if self.config.advertise:
            return self.config.advertise
        _, host = endpoint_host(self.exchange.endpoint)
        return "" if host in ("0.0.0.0", "*", "[::]", "::") else host

    def endpoints(self) -> dict:
        return {"control": self.control_endpoint, "publish": self.exchange.endpoint, "pid": os.getpid(),
                "public_key": self.keys.public_text if self.keys else None}

    # ---------------------------------------------------------------- running
    def stop(self) -> None:
        self._stop.set()
        self.cancel.set()

    def serve(self) -> None:
        """Compute jobs until stopped; the I/O thread runs alongside."""
        self._io.start()
        try:
            while not self._stop.is_set():
                job = self.jobs.get(0.2)
                if job is None:
                    continue
                try:
                    self._run(job)
                except Exception:        # never let one job end the daemon
                    self.counters["jobs_failed"] += 1
                    log.exception("job %s of session %s failed", job.kind, job.session)
                finally:
                    self.jobs.done()
                if self.config.sessions and self.sessions_served >= self.config.sessions and self.session is None:
                    self._stop.set()
        finally:
            self._stop.set()
            self._io.join(timeout=5.0)
            self._close()

    def _send(self, kind: str, session: str, fields: dict | None = None, buffers=()) -> None:
        """From the compute thread: hand a message to the I/O thread for the session's coordinator."""
        self._outbox.send_multipart(pack(kind, session, fields, buffers))

    def _run(self, job: _Job) -> None:
        if job.kind == "session":
            self._end_session(notify=False)
            t0 = time.perf_counter()
            try:
                self.session = _Session(job.message, self)
            except (ProtocolError, ValueError, TypeError, KeyError) as exc:
                self.counters["sessions_refused"] += 1
                log.warning("refused session %s: %s", job.session, exc)
                self._send("refused", job.session, {"reason": str(exc)[:2000]})
                return
            except Exception as exc:      # MemoryError, an OpenCL error, ...: this session only
                self.counters["sessions_failed"] += 1
                log.exception("session %s could not be set up", job.session)
                self._send("refused", job.session, {"reason": f"setting up the session failed: "
                                                              f"{type(exc).__name__}: {str(exc)[:1000]}"})
                return
            self._frame_limit = self.session.frame_bytes()
            self.exchange.start_session(job.session)
            self.exchange.window = (self.session.window + 1) * MAX_ATTEMPTS - 1
            self.exchange.lockstep, self.exchange.wait_s = self.session.lockstep, self.session.lockstep_wait_s
            log.info("session %s: %d cameras, %s %dx%d in %d sub-swarms, scale %g", job.session,
                     len(self.session.cameras), self.session.swarm.algorithm, self.session.swarm.particles,
                     self.session.swarm.iterations, self.session.swarm.swarms, self.session.scale)
            self._send("ready", job.session, {"setup_ms": (time.perf_counter() - t0) * 1e3,
                                               "kernels_reused": self.session.reused})
        elif job.kind == "frame":
            if self.session is None or job.session != self.session.id:
                self.counters["dropped_wrong_session"] += 1
                return
            self.cancel.clear()
            try:
                self._frame(job.message)
            except _Superseded:
                self.counters["frames_superseded"] += 1
            except ProtocolError as exc:
                self.counters[f"dropped_{exc.reason}"] += 1
                log.warning("dropped frame %s of session %s: %s", job.message.header.get("frame"), job.session, exc)
            except Exception as exc:      # MemoryError, an OpenCL error, ...: the session ends, the daemon serves on
                self.counters["sessions_failed"] += 1
                log.exception("frame %s of session %s failed; ending the session", job.message.header.get("frame"),
                              job.session)
                s = self.session
                self._end_session(notify=False)
                self._send("refused", s.id, {"reason": f"the session ended: frame {job.message.header.get('frame')} "
                                                       f"failed: {type(exc).__name__}: {str(exc)[:1000]}"})
        elif job.kind == "end":
            if self.session is not None and self.session.id == job.session:
                self._end_session(notify=job.notify)

    def _end_session(self, notify: bool) -> None:
        s = self.session
        if s is None:
            return
        self.session = None
        self._frame_limit = self.max_bytes
        self.sessions_served += 1
        stats = self.exchange.stats.as_dict()
        s.close()
        if notify:
            self._send("ended", s.id, {"frames": s.frames, "exchange": stats, "counters": dict(self.counters)})
        log.info("session %s ended after %d frames", s.id, s.frames)

    def fitness_for(self, session: _Session):
        """The Fitness of the session's rig: the previous session's when the rig is the same."""
        from swarmcap.fitness.host import Fitness

        if self._fitness is not None and self._fitness[0] == session.rig_key:
            return self._fitness[1], True
        fit = Fitness(session.cameras, session.body, device=self.config.device, config=session.fitness_config)
        self._fitness = (session.rig_key, fit)
        return fit, False

    def _frame(self, msg: Message) -> None:
        from swarmcap.world.pose import LAYOUT

        s = self.session
        h = msg.header
        t0 = time.perf_counter()
        frame = get_int(h, "frame")
        attempt = get_int(h, "attempt", 0, MAX_ATTEMPTS - 1)
        ids = tuple(get_list(h, "swarm_ids", int, s.swarm.swarms))
        if not ids or len(set(ids)) != len(ids) or min(ids) < 0 or max(ids) >= s.swarm.swarms:
            raise ProtocolError(f"swarm_ids must be distinct ids in [0, {s.swarm.swarms}), got {list(ids)[:16]}")
        ids = tuple(sorted(ids))
        peers = []
        for p in get_list(h, "peers", list, s.swarm.swarms):
            if len(p) != 3 or not isinstance(p[0], str) or not (p[1] is None or isinstance(p[1], str)) \
                    or not isinstance(p[2], list) or not all(isinstance(i, int) for i in p[2]):
                raise ProtocolError("peers must be [endpoint, public key or null, [swarm ids]]")
            try:
                endpoint_host(p[0])
            except ValueError as exc:
                raise ProtocolError(str(exc)) from None
            peers.append((p[0], p[1], p[2]))
        if not msg.buffers:
            raise ProtocolError("a frame needs the centre pose as its first buffer")
        center = finite_array(msg.buffers[0], "<f8", (LAYOUT.size,), "centre pose")
        if s.send == "observation":
            obs = compact.decode_observation(compact_header(h), msg.buffers[1:], s.cameras, s.fitness_config.d_max)
        else:
            images, masks = compact.decode_images(compact_header(h), msg.buffers[1:], s.cameras)
            obs = s.preprocessor.observe(images, masks)
        t1 = time.perf_counter()
        self.exchange.set_peers(peers)
        self.exchange.expect(set(range(s.swarm.swarms)) - set(ids))
        opt = s.optimiser(ids, self.exchange)
        opt.frame = frame * MAX_ATTEMPTS + attempt      # the exchange's tag (see protocol.MAX_ATTEMPTS)
        fitness = s.fitness
        first: list[np.ndarray] = []
        stats = self.exchange.stats
        ex0, received0, sent0 = stats.exchange_s, stats.received, stats.bytes_sent

        def evaluate(poses: np.ndarray) -> np.ndarray:
            if self.cancel.is_set():
                raise _Superseded()
            f = fitness.evaluate(obs, poses)
            if not first:
                first.append(f.copy())
            return f

        result = opt.step(evaluate, center, s.sigma, np.random.default_rng([s.seed, frame]))
        t2 = time.perf_counter()
        bounds = np.cumsum([0] + opt.sizes)
        init = [float(first[0][a:b].min()) for a, b in zip(bounds[:-1], bounds[1:])]
        s.frames += 1
        self.counters["frames"] += 1
        self._send("result", s.id, {
            "frame": frame, "attempt": attempt, "swarm_ids": list(ids), "fitness": float(result.best_fitness),
            "per_swarm": [float(v) for v in result.swarm_best_fitness], "init_fitness": init,
            "evaluations": int(result.evaluations), "adoptions": int(opt.adoptions.sum()),
            "ms": {"decode": (t1 - t0) * 1e3, "optimise": (t2 - t1) * 1e3},
            "exchange": {"s": stats.exchange_s - ex0, "received": stats.received - received0,
                         "bytes_sent": stats.bytes_sent - sent0}},
            [np.ascontiguousarray(result.best, dtype="<f8")])

    # ---------------------------------------------------------------- the I/O thread
    def _status(self) -> dict:
        running = self.jobs.running
        state = "idle" if not self._owner_session else ("busy" if running is not None else "ready")
        return {"state": state, "busy_session": self._owner_session, "publish_port": self.publish_port,
                "publish_host": self.publish_host(), "public_key": self.keys.public_text if self.keys else None,
                "pid": os.getpid(), "host": socket.gethostname(), "sessions_served": self.sessions_served,
                "counters": dict(self.counters)}

    def _reply(self, ident: bytes, kind: str, session: str, fields: dict | None = None) -> None:
        try:
            self.control.send_multipart([ident, *pack(kind, session, fields)], flags=zmq.NOBLOCK)
        except zmq.ZMQError:
            self.counters["send_failed"] += 1

    def _drop_owner(self, reason: str) -> None:
        if self._owner_session:
            self.jobs.put(_Job("end", self._owner_session, notify=False))
            self.cancel.set()
            log.warning("dropped session %s: %s", self._owner_session, reason)
        self._owner, self._owner_session = None, ""

    def _on_control(self, frames: list[bytes]) -> None:
        ident, rest = frames[0], frames[1:]
        try:
            msg = unpack(rest, TO_WORKER, self.max_bytes)
        except ProtocolError as exc:
            self.counters[f"dropped_{exc.reason}"] += 1
            log.debug("dropped a control message (%s): %s", exc.reason, exc)
            return
        now = time.monotonic()
        mine = bool(self._owner_session) and msg.session == self._owner_session and ident == self._owner
        if msg.kind == "hello":
            self._reply(ident, "status", msg.session, self._status())
        elif msg.kind == "session":
            if self._owner_session and not mine:
                self.counters["sessions_refused_busy"] += 1
                self._reply(ident, "refused", msg.session, {"reason": f"busy with session {self._owner_session}"})
                return
            if mine:
                return                      # a repeated request; the first one is being set up
            if not msg.session:
                self.counters["dropped_malformed"] += 1
                return
            try:
                self._heartbeat_s = get_float(msg.header, "heartbeat_s", 0.01, 60.0)
                self._timeout_s = get_float(msg.header, "timeout_s", 2 * self._heartbeat_s, 3600.0)
            except ProtocolError as exc:
                self.counters[f"dropped_{exc.reason}"] += 1
                self._reply(ident, "refused", msg.session, {"reason": str(exc)})
                return
            self._owner, self._owner_session = ident, msg.session
            self._last_heard = self._last_sent = now
            self.jobs.put(_Job("session", msg.session, msg))
        elif not mine:
            # a frame, heartbeat or end of a session this worker does not have (it restarted,
            # or the session was dropped): say so, so that the coordinator can set it up again
            if msg.kind == "frame":
                self.counters["dropped_wrong_session"] += 1
            self._reply(ident, "status", msg.session, self._status())
        else:
            self._last_heard = now
            if msg.kind == "frame":
                try:
                    get_int(msg.header, "frame")
                    get_int(msg.header, "attempt", 0, MAX_ATTEMPTS - 1)
                    size = sum(len(f) for f in rest)
                    if size > self._frame_limit:
                        raise ProtocolError(f"frame message of {size} bytes; this session's frames are at most "
                                            f"{self._frame_limit}", "oversized")
                except ProtocolError as exc:
                    self.counters[f"dropped_{exc.reason}"] += 1
                    return
                replaced, older_running = self.jobs.put_frame(_Job("frame", msg.session, msg))
                if replaced:
                    self.counters["frames_superseded"] += 1
                if older_running:
                    self.cancel.set()
            elif msg.kind == "end":
                self.jobs.put(_Job("end", msg.session, notify=True))
                self.cancel.set()
                self._owner, self._owner_session = None, ""
                self._last_ended = (ident, msg.session)

    def _on_outbox(self, frames: list[bytes]) -> None:
        header = json.loads(frames[0])
        session, kind = header["session"], header["kind"]
        target = None
        if session and session == self._owner_session:
            target = self._owner
        elif kind == "ended" and self._last_ended[1] == session:
            target = self._last_ended[0]
        if target is None:
            return                          # the session is gone; nobody to tell
        if kind == "refused":
            self._owner, self._owner_session = None, ""
        try:
            self.control.send_multipart([target, *frames], flags=zmq.NOBLOCK)
            self._last_sent = time.monotonic()
        except zmq.ZMQError:
            self.counters["send_failed"] += 1

    def _on_monitor(self) -> None:
        from zmq.utils.monitor import recv_monitor_message

        event = recv_monitor_message(self.monitor)["event"]
        if event == zmq.EVENT_DISCONNECTED:
            # a client left, or sent a part over MAXMSGSIZE and was cut off
            self.counters["connections_cut"] += 1
            return
        self.counters["clients_refused"] += 1
        log.warning("refused a client: %s", zmq.Event(event).name)

    def _io_loop(self) -> None:
        poller = zmq.Poller()
        poller.register(self.control, zmq.POLLIN)
        poller.register(self._outbox_pull, zmq.POLLIN)
        poller.register(self.monitor, zmq.POLLIN)
        while not self._stop.is_set():
            wait = min(self._heartbeat_s, 0.1)
            for sock, _ in poller.poll(int(wait * 1000)):
                try:
                    if sock is self.control:
                        self._on_control(self.control.recv_multipart())
                    elif sock is self._outbox_pull:
                        self._on_outbox(self._outbox_pull.recv_multipart())
                    else:
                        self._on_monitor()
                except Exception:          # a message this code did not foresee: drop it, keep serving
                    self.counters["dropped_failed"] += 1
                    log.exception("a control message could not be handled")
            now = time.monotonic()
            if self._owner_session:
                if now - self._last_heard > self._timeout_s:
                    self.counters["coordinators_lost"] += 1
                    self._drop_owner(f"no word from its coordinator for {self._timeout_s:g} s")
                elif now - self._last_sent >= self._heartbeat_s:
                    self._reply(self._owner, "heartbeat", self._owner_session)
                    self._last_sent = now
        # leaving: flush what the compute thread said, then tell the coordinator
        while self._outbox_pull.poll(0):
            self._on_outbox(self._outbox_pull.recv_multipart())
        if self._owner_session:
            self._reply(self._owner, "leaving", self._owner_session, {"reason": "stopped"})

    def _close(self) -> None:
        if self.session is not None:
            self.session.close()
        for sock in (self.control, self.monitor, self._outbox, self._outbox_pull):
            sock.close(0)
        self.exchange.close()
        if self.auth is not None:
            self.auth.stop()
        if self._fitness is not None:
            self._fitness = None
        if self._own_ctx:
            self.ctx.term()


def compact_header(header: dict) -> dict:
    """The observation / images fields of a frame header (under ``"data"``)."""
    data = header.get("data")
    if not isinstance(data, dict):
        raise ProtocolError("a frame needs its 'data' fields (the observation or images)")
    return data


def _zmq_endpoint(endpoint: str) -> str:
    """``tcp://host:0`` binds any free port, as ``tcp://host:*`` does."""
    return endpoint[:-2] + ":*" if endpoint.startswith("tcp://") and endpoint.endswith(":0") else endpoint


# ---------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarmcap worker", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    # every default is None: a value not given comes from --config, then data/worker.toml
    p.add_argument("--bind", help="control endpoint, e.g. tcp://0.0.0.0:5601 (port 0 or *: any free port)")
    p.add_argument("--publish", help="endpoint of this worker's bests (PUB); default: --bind's host, port + 1")
    p.add_argument("--advertise", help="host name or address by which peers reach --publish")
    p.add_argument("--key", help="this node's CURVE certificate (.key_secret from `swarmcap keys`)")
    p.add_argument("--allow", help="folder of the public .key files of the clients to admit")
    p.add_argument("--insecure", action="store_true", default=None,
                   help="allow plain TCP on a non-loopback address (no keys: anyone who can reach it may use it)")
    p.add_argument("--device", help="OpenCL device: cpu, gpu or a name substring (default: PoCL CPU)")
    p.add_argument("--max-message-mb", type=float, dest="max_message_mb", help="drop larger control messages")
    p.add_argument("--sessions", type=int, help="exit after this many sessions (0: serve until SIGTERM)")
    lim = p.add_argument_group("session limits", "a session that exceeds one is refused, naming the field")
    lim.add_argument("--max-particles", type=int, dest="max_particles",
                     help=f"particles of a session, all sub-swarms together (default {_WORKER['max_particles']})")
    lim.add_argument("--max-iterations", type=int, dest="max_iterations",
                     help=f"iterations per frame (default {_WORKER['max_iterations']})")
    lim.add_argument("--max-cameras", type=int, dest="max_cameras",
                     help=f"cameras (views) of a session (default {_WORKER['max_cameras']})")
    lim.add_argument("--max-camera-width", type=int, dest="max_camera_width",
                     help=f"pixels, full-size width of each camera (default {_WORKER['max_camera_width']})")
    lim.add_argument("--max-camera-height", type=int, dest="max_camera_height",
                     help=f"pixels, full-size height of each camera (default {_WORKER['max_camera_height']})")
    lim.add_argument("--max-threads", type=int, dest="max_threads",
                     help="preprocess threads a session (send = images) may ask for "
                          f"(default {_WORKER['max_threads']})")
    p.add_argument("--config", help="TOML file with a [worker] table (under the command line, over the defaults)")
    p.add_argument("-v", "--verbose", action="store_true", help="log each session")
    return p


def config_from_args(args: argparse.Namespace) -> WorkerConfig:
    """Command line over ``--config`` over ``data/worker.toml``."""
    config = WorkerConfig.load(args.config)
    given = {f.name: getattr(args, f.name) for f in fields(WorkerConfig) if getattr(args, f.name, None) is not None}
    return config.with_(**given)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        daemon = WorkerDaemon(config_from_args(args))
    except (ValueError, OSError, zmq.ZMQError) as exc:
        print(f"swarmcap worker: error: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: daemon.stop())
    # one line for whoever started us (swarmcap track --local-workers reads it)
    print(json.dumps({"listening": daemon.endpoints()}), flush=True)
    daemon.serve()
    log.info("worker stopped after %d sessions", daemon.sessions_served)
    return 0


if __name__ == "__main__":
    sys.exit(main())
