"""Frames of several free-running cameras grouped by time.

The rule, with T the frame period and each camera's newest frame the only one kept:

1. Wait until some camera has a frame newer than the last one used from it. Of the
   cameras' newest unused frames, those more than T older than the newest of all are
   stale (that camera's next frame is due) and do not count; the oldest of the others
   opens the group's window ``[t0, t0 + T)``.
2. Each camera contributes its frame captured in the window; a camera without one is
   waited on until the window closes (at most one period).
3. The group's time is the window's middle, ``t0 + T/2``: every frame of a group lies
   within half a frame period of it, and free-running cameras each have exactly one
   frame in every such window.
4. A camera that has delivered nothing for ``stall_s`` is *stalled*: it is reported, not
   waited on, and the groups go without it; its next frame reports it *back* and it joins
   again. A camera missing from one group without being stalled is counted as missing.

No frame is used twice. A tracker faster than the cameras gets one group per period;
a slower one gets the newest group each time it asks, and the frames in between are
dropped, never queued, so the latency stays bounded.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Sequence


@dataclass(frozen=True)
class Group:
    """One group: ``frames`` per camera (a ``Frame`` or None where missing), ``time`` the
    group's time (the middle of its window, ``clock`` s) and ``formed`` when it was complete."""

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
        self._notified = all(hasattr(cap, "listeners") for cap in self.captures)
        for cap in self.captures:
            if self._notified:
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
        # 1. some camera with a new frame
        while True:
            now = self.clock()
            self._check_stalls(now)
            frames: list = [self._unused(k) for k in range(n)]
            if any(f is not None for f in frames):
                break
            if now - start >= timeout:
                return None
            if self._notified:
                self._arrived.wait(min(0.05, max(0.0, start + timeout - now)))
                self._arrived.clear()
            else:                        # captures without listeners (simulated): ask each in turn
                for k in self.live() or range(n):
                    if self.captures[k].wait_newer(self.used_seq[k], min(now + 0.005, start + timeout)):
                        break
        newest = max(f.time for f in frames if f is not None)
        t0 = min(f.time for f in frames if f is not None and f.time >= newest - T)
        end = t0 + T
        # 2. each camera's frame in [t0, t0 + T); the others waited on until the window closes
        live = set(self.live())
        for k in range(n):
            f = frames[k]
            if f is not None and t0 <= f.time < end:
                continue
            frames[k] = None
            if k in live:
                seq = self.used_seq[k] if f is None else max(self.used_seq[k], f.seq)
                newer = self.captures[k].wait_newer(seq, end)
                frames[k] = newer if newer is not None and t0 <= newer.time < end else None
        formed = self.clock()
        self._check_stalls(formed)
        for k, f in enumerate(frames):
            if f is not None:
                self.used_seq[k] = f.seq
                self.tally[k].used += 1
            elif not self.tally[k].stalled:
                self.tally[k].missing += 1
        return Group(frames=tuple(frames), time=t0 + T / 2.0, formed=formed)

    def drain_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out
