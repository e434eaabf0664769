"""Jobs between a worker's two threads: the I/O thread queues them, the compute thread runs them.

Session and end jobs run in order; of frames only the newest pending one is kept (a
frame superseded before it started is never run, one superseded while running is
abandoned at its next evaluation: ``Superseded``).
"""
from __future__ import annotations

import collections
import threading
from dataclasses import dataclass

from .protocol import Message


@dataclass
class Job:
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


class Jobs:
    """Session and end jobs in order; at most one pending frame, the newest."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._fifo: collections.deque[Job] = collections.deque()
        self._frame: Job | None = None
        self.running: Job | None = None

    def put(self, job: Job) -> None:
        with self._cv:
            if job.kind == "end":
                self._frame = None
            self._fifo.append(job)
            self._cv.notify()

    def put_frame(self, job: Job) -> tuple[bool, bool]:
        """Queue a frame; returns (a pending frame was replaced, the running frame is older)."""
        with self._cv:
            replaced = self._frame is not None
            self._frame = job
            running = self.running
            self._cv.notify()
            return replaced, running is not None and running.kind == "frame" and running.key < job.key

    def get(self, timeout: float) -> Job | None:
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


class Superseded(Exception):
    """A newer frame (or the end of the session) arrived while this one was being optimised."""
