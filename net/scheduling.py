"""Frame scheduling on the workers: which sub-swarms go where (``assign``), the frame in
flight (``Flight``) and what to do with it next (``next_step``).

A frame is sent to the workers that are ready, each given a contiguous block of the
sub-swarm ids. It is decided when every worker given sub-swarms has answered, or at the
deadline (``deadline_ms`` after its first sending) once one has. A worker lost in the
first half of the deadline has the frame sent again to those still up, with every
sub-swarm; when no answer at all can come any more it is sent again to whoever is ready,
at most ``MAX_ATTEMPTS - 1`` times. It fails (``ClusterError``) when no worker is up, or
can answer, any more.
"""
from __future__ import annotations

import enum
import queue
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .protocol import MAX_ATTEMPTS
from .worker_state import Worker


class ClusterError(RuntimeError):
    """The workers cannot give an estimate (none reachable, none answered, all refused)."""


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


@dataclass
class Flight:
    """One frame on its way: what is sent (``data``, ``buffers``, the centre ``(D,)``), to
    whom (``assignment``), the answers ``{worker: (fitness, pose, header)}``, the times
    (``time.monotonic`` s) and the caller's ``reply`` queue."""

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


class Step(enum.Enum):
    """What the I/O thread does next with the frame in flight."""

    WAIT = "wait"
    DISPATCH = "dispatch"              # first sending, to the workers ready
    RESEND_LOST = "resend_lost"        # a worker was lost early: again, to those ready
    RESEND_NONE = "resend_none"        # no answer can come: again, to those ready
    FINISH = "finish"                  # decided (the deadline ended it when some are still working)
    FINISH_DEADLINE = "finish_deadline"
    FAIL_NOT_UP = "fail_not_up"
    FAIL_CANNOT_ANSWER = "fail_cannot_answer"
    FAIL_NO_ANSWER = "fail_no_answer"


def next_step(f: Flight, workers: Mapping[str, Worker], now: float, deadline_s: float, timeout_s: float,
              setup_timeout_s: float) -> Step:
    """The next step for ``f`` at ``now`` (s), given the workers' states and the cluster's
    deadline (s), silence timeout (s) and setup timeout (s)."""
    ready = [e for e, w in workers.items() if w.ready]
    if not f.assignment:
        if ready:
            return Step.DISPATCH
        return Step.FAIL_NOT_UP if now - f.sent_at > timeout_s else Step.WAIT
    pending = [e for e in f.assignment if e not in f.answers]
    alive = [e for e in pending if workers[e].ready]
    lost = len(alive) < len(pending)
    can_resend = bool(ready) and f.attempt + 1 < MAX_ATTEMPTS
    if lost and can_resend and now - f.first_sent < deadline_s / 2:
        return Step.RESEND_LOST
    if f.answers and (not alive or now >= f.deadline):
        return Step.FINISH_DEADLINE if alive else Step.FINISH
    if not f.answers and not alive:
        if not ready and not any(w.hopeful for w in workers.values()):
            return Step.FAIL_CANNOT_ANSWER
        if can_resend:
            return Step.RESEND_NONE
        if now - f.sent_at > timeout_s + setup_timeout_s:
            return Step.FAIL_NOT_UP
        return Step.WAIT
    if not f.answers and now >= f.deadline + timeout_s:
        return Step.FAIL_NO_ANSWER
    return Step.WAIT
