"""How sub-swarms share their best particles (in-process now, ZeroMQ later).

An :class:`Exchange` carries ``(pose (D,), fitness)`` pairs tagged with the publishing
swarm and the frame number. ``collect`` is non-blocking: it returns whatever the *other*
swarms have published for that frame so far (possibly nothing), which is what makes the
sharing asynchronous: a swarm never waits for another.
"""
from __future__ import annotations

import threading
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Exchange(Protocol):
    def publish(self, swarm_id: int, frame: int, pose: np.ndarray, fitness: float) -> None: ...

    def collect(self, swarm_id: int, frame: int) -> list[tuple[np.ndarray, float]]: ...


class BestsBoard:
    """Each swarm's best publication per frame: the board behind every ``Exchange``.

    ``record`` keeps a swarm's entry for a frame when the new fitness is lower or equal
    (a copy of the pose ``(D,)``); ``others`` gives the entries of a frame from swarms
    other than one, in swarm-id order (copies); ``forget_before`` drops older frames.
    Not locked: the exchange that owns it holds its own lock.
    """

    def __init__(self) -> None:
        self._frames: dict[int, dict[int, tuple[np.ndarray, float]]] = {}

    def record(self, swarm_id: int, frame: int, pose: np.ndarray, fitness: float) -> None:
        board = self._frames.setdefault(int(frame), {})
        old = board.get(int(swarm_id))
        if old is None or float(fitness) <= old[1]:
            board[int(swarm_id)] = (np.array(pose, dtype=np.float64, copy=True), float(fitness))

    def others(self, swarm_id: int, frame: int) -> list[tuple[np.ndarray, float]]:
        board = self._frames.get(int(frame), {})
        return [(pose.copy(), fit) for sid, (pose, fit) in sorted(board.items()) if sid != int(swarm_id)]

    def forget_before(self, frame: int) -> None:
        for f in [f for f in self._frames if f < frame]:
            del self._frames[f]

    @property
    def newest(self) -> int | None:
        return max(self._frames) if self._frames else None

    def clear(self) -> None:
        self._frames.clear()


class LocalExchange:
    """In-process exchange: keeps each swarm's best publication per frame.

    keep_frames: publications for frames older than the newest minus ``keep_frames`` are
    dropped. Thread-safe (one lock), so swarms may also run in threads.
    """

    def __init__(self, keep_frames: int = 4) -> None:
        self.keep_frames = int(keep_frames)
        self._board = BestsBoard()
        self._lock = threading.Lock()
        self.published = 0

    def publish(self, swarm_id: int, frame: int, pose: np.ndarray, fitness: float) -> None:
        with self._lock:
            self.published += 1
            self._board.record(swarm_id, frame, pose, fitness)
            self._board.forget_before(self._board.newest - self.keep_frames)

    def collect(self, swarm_id: int, frame: int) -> list[tuple[np.ndarray, float]]:
        with self._lock:
            return self._board.others(swarm_id, frame)


class NullExchange:
    """No sharing (independent swarms): publish drops, collect returns nothing."""

    def publish(self, swarm_id: int, frame: int, pose: np.ndarray, fitness: float) -> None:
        return None

    def collect(self, swarm_id: int, frame: int) -> list[tuple[np.ndarray, float]]:
        return []
