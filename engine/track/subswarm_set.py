"""What the tracker asks of the sub-swarms of a frame, wherever they run.

A ``SubSwarmSet`` takes one frame (its ``Observation``, or its images when the set
observes them itself) and the re-diversification centre, and gives the best pose it
found. ``LocalSubSwarms`` runs them in this process on the tracker's fitness; a remote
set (``swarmcap.net.coordinator.Coordinator``, made by ``swarmcap.net.on_workers``) runs
them on worker daemons. The tracker knows only this interface.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from ..world.random_streams import frame_stream


@dataclass(frozen=True)
class SetStep:
    """The outcome of one frame: best pose ``(D,)``, its fitness, evaluations spent, and a
    report of how the frame went (a remote set's per-frame record; None in-process)."""

    pose: np.ndarray
    fitness: float
    evaluations: int
    report: Any = None


@runtime_checkable
class SubSwarmSet(Protocol):
    """Sub-swarms that optimise one frame at a time.

    ``needs``: what ``step`` must be given, ``"observation"`` or ``"images"`` (with
    optional masks); ``step`` returns a ``SetStep``; ``summary`` its counters (a dict,
    empty in-process); ``close`` ends it.
    """

    needs: str

    def step(self, frame: int, center: np.ndarray, observation=None, images=None, masks=None) -> SetStep: ...

    def summary(self) -> dict: ...

    def close(self) -> None: ...


#: ``score(observation, poses (N, D)) -> fitness (N,)``: the tracker's own fitness, which a
#: remote set uses to check the one pose it chooses per frame
Score = Callable[[Any, np.ndarray], np.ndarray]


class RemoteFactory(Protocol):
    """Makes a remote ``SubSwarmSet`` for a tracker (see ``swarmcap.net.on_workers``)."""

    def __call__(self, cameras, body, config, backgrounds: Sequence[np.ndarray] | None, preprocess,
                 score: Score) -> SubSwarmSet: ...


class LocalSubSwarms:
    """The tracker's optimiser (one swarm or sub-swarms sharing through an ``Exchange``) on
    its OpenCL fitness, in this process.

    optimiser: anything with ``step(evaluate, center, sigma, rng)`` (``swarmcap.swarm``);
    fitness: ``evaluate(observation, poses (N, D)) -> (N,)``; sigma: Sigma_0 ``(D,)``;
    seed: the run's seed (frame t draws from ``default_rng([seed, t])``).
    """

    needs = "observation"

    def __init__(self, optimiser, fitness, sigma: np.ndarray, seed: int):
        self.optimiser = optimiser
        self.fitness = fitness
        self.sigma = np.asarray(sigma, dtype=np.float64)
        self.seed = int(seed)

    def step(self, frame: int, center: np.ndarray, observation=None, images=None, masks=None) -> SetStep:
        if observation is None:
            raise ValueError("in-process sub-swarms need the frame's observation")
        if hasattr(self.optimiser, "frame"):
            self.optimiser.frame = int(frame)      # sub-swarms tag their exchanges with the frame index
        fitness = self.fitness
        result = self.optimiser.step(lambda poses: fitness.evaluate(observation, poses), center, self.sigma,
                                     frame_stream(self.seed, frame))
        return self.outcome(result)

    def steps(self, frame: int, center: np.ndarray):
        """Frame ``frame``'s search as a generator (``swarmcap.swarm.pso.Steps``) with the
        random stream ``step`` draws from, for a caller that scores several sets' positions
        in one launch; None for sub-swarms sharing through an exchange (they have no
        generator form)."""
        steps = getattr(self.optimiser, "steps", None)
        return None if steps is None else steps(center, self.sigma, frame_stream(self.seed, frame))

    @staticmethod
    def outcome(result) -> SetStep:
        """The ``SetStep`` of an optimiser's ``StepResult``."""
        return SetStep(pose=np.asarray(result.best, dtype=np.float64), fitness=float(result.best_fitness),
                       evaluations=int(result.evaluations))

    def summary(self) -> dict:
        return {}

    def close(self) -> None:
        return None
