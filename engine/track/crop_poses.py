"""Which pose places the person models' crops of a frame, shared between threads.

The crops of frame ``i`` come from the estimate of frame ``i - LAG`` (the start pose
before there is one). ``LAG = 2`` lets the person models of frame ``i`` run while frame
``i - 1`` is optimised, and every run of the same settings uses the same crops,
streamed or not: a seeded run stays reproducible. A person moves little in two frames
(80 ms at 25 fps); the crops are 5 torso lengths wide.
"""
from __future__ import annotations

import threading

import numpy as np

LAG = 2


class CropPoses:
    """Poses by frame: ``start(frame, pose, previous)`` before tracking from ``frame``,
    ``put(frame, pose)`` after each frame, ``pose_for(i)`` the pose that places frame
    ``i``'s crops, waiting for it (``halt``: a ``threading.Event`` that ends the wait,
    then None)."""

    def __init__(self, lag: int = LAG):
        if lag < 1:
            raise ValueError(f"lag must be >= 1, got {lag}")
        self.lag = int(lag)
        self._poses: dict[int, np.ndarray] = {}
        self._first = 0
        self._cond = threading.Condition()

    def start(self, frame: int, pose: np.ndarray, previous: np.ndarray | None = None) -> None:
        with self._cond:
            self._poses = {frame - 1: np.array(pose, dtype=np.float64)}
            if previous is not None:
                self._poses[frame - 2] = np.array(previous, dtype=np.float64)
            self._first = int(frame)
            self._cond.notify_all()

    def put(self, frame: int, pose: np.ndarray) -> None:
        with self._cond:
            self._poses[int(frame)] = np.array(pose, dtype=np.float64)
            for old in [f for f in self._poses if f < frame - 4 * self.lag]:
                del self._poses[old]
            self._cond.notify_all()

    def _key(self, i: int) -> int:
        want = i - self.lag
        lowest = min(self._poses) if self._poses else self._first - 1
        return max(want, lowest)

    def pose_for(self, i: int, halt: threading.Event | None = None) -> np.ndarray | None:
        with self._cond:
            while True:
                if self._poses:
                    key = self._key(i)
                    if key in self._poses:
                        return self._poses[key].copy()
                if halt is not None and halt.is_set():
                    return None
                self._cond.wait(timeout=0.05)
