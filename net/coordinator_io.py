"""The coordinator's I/O thread: it alone owns the sockets to the workers.

Each turn of ``_io_loop`` polls the workers' sockets and their monitors (``_on_message``,
``_on_monitor``), takes the caller's commands (a frame to send, or closing), moves the
frame in flight on (``swarmcap.net.scheduling.next_step``) and keeps the timers
(heartbeats, hellos to workers not connected, silences, the setup's end).
``Coordinator`` (``swarmcap.net.coordinator``) holds the state these methods use.
"""
from __future__ import annotations

import logging
import queue
import time

import zmq

from .links import LinkEvent
from .protocol import TO_COORDINATOR, ProtocolError, ResultAnswer, WorkerStatus, pack, unpack
from .scheduling import ClusterError, Flight, Step, assign, next_step
from .security import endpoint_host
from .worker_state import Refusal, Worker, WorkerState

log = logging.getLogger("swarmcap.net.coordinator")

#: seconds the closing waits for the workers' ``ended`` answers
CLOSE_WAIT_S = 2.0


class CoordinatorIO:
    """The I/O thread's half of ``Coordinator`` (see the module docstring)."""

    # ---------------------------------------------------------------- sending
    def _send(self, w: Worker, kind: str, fields: dict | None = None, buffers=()) -> int:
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

    def _ready(self) -> list[str]:
        return [e for e, w in self._workers.items() if w.ready]

    def _publish_endpoint(self, w: Worker) -> str | None:
        if w.status is None:
            return None
        host = w.status.publish_host or endpoint_host(w.endpoint)[1]
        return f"tcp://{host}:{w.status.publish_port}"

    def _describe(self) -> str:
        return "; ".join(f"{e}: {w.describe()}" for e, w in self._workers.items())

    # ---------------------------------------------------------------- what the workers say
    def _mark_lost(self, w: Worker, how: str) -> None:
        if w.in_session:
            self.counters[f"lost_{how}"] += 1
            log.warning("worker %s lost (%s)", w.endpoint, how)
        w.state, w.refusal = WorkerState.DEAD, None

    def _on_message(self, w: Worker, frames: list[bytes]) -> None:
        try:
            msg = unpack(frames, TO_COORDINATOR, self.max_bytes)
        except ProtocolError as exc:
            self.dropped[exc.reason] += 1
            if exc.reason == "version" and w.state is WorkerState.CONNECTING:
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

    def _on_status(self, w: Worker, msg, now: float) -> None:
        try:
            status = WorkerStatus.parse(msg.header)
        except ProtocolError as exc:
            self.dropped[exc.reason] += 1
            log.warning("worker %s: bad status: %s", w.endpoint, exc)
            return
        w.last_heard = now
        w.status = status
        theirs = status.busy_session
        if theirs == self.session:
            if w.unconnected:
                w.state = WorkerState.READY
                self.counters["rejoins"] += 1
        elif w.state is WorkerState.SETUP and not theirs:
            # our session is on its way (the worker answered an earlier message first), unless
            # it has had ample time: then the session message was lost, and goes again
            if now - w.setup_since > max(1.0, 2 * self.cluster.heartbeat_s):
                w.setup_since = now
                self._send(w, "session", self._session_fields, self._session_buffers)
        elif not theirs:
            if w.ready:
                self._mark_lost(w, "session")     # it lost our session (restarted): set it up again
            w.state, w.refusal, w.setup_since, w.reason = WorkerState.SETUP, None, now, ""
            self._send(w, "session", self._session_fields, self._session_buffers)
        else:
            w.refuse(Refusal.BUSY, f"busy with session {theirs}")

    def _on_ready(self, w: Worker, msg, frames) -> None:
        if not w.ready:
            if w.joined:
                self.counters["rejoins"] += 1
            w.state, w.refusal, w.joined, w.reason = WorkerState.READY, None, True, ""
            log.info("worker %s ready (%.0f ms)", w.endpoint, msg.header.get("setup_ms", 0.0))
            if self._first_ready is None:
                self._first_ready = time.monotonic()

    def _on_refused(self, w: Worker, msg, frames) -> None:
        w.refuse(Refusal.SESSION, "refused the session: " + str(msg.header.get("reason", ""))[:500])
        self.counters["refused"] += 1
        log.error("worker %s %s", w.endpoint, w.reason)

    def _on_leaving(self, w: Worker, msg, frames) -> None:
        self._mark_lost(w, "left")

    def _on_ended(self, w: Worker, msg, frames) -> None:
        w.ended = {k: msg.header.get(k) for k in ("frames", "exchange", "counters")}

    def _on_heartbeat(self, w: Worker, msg, frames) -> None:
        return None                           # last_heard is already updated

    def _on_result(self, w: Worker, msg, frames) -> None:
        f = self._flight
        frame, attempt = msg.header.get("frame"), msg.header.get("attempt")
        if f is None or frame != f.frame or attempt != f.attempt or w.endpoint not in f.assignment \
                or w.endpoint in f.answers:
            self.counters["late_answers"] += 1
            return
        try:
            answer = ResultAnswer.parse(msg)
        except ProtocolError as exc:
            self.dropped[exc.reason] += 1
            log.warning("worker %s: answer to frame %s dropped: %s", w.endpoint, frame, exc)
            return
        f.answers[w.endpoint] = (answer.fitness, answer.pose, msg.header)
        f.bytes_in += sum(len(b) for b in frames)
        w.answered += 1

    #: control kinds from a worker (other than ``status``) and their handlers
    _HANDLERS = {"ready": _on_ready, "refused": _on_refused, "leaving": _on_leaving, "ended": _on_ended,
                 "heartbeat": _on_heartbeat, "result": _on_result}

    def _on_monitor(self, w: Worker) -> None:
        event, reason = w.link.event()
        if event is LinkEvent.SELF_CONNECTED:
            self.counters["self_connects"] += 1
            if w.link.self_connects == 1:
                log.warning("worker %s: the connection joined itself (nothing listens at that port yet, and "
                            "it is in the ephemeral range); cut at once each time, and tried again", w.endpoint)
        elif event is LinkEvent.DISCONNECTED:
            self._mark_lost(w, "disconnect")
        elif event is LinkEvent.HANDSHAKE_OK:
            if w.handshake_ok():
                self._send(w, "hello")
        elif event is LinkEvent.HANDSHAKE_FAILED:
            self.counters["auth_failures"] += 1
            if w.reason != reason:
                log.warning("worker %s: %s", w.endpoint, reason)
            w.handshake_failed(reason)

    # ---------------------------------------------------------------- the frame in flight
    def _dispatch(self, f: Flight, workers: list[str]) -> None:
        f.assignment = assign(self.config.swarms, workers)
        f.sent_at = time.monotonic()
        if not f.first_sent:          # the deadline counts from the first sending
            f.first_sent = f.sent_at
            f.deadline = f.sent_at + self.cluster.deadline_ms / 1e3
        endpoints = {e: self._publish_endpoint(self._workers[e]) for e in workers}
        for e, ids in f.assignment.items():
            peers = [[endpoints[o], self._workers[o].status.public_key, list(f.assignment.get(o, ()))]
                     for o in workers if o != e and endpoints[o]]
            fields = {"frame": f.frame, "attempt": f.attempt, "swarm_ids": list(ids), "peers": peers, "data": f.data}
            f.bytes_out += self._send(self._workers[e], "frame", fields, [f.center, *f.buffers])

    def _finish(self, f: Flight, deadline_hit: bool) -> None:
        """The frame is decided: hand its answers to the caller's thread (``_choose``)."""
        self._flight = None
        f.deadline_hit, f.decided_at = deadline_hit, time.monotonic()
        f.reply.put(f)

    def _fail(self, f: Flight, why: str) -> None:
        self._flight = None
        f.reply.put(ClusterError(f"frame {f.frame}: {why} ({self._describe()})"))

    def _resend(self, f: Flight, ready: list[str]) -> None:
        f.attempt += 1
        f.resent = True
        f.answers.clear()
        self._dispatch(f, ready)

    def _check_flight(self, now: float) -> None:
        f = self._flight
        if f is None:
            return
        c = self.cluster
        step = next_step(f, self._workers, now, c.deadline_ms / 1e3, c.timeout_s, c.setup_timeout_s)
        if step is Step.WAIT:
            return
        ready = self._ready()
        if step is Step.DISPATCH:
            self._dispatch(f, ready)
        elif step is Step.RESEND_LOST:
            # a worker died in the first half of the frame: its sub-swarms move to the others for
            # this frame too, which start it again with every sub-swarm (so nothing of it is lost)
            lost = [e for e in f.assignment if not self._workers[e].ready and e not in f.answers]
            log.warning("frame %d: %s lost; sending the frame again to %s", f.frame, ", ".join(lost), ", ".join(ready))
            self._resend(f, ready)
        elif step is Step.RESEND_NONE:
            log.warning("frame %d: no answer can come from %s; sending it to %s", f.frame,
                        ", ".join(f.assignment), ", ".join(ready))
            self._resend(f, ready)
        elif step in (Step.FINISH, Step.FINISH_DEADLINE):
            self._finish(f, deadline_hit=step is Step.FINISH_DEADLINE)
        elif step is Step.FAIL_NOT_UP:
            self._fail(f, "no worker is up")
        elif step is Step.FAIL_CANNOT_ANSWER:
            self._fail(f, "no worker can answer any more")
        else:
            self._fail(f, f"no worker answered within {c.deadline_ms / 1e3 + c.timeout_s:g} s")

    # ---------------------------------------------------------------- timers
    def _timers(self, now: float) -> None:
        c = self.cluster
        for w in self._workers.values():
            if w.in_session and now - w.last_heard > c.timeout_s:
                self._mark_lost(w, "heartbeat")
            if w.state is WorkerState.SETUP and now - w.setup_since > c.setup_timeout_s:
                w.reason = "no answer to the session"
                self._mark_lost(w, "setup")
            if w.in_session:
                if now - w.last_sent >= c.heartbeat_s:
                    self._send(w, "heartbeat")
            elif w.unconnected and now - w.last_sent >= c.heartbeat_s:
                self._send(w, "hello")
                w.last_sent = now
            elif w.busy and now - w.last_sent >= 4 * c.heartbeat_s:
                self._send(w, "hello")
                w.last_sent = now
        if not self._setup_done.is_set():
            self._setup_timer(now)

    def _setup_timer(self, now: float) -> None:
        """The setup is over when every worker is set up, refused, or silent past the connect
        timeout; or a grace after the first is ready; or at the setup timeout."""
        c = self.cluster
        silent = now - self._started > c.connect_timeout_s
        for w in self._workers.values():
            if w.state is WorkerState.CONNECTING and silent and not w.reason:
                w.reason = f"no answer within {c.connect_timeout_s:g} s (nothing listening there, or unreachable)"
        settled = [w.state in (WorkerState.READY, WorkerState.REFUSED) or (w.state is WorkerState.CONNECTING and silent)
                   for w in self._workers.values()]
        grace = min(5.0, c.setup_timeout_s)
        if all(settled) or (self._first_ready is not None and now - self._first_ready > grace) \
                or now - self._started > c.setup_timeout_s:
            self._setup_done.set()

    # ---------------------------------------------------------------- the loop
    def _poll(self, poller: zmq.Poller, by_sock: dict) -> None:
        """Handle what arrived within the next wait (heartbeat_s / 2, or less before the deadline)."""
        timeout = self.cluster.heartbeat_s / 2
        if self._flight is not None and self._flight.assignment:
            timeout = max(0.0, min(timeout, self._flight.deadline - time.monotonic()))
        for sock, _ in poller.poll(max(1, int(timeout * 1000))):
            if sock is self._wake_in:
                self._wake_in.recv()
            elif sock is by_sock[sock].link.monitor:
                self._on_monitor(by_sock[sock])
            else:
                self._on_message(by_sock[sock], sock.recv_multipart())

    def _take_commands(self) -> float | None:
        """Take the caller's commands: a frame becomes the one in flight; ``"close"`` ends the
        sessions and returns the time the closing began."""
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return None
            if cmd == "close":
                for w in self._workers.values():
                    if w.in_session:
                        self._send(w, "end")
                return time.monotonic()
            cmd.sent_at = time.monotonic()
            self._flight = cmd
            ready = self._ready()
            if ready:
                self._dispatch(cmd, ready)

    def _io_loop(self) -> None:
        poller = zmq.Poller()
        poller.register(self._wake_in, zmq.POLLIN)
        by_sock = {}
        for w in self._workers.values():
            for sock in (w.link.sock, w.link.monitor):
                poller.register(sock, zmq.POLLIN)
                by_sock[sock] = w
        closing_since = None
        try:
            while True:
                self._poll(poller, by_sock)
                if closing_since is None:
                    closing_since = self._take_commands()
                now = time.monotonic()
                if closing_since is not None:
                    waiting = [w for w in self._workers.values() if w.in_session and w.ended is None]
                    if not waiting or now - closing_since > CLOSE_WAIT_S:
                        return
                    continue
                self._check_flight(now)
                self._timers(now)
        except Exception as exc:     # never leave the caller waiting
            log.exception("coordinator I/O thread failed")
            if self._flight is not None:
                self._flight.reply.put(ClusterError(f"coordinator I/O failed: {exc}"))
            self._setup_done.set()
