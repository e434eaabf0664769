"""The worker daemon: its sockets, and the compute thread that runs the sessions' jobs.

``WorkerDaemon(config).serve()`` computes until ``stop()``: a session job sets the
session up (``swarmcap.net.worker_session``) and answers ``ready`` or ``refused``; a
frame job optimises the frame's sub-swarms, publishing and folding in bests through
``swarmcap.net.exchange``, and answers ``result``; an end job ends the session and
answers ``ended`` with the counters. Any failure inside a job ends that job (a frame's,
that session too), never the daemon. The I/O thread is ``swarmcap.net.worker_io``.
"""
from __future__ import annotations

import collections
import logging
import os
import threading
import time

import numpy as np
import zmq

from ..world.random_streams import frame_stream
from . import compact
from .exchange import ZmqExchange
from .protocol import MAX_ATTEMPTS, FrameRequest, Message, ProtocolError, pack
from .security import NodeKeys, check_bind, endpoint_host, start_authenticator
from .worker_io import WorkerIO
from .worker_jobs import Job, Jobs, Superseded
from .worker_limits import WorkerConfig
from .worker_session import WorkerSession

log = logging.getLogger("swarmcap.net.worker")


def publish_endpoint(bind: str) -> str:
    """Default exchange endpoint: the control endpoint's host, port + 1 (any free port for ``*``)."""
    transport, rest = bind.split("://", 1)
    if transport != "tcp":
        return f"{bind}.best"
    host, _, port = rest.rpartition(":")
    if port in ("*", "0"):
        return f"tcp://{host}:*"
    return f"tcp://{host}:{int(port) + 1}"


class WorkerDaemon(WorkerIO):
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
        self.jobs = Jobs()
        self._stop = threading.Event()
        self.counters: collections.Counter = collections.Counter()
        self.session: WorkerSession | None = None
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

    def _run(self, job: Job) -> None:
        if job.kind == "session":
            self._end_session(notify=False)
            t0 = time.perf_counter()
            try:
                self.session = WorkerSession(job.message, self)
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
            except Superseded:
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

    def fitness_for(self, session: WorkerSession):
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
        t0 = time.perf_counter()
        req = FrameRequest.parse(msg, s.swarm.swarms, LAYOUT.size)
        frame, attempt, ids, peers = req.frame, req.attempt, req.swarm_ids, list(req.peers)
        if s.send == "observation":
            obs = compact.decode_observation(req.data, msg.buffers[1:], s.cameras, s.fitness_config.d_max)
        else:
            images, masks = compact.decode_images(req.data, msg.buffers[1:], s.cameras)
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
                raise Superseded()
            f = fitness.evaluate(obs, poses)
            if not first:
                first.append(f.copy())
            return f

        result = opt.step(evaluate, req.center, s.sigma, frame_stream(s.seed, frame))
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


def _zmq_endpoint(endpoint: str) -> str:
    """``tcp://host:0`` binds any free port, as ``tcp://host:*`` does."""
    return endpoint[:-2] + ":*" if endpoint.startswith("tcp://") and endpoint.endswith(":0") else endpoint
