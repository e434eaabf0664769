"""The coordinator: one estimate per frame from sub-swarms running on worker daemons.

``Tracker(cameras, body, config, remote=on_workers(["tcp://h1:5601", ...], cluster=...))`` hands its
frames to a ``Coordinator``, a ``swarmcap.track.subswarm_set.SubSwarmSet``. It opens a
session on every worker (cameras, body, settings, seed), then per frame spreads the ``config.swarms`` sub-swarm ids over the workers that are up,
sends each of them the observation (compact, see ``swarmcap.net.compact``) or the
images with the re-diversification centre, and returns the best of the answers that
arrived before the deadline (``ClusterConfig.deadline_ms`` after sending; the first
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

Threads: the caller's thread encodes frames; one I/O thread owns the sockets
(``swarmcap.net.coordinator_io``). The workers' states are ``swarmcap.net.worker_state``,
the frames' scheduling ``swarmcap.net.scheduling``, the sockets ``swarmcap.net.links``,
the status probe before a run ``swarmcap.net.probe``.
"""
from __future__ import annotations

import collections
import logging
import queue
import secrets
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np
import zmq

from ..track.subswarm_set import SetStep
from ..world.pose import LAYOUT
from . import compact
from .cluster_config import ClusterConfig
from .coordinator_io import CoordinatorIO
from .links import HANDSHAKE_REASONS, cut_self_connection, open_link
from .probe import probe
from .protocol import MAX_HEADER_BYTES, pose_layout_id
from .scheduling import ClusterError, Flight, assign
from .security import is_loopback
from .worker_state import Worker

__all__ = ["ClusterError", "ClusterFrame", "Coordinator", "FITNESS_TOLERANCE", "HANDSHAKE_REASONS", "WorkerAnswer",
           "WorkerSet", "assign", "cut_self_connection", "on_workers", "probe", "session_fields"]

log = logging.getLogger(__name__)

#: a claimed fitness may differ from the coordinator's own score of the same pose on the
#: same (decoded) observation by float32 rounding only
FITNESS_TOLERANCE = 1e-4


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


def session_fields(cameras, body, config, cluster: ClusterConfig, preprocess=None) -> dict:
    """The header fields of a ``session`` message: pose layout, settings (the tracker's
    ``config`` and the ``cluster``'s), seed, rig."""
    c = cluster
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


class Coordinator(CoordinatorIO):
    """Sessions on ``workers`` (endpoints such as ``tcp://10.0.0.2:5601``) for one tracking run.

    cameras: full-size ``CameraGroup``; body: ``Body``; config: ``TrackerConfig``;
    cluster: ``ClusterConfig`` (deadline, heartbeats, what is sent; None: the defaults of
    ``data/tracker.toml``'s ``[cluster]``); backgrounds, preprocess:
    for ``send = "images"`` (the workers subtract the backgrounds); keys: a
    ``swarmcap.net.security.ClientKeys`` for CURVE (None: plain TCP, loopback only
    unless ``insecure``); score: ``score(observation, poses (N, D)) -> (N,)``, the
    fitness that checks the pose chosen per frame (None: answers are taken as claimed).
    """

    def __init__(self, workers: Sequence[str], cameras, body, config, cluster: ClusterConfig | None = None,
                 backgrounds=None, preprocess=None, keys=None, insecure: bool = False,
                 context: zmq.Context | None = None, score=None):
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
        self.cluster = cluster if cluster is not None else ClusterConfig()
        self.cameras = cameras
        self.session = secrets.token_hex(16)
        self.keys = keys
        self.needs = self.cluster.send
        self._score = score
        # what a worker sends: a JSON header and at most one pose; nothing larger is received
        self.max_frame_bytes = max(MAX_HEADER_BYTES, 8 * LAYOUT.size)
        self.max_bytes = min(int(self.cluster.max_message_mb * 1024 * 1024), MAX_HEADER_BYTES + 8 * LAYOUT.size)
        self._session_fields = session_fields(cameras, body, config, self.cluster, preprocess)
        self._session_buffers: list[bytes] = []
        if self.cluster.send == "images" and backgrounds is not None:
            self._session_buffers = [compact._png(b) for b in backgrounds]
        self._ctx = context or zmq.Context()
        self._own_ctx = context is None
        self._workers: dict[str, Worker] = {}
        for endpoint in workers:
            self._workers[endpoint] = self._connect(endpoint)
        self._wake_addr = f"inproc://swarmcap-coordinator-{id(self)}"
        self._wake_in = self._ctx.socket(zmq.PAIR)
        self._wake_in.bind(self._wake_addr)
        self._wake_out = self._ctx.socket(zmq.PAIR)
        self._wake_out.connect(self._wake_addr)
        self._wake_lock = threading.Lock()
        self._commands: queue.Queue = queue.Queue()
        self._flight: Flight | None = None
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

    def _connect(self, endpoint: str) -> Worker:
        # a part larger than max_frame_bytes cuts the connection (counted)
        return Worker(endpoint=endpoint, link=open_link(self._ctx, endpoint, self.keys, self.max_frame_bytes))

    # ---------------------------------------------------------------- public API
    @property
    def workers(self) -> list[str]:
        return list(self._workers)

    def states(self) -> dict[str, str]:
        return {e: w.state.value for e, w in self._workers.items()}

    def unusable(self) -> dict[str, str]:
        """Workers that could not be used, with why (refused our key, no answer, wrong protocol, ...)."""
        return {e: w.reason or w.state.value for e, w in self._workers.items() if not w.ready}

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
        flight = Flight(frame=int(frame), center=center, data=data, buffers=buffers, reply=reply)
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

    def _choose(self, f: Flight, seen) -> SetStep:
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
            "per_worker": {e: {"state": w.state.value, "answered": w.answered, "missing": w.missing,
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
            w.link.close()
        self._wake_in.close(0)
        self._wake_out.close(0)
        if self._own_ctx:
            self._ctx.term()

    def __enter__(self) -> "Coordinator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

@dataclass(frozen=True)
class WorkerSet:
    """Worker daemons for a ``Tracker``: ``Tracker(..., remote=on_workers(endpoints, keys=...))``.

    Called by the tracker with ``(cameras, body, config, backgrounds, preprocess, score)``,
    it opens a ``Coordinator`` session on ``endpoints`` with the settings ``cluster``.
    """

    endpoints: tuple[str, ...]
    keys: object = None
    insecure: bool = False
    cluster: ClusterConfig = field(default_factory=ClusterConfig)

    def __call__(self, cameras, body, config, backgrounds, preprocess, score) -> Coordinator:
        return Coordinator(self.endpoints, cameras, body, config, self.cluster, backgrounds=backgrounds,
                           preprocess=preprocess, keys=self.keys, insecure=self.insecure, score=score)


def on_workers(endpoints: Sequence[str], keys=None, insecure: bool = False,
               cluster: ClusterConfig | None = None) -> WorkerSet:
    """The sub-swarms of a ``Tracker`` on the worker daemons at ``endpoints`` (e.g.
    ``["tcp://10.0.0.2:5601"]``); keys: ``swarmcap.net.security.ClientKeys`` for CURVE;
    insecure: allow plain TCP beyond loopback; cluster: the coordinator's ``ClusterConfig``
    (None: the defaults; ``swarmcap.net.Settings.load(path).cluster`` for a settings file's)."""
    if isinstance(endpoints, str):
        endpoints = [endpoints]
    return WorkerSet(tuple(endpoints), keys, insecure, cluster if cluster is not None else ClusterConfig())
