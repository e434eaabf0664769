"""One person's track over a take of several people, as ``track_people`` builds it and its
checkpoint saves it."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..track.tracker import FrameEstimate
from ..world.body import Body
from ..world.pose import JOINT_NAMES, LAYOUT


@dataclass
class PersonResult:
    """One person's track: ``frames`` ``(T,)`` of the take where they were tracked, poses
    ``(T, D)``, joints ``(T, 15, 3)`` mm, fitness ``(T,)``, ms per frame, how they started."""

    id: int
    body: Body
    start: dict
    frames: list = field(default_factory=list)
    estimates: list = field(default_factory=list)

    def add(self, est: FrameEstimate) -> None:
        self.frames.append(int(est.frame))
        self.estimates.append(est)

    @property
    def poses(self) -> np.ndarray:
        return np.array([e.pose for e in self.estimates]).reshape(-1, LAYOUT.size)

    @property
    def joints(self) -> np.ndarray:
        return np.array([e.joints for e in self.estimates]).reshape(-1, len(JOINT_NAMES), 3)

    @property
    def fitness(self) -> np.ndarray:
        return np.array([e.fitness for e in self.estimates], float)

    def column(self, name: str) -> np.ndarray:
        return np.array([getattr(e, name) for e in self.estimates], float)
