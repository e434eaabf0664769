"""The coordinator's pure parts: the workers' state machine and the frame scheduling's next step."""
import queue

import numpy as np
import pytest

from swarmcap.net.scheduling import Flight, Step, assign, next_step
from swarmcap.net.worker_state import Refusal, Worker, WorkerState

DEADLINE, TIMEOUT, SETUP = 1.0, 2.0, 10.0


def _worker(endpoint, state=WorkerState.READY, refusal=None):
    return Worker(endpoint=endpoint, link=None, state=state, refusal=refusal)


def _flight(**kw):
    return Flight(frame=3, center=np.zeros(1), data={}, buffers=[], reply=queue.Queue(), **kw)


def test_a_busy_worker_is_hopeful_and_one_that_refused_our_session_is_not():
    busy = _worker("a", WorkerState.REFUSED, Refusal.BUSY)
    refused = _worker("b", WorkerState.REFUSED, Refusal.SESSION)
    assert busy.busy and busy.hopeful
    assert not refused.busy and not refused.hopeful
    for state in (WorkerState.CONNECTING, WorkerState.SETUP, WorkerState.DEAD):
        assert _worker("c", state).hopeful
    assert not _worker("d", WorkerState.READY).hopeful


def test_a_handshake_refusal_is_taken_back_by_a_later_handshake_a_session_refusal_is_not():
    w = _worker("a", WorkerState.CONNECTING)
    w.handshake_failed("refused our key")
    assert (w.state, w.refusal, w.reason) == (WorkerState.REFUSED, Refusal.HANDSHAKE, "refused our key")
    assert w.handshake_ok() and (w.state, w.refusal) == (WorkerState.CONNECTING, None)
    w.refuse(Refusal.SESSION, "refused the session: limits")
    assert not w.handshake_ok() and w.state is WorkerState.REFUSED
    ready = _worker("b", WorkerState.READY)
    ready.handshake_failed("refused our key")              # a reconnection's handshake: the state stays
    assert ready.state is WorkerState.READY and ready.reason == "refused our key"
    assert str(WorkerState.READY) == "ready" and f"{WorkerState.DEAD}" == "dead"


def test_assign_gives_contiguous_blocks_differing_by_one_at_most():
    assert assign(5, ["a", "b"]) == {"a": (0, 1, 2), "b": (3, 4)}
    assert assign(2, ["a", "b", "c"]) == {"a": (0,), "b": (1,)}
    assert assign(3, []) == {}


@pytest.mark.parametrize("case, expected", [
    ("unsent, one ready", Step.DISPATCH),
    ("unsent, none ready, not long", Step.WAIT),
    ("unsent, none ready past the timeout", Step.FAIL_NOT_UP),
    ("lost early", Step.RESEND_LOST),
    ("lost late, the other answered", Step.FINISH),
    ("lost late, none answered, another ready", Step.RESEND_NONE),
    ("all answered", Step.FINISH),
    ("one answered, one working, at the deadline", Step.FINISH_DEADLINE),
    ("one answered, one working, before the deadline", Step.WAIT),
    ("none can answer, none hopeful", Step.FAIL_CANNOT_ANSWER),
    ("none can answer, one busy elsewhere", Step.WAIT),
    ("no answer past deadline and timeout", Step.FAIL_NO_ANSWER),
])
def test_the_frame_in_flight_moves_on_as_its_workers_go(case, expected):
    a, b = _worker("a"), _worker("b")
    workers = {"a": a, "b": b}
    now = 100.0
    f = _flight(assignment={"a": (0,), "b": (1,)}, first_sent=now - 0.1, sent_at=now - 0.1, deadline=now + 0.9)
    if case.startswith("unsent"):
        f.assignment = {}
        if "none ready" in case:
            a.state = b.state = WorkerState.REFUSED
            a.refusal = b.refusal = Refusal.SESSION
        if "past the timeout" in case:
            f.sent_at = now - TIMEOUT - 0.1
    elif case == "lost early":
        b.state = WorkerState.DEAD
    elif case == "lost late, the other answered":
        b.state = WorkerState.DEAD
        f.first_sent = now - 0.6
        f.answers = {"a": (0.1, None, {})}
    elif case == "lost late, none answered, another ready":
        f.assignment = {"a": (0, 1)}
        a.state = WorkerState.DEAD
        f.first_sent = now - 0.6
    elif case == "all answered":
        f.answers = {"a": (0.1, None, {}), "b": (0.2, None, {})}
    elif case.startswith("one answered"):
        f.answers = {"a": (0.1, None, {})}
        if "at the deadline" in case:
            f.deadline = now
    elif case.startswith("none can answer"):
        a.state, a.refusal = WorkerState.REFUSED, Refusal.SESSION
        b.state, b.refusal = WorkerState.REFUSED, Refusal.SESSION
        if "busy" in case:
            b.refusal = Refusal.BUSY
    elif case == "no answer past deadline and timeout":
        f.deadline = now - TIMEOUT
    assert next_step(f, workers, now, DEADLINE, TIMEOUT, SETUP) is expected
