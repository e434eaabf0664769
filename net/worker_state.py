"""What a coordinator knows of each worker: its state, and the transitions the events make.

::

    CONNECTING --status, no session--> SETUP --ready--> READY
        ^                                |                |
        |      handshake                 +--lost----------+--> DEAD --handshake--> CONNECTING
        +------------------------------ REFUSED (a failed handshake, busy with another
                                                 session, or our session refused)

A worker refused for being busy is asked again now and then; one whose handshake failed
is taken back when a later handshake succeeds; one that refused our session is not.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from .links import Link
from .protocol import WorkerStatus


class WorkerState(str, enum.Enum):
    """A worker's state (its value is the name reported in ``states()`` and ``summary.json``)."""

    CONNECTING = "connecting"
    SETUP = "setup"
    READY = "ready"
    DEAD = "dead"
    REFUSED = "refused"

    def __str__(self) -> str:
        return self.value


class Refusal(enum.Enum):
    """Why a REFUSED worker is refused."""

    HANDSHAKE = "handshake"          # our key refused, or another protocol
    BUSY = "busy"                    # serving another coordinator's session
    SESSION = "session"              # it refused our session (limits, a failure setting it up)


@dataclass
class Worker:
    """One worker of a coordinator: its link, state and counters (times: ``time.monotonic`` s)."""

    endpoint: str
    link: Link
    state: WorkerState = WorkerState.CONNECTING
    refusal: Refusal | None = None
    reason: str = ""
    last_heard: float = 0.0
    last_sent: float = 0.0
    setup_since: float = 0.0
    joined: bool = False
    answered: int = 0
    missing: int = 0
    ended: dict | None = None
    status: WorkerStatus | None = None

    @property
    def sock(self):
        return self.link.sock

    @property
    def ready(self) -> bool:
        return self.state is WorkerState.READY

    @property
    def in_session(self) -> bool:
        """Ready, or setting up our session: heartbeats go to it and its silence counts."""
        return self.state in (WorkerState.READY, WorkerState.SETUP)

    @property
    def unconnected(self) -> bool:
        """Not (or no longer) answering: hellos go to it until it does."""
        return self.state in (WorkerState.CONNECTING, WorkerState.DEAD)

    @property
    def busy(self) -> bool:
        return self.state is WorkerState.REFUSED and self.refusal is Refusal.BUSY

    @property
    def hopeful(self) -> bool:
        """Not ready now, but may still be (reconnecting, setting up, or busy for a while)."""
        return self.unconnected or self.state is WorkerState.SETUP or self.busy

    def refuse(self, refusal: Refusal, reason: str) -> None:
        self.state, self.refusal, self.reason = WorkerState.REFUSED, refusal, reason

    def handshake_ok(self) -> bool:
        """A handshake succeeded: whether to say hello (it was unconnected, or refused at the handshake)."""
        if self.unconnected or (self.state is WorkerState.REFUSED and self.refusal is Refusal.HANDSHAKE):
            self.state, self.refusal = WorkerState.CONNECTING, None
            return True
        return False

    def handshake_failed(self, reason: str) -> None:
        self.reason = reason
        if self.unconnected:
            self.state, self.refusal = WorkerState.REFUSED, Refusal.HANDSHAKE
        elif self.busy:
            self.refusal = Refusal.HANDSHAKE      # its latest word: our handshake failed

    def describe(self) -> str:
        return f"{self.state}{' (' + self.reason + ')' if self.reason else ''}"
