"""Frames of several free-running cameras grouped by time.

The rule, with T the frame period:

1. Wait for the first camera that has a frame newer than the last one used from it, then
   until every other live camera has one too, at most one period (plus half a period
   of delivery jitter) later.
2. The group's time is the newest of those frames' capture times. A camera's frame
   belongs to the group when it lies within T/2 of the group's time; a camera whose newest
   frame is older is waited on until T/2 after the group's time for its next one.
3. A camera that has delivered nothing for ``stall_s`` is *stalled*: it is reported, not
   waited on, and the groups go without it; its next frame reports it *back* and it joins
   again. A camera missing from one group without being stalled is counted as missing.

So every frame of a group lies within half a period of the group's time (the group spans
at most one period), no frame is used twice, and since only each camera's newest frame
is kept, a tracker slower than the cameras takes the newest group each time: the
frames in between are dropped, never queued.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Sequence

#: extra wait for the other cameras' frames in step 1, as a share of the period
JITTER_PERIODS = 0.5


@dataclass(frozen=True)
class Group:
    """One group: ``frames`` per camera (a ``Frame`` or None where missing), ``time`` the
    group's time (``clock`` s) and ``formed`` when it was complete."""

    frames: tuple
    time: float
    formed: float

    @property
    def present(self) -> list[int]:
        return [k for k, f in enumerate(self.frames) if f is not None]

    @property
    def missing(self) -> list[int]:
        return [k for k, f in enumerate(self.frames) if f is None]

    @property
    def oldest(self) -> float:
        return min(f.time for f in self.frames if f is not None)

    @property
    def spread_ms(self) -> float:
        times = [f.time for f in self.frames if f is not None]
        return (max(times) - min(times)) * 1e3


@dataclass
class CameraTally:
    """Per camera: frames used, groups it was missing from (not stalled), stalls and returns."""

    used: int = 0
    missing: int = 0
    stalls: int = 0
    returns: int = 0
    stalled: bool = False


@dataclass(frozen=True)
class Event:
    """A camera stalled or came back: ``kind`` "stalled" | "back", at ``time`` (clock s)."""

    camera: int
    kind: str
    time: float


class Grouper:
    """Groups of the newest frames of ``captures`` (objects with ``latest()``,
    ``wait_newer(seq, deadline)`` and ``received``), ``period_s`` apart; see the module
    docstring. ``events`` collects stalls and returns (drained by the caller)."""

    def __init__(self, captures: Sequence, period_s: float, stall_s: float = 0.5, clock=time.monotonic):
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.captures = list(captures)
        self.period = float(period_s)
        self.stall_s = float(stall_s)
        self.clock = clock
        self.used_seq = [0] * len(self.captures)
        self.tally = [CameraTally() for _ in self.captures]
        self.events: list[Event] = []
        self._started = clock()
        # woken by any capture's new frame (captures with ``listeners``)
        self._arrived = threading.Event()
        for cap in self.captures:
            if hasattr(cap, "listeners"):
                cap.listeners.append(self._arrived)

    # ------------------------------------------------------------ stalls
    def _check_stalls(self, now: float) -> None:
        """Stalled: the newest frame (or the start, before any) older than ``stall_s``."""
        for k, cap in enumerate(self.captures):
            f = cap.latest()
            last = self._started if f is None else f.time
            stalled = now - last > self.stall_s
            t = self.tally[k]
            if stalled and not t.stalled:
                t.stalls += 1
                self.events.append(Event(k, "stalled", now))
            elif t.stalled and not stalled:
                t.returns += 1
                self.events.append(Event(k, "back", now))
            t.stalled = stalled

    def live(self) -> list[int]:
        """Cameras not stalled."""
        return [k for k, t in enumerate(self.tally) if not t.stalled]

    def dropped(self) -> list[int]:
        """Per camera: frames received but never used in a group."""
        return [max(0, cap.received - t.used) for cap, t in zip(self.captures, self.tally)]

    # ------------------------------------------------------------ groups
    def _unused(self, k: int):
        f = self.captures[k].latest()
        return f if f is not None and f.seq > self.used_seq[k] else None

    def next(self, timeout: float = 1.0) -> Group | None:
        """The next group (see the rule), or None when no camera delivered within ``timeout`` s."""
        T = self.period
        start = self.clock()
        n = len(self.captures)
        # 1. the first camera with a new frame
        first = None
        while first is None:
            now = self.clock()
            self._check_stalls(now)
            for k in range(n):
                if self._unused(k) is not None:
                    first = k
                    break
            if first is None:
                if now - start >= timeout:
                    return None
                self._arrived.wait(min(0.05, max(0.0, start + timeout - now)))
                self._arrived.clear()
        t_first = self._unused(first).time
        frames: list = [self._unused(k) for k in range(n)]
        # ... then every other live camera, at most a period and the jitter later
        deadline = t_first + T * (1.0 + JITTER_PERIODS)
        for k in self.live():
            if frames[k] is None:
                frames[k] = self.captures[k].wait_newer(self.used_seq[k], deadline)
        # 2. the group's time; cameras whose frame is too old wait for their next
        t_group = max(f.time for f in frames if f is not None)
        half = T / 2.0
        for k in range(n):
            f = frames[k]
            if f is not None and f.time >= t_group - half:
                continue
            if k in self.live():
                newer = self.captures[k].wait_newer(f.seq if f is not None else self.used_seq[k], t_group + half)
                frames[k] = newer if newer is not None and abs(newer.time - t_group) <= half else None
            else:
                frames[k] = None
        formed = self.clock()
        self._check_stalls(formed)
        for k, f in enumerate(frames):
            if f is not None:
                self.used_seq[k] = f.seq
                self.tally[k].used += 1
            elif not self.tally[k].stalled:
                self.tally[k].missing += 1
        return Group(frames=tuple(frames), time=t_group, formed=formed)

    def drain_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out
