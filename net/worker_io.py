"""A worker's I/O thread: it alone owns the control socket (ROUTER).

It answers hellos with the worker's status, takes one coordinator's session at a time
(refusing others while busy), queues sessions, frames and ends for the compute thread
(``swarmcap.net.worker_jobs``), sends what the compute thread hands it (the outbox) to
the session's coordinator, heartbeats both ways, and drops the session of a coordinator
that fell silent. A message that breaks the protocol is dropped and counted; one this
code did not foresee is dropped and counted too (``dropped_failed``), never fatal.
``WorkerDaemon`` (``swarmcap.net.worker_daemon``) holds the state these methods use.
"""
from __future__ import annotations

import json
import logging
import os
import socket
import time

import zmq
from zmq.utils.monitor import recv_monitor_message

from .protocol import TO_WORKER, ProtocolError, SessionTimers, frame_key, pack, unpack
from .worker_jobs import Job

log = logging.getLogger("swarmcap.net.worker")


class WorkerIO:
    """The I/O thread's half of ``WorkerDaemon`` (see the module docstring)."""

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
            self.jobs.put(Job("end", self._owner_session, notify=False))
            self.cancel.set()
            log.warning("dropped session %s: %s", self._owner_session, reason)
        self._owner, self._owner_session = None, ""

    # ---------------------------------------------------------------- control messages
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
            self._on_session(ident, msg, mine, now)
        elif not mine:
            # a frame, heartbeat or end of a session this worker does not have (it restarted,
            # or the session was dropped): say so, so that the coordinator can set it up again
            if msg.kind == "frame":
                self.counters["dropped_wrong_session"] += 1
            self._reply(ident, "status", msg.session, self._status())
        else:
            self._last_heard = now
            if msg.kind == "frame":
                self._on_frame(msg, sum(len(f) for f in rest))
            elif msg.kind == "end":
                self.jobs.put(Job("end", msg.session, notify=True))
                self.cancel.set()
                self._owner, self._owner_session = None, ""
                self._last_ended = (ident, msg.session)

    def _on_session(self, ident: bytes, msg, mine: bool, now: float) -> None:
        if self._owner_session and not mine:
            self.counters["sessions_refused_busy"] += 1
            self._reply(ident, "refused", msg.session, {"reason": f"busy with session {self._owner_session}"})
            return
        if mine:
            return                          # a repeated request; the first one is being set up
        if not msg.session:
            self.counters["dropped_malformed"] += 1
            return
        try:
            timers = SessionTimers.parse(msg.header)
        except ProtocolError as exc:
            self.counters[f"dropped_{exc.reason}"] += 1
            self._reply(ident, "refused", msg.session, {"reason": str(exc)})
            return
        self._heartbeat_s, self._timeout_s = timers.heartbeat_s, timers.timeout_s
        self._owner, self._owner_session = ident, msg.session
        self._last_heard = self._last_sent = now
        self.jobs.put(Job("session", msg.session, msg))

    def _on_frame(self, msg, size: int) -> None:
        try:
            frame_key(msg.header)
            if size > self._frame_limit:
                raise ProtocolError(f"frame message of {size} bytes; this session's frames are at most "
                                    f"{self._frame_limit}", "oversized")
        except ProtocolError as exc:
            self.counters[f"dropped_{exc.reason}"] += 1
            return
        replaced, older_running = self.jobs.put_frame(Job("frame", msg.session, msg))
        if replaced:
            self.counters["frames_superseded"] += 1
        if older_running:
            self.cancel.set()

    # ---------------------------------------------------------------- the outbox and the monitor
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
        event = recv_monitor_message(self.monitor)["event"]
        if event == zmq.EVENT_DISCONNECTED:
            # a client left, or sent a part over MAXMSGSIZE and was cut off
            self.counters["connections_cut"] += 1
            return
        self.counters["clients_refused"] += 1
        log.warning("refused a client: %s", zmq.Event(event).name)

    # ---------------------------------------------------------------- the loop
    def _poll(self, poller: zmq.Poller) -> None:
        for sock, _ in poller.poll(int(min(self._heartbeat_s, 0.1) * 1000)):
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

    def _keep_session(self, now: float) -> None:
        """Heartbeat the session's coordinator; drop the session when it fell silent."""
        if not self._owner_session:
            return
        if now - self._last_heard > self._timeout_s:
            self.counters["coordinators_lost"] += 1
            self._drop_owner(f"no word from its coordinator for {self._timeout_s:g} s")
        elif now - self._last_sent >= self._heartbeat_s:
            self._reply(self._owner, "heartbeat", self._owner_session)
            self._last_sent = now

    def _io_loop(self) -> None:
        poller = zmq.Poller()
        for sock in (self.control, self._outbox_pull, self.monitor):
            poller.register(sock, zmq.POLLIN)
        while not self._stop.is_set():
            self._poll(poller)
            self._keep_session(time.monotonic())
        # leaving: flush what the compute thread said, then tell the coordinator
        while self._outbox_pull.poll(0):
            self._on_outbox(self._outbox_pull.recv_multipart())
        if self._owner_session:
            self._reply(self._owner, "leaving", self._owner_session, {"reason": "stopped"})
