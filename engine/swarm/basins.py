"""A swarm around the centre and small swarms around permuted centres, in one launch per iteration.

``MirroredSwarms(main, mirrors, perms)`` runs ``main`` (any single optimiser of
:mod:`swarmcap.swarm`) re-diversified around ``center`` and one small optimiser per row of
``perms`` ``(M, D)`` re-diversified around ``center[perm]`` (e.g. the pose with its left and
right limbs swapped). Every iteration concatenates all their particles into ONE fitness
call, so the other basins cost no launches of their own; each swarm follows only its own
bests (no exchange), so a basin is refined by its own particles rather than drained into
the main one, and the frame's result is the best over the swarms. ``last_basin`` tells
which won (0: the main swarm, j + 1: mirror j).

Randomness: the main swarm draws from the ``rng`` of ``step`` as it would alone; the
mirrors from streams seeded by one draw of it made after the main swarm's first draws.
"""
from __future__ import annotations

import numpy as np

from .pso import Fitness, StepResult, Steps, SwarmOptimiser, drive


class MirroredSwarms:
    """``main`` around the centre and ``mirrors[j]`` around ``center[perms[j]]``; same ``step``
    as the single optimisers (``n``: all particles; evaluations: all of them)."""

    def __init__(self, main: SwarmOptimiser, mirrors: list[SwarmOptimiser], perms: np.ndarray) -> None:
        perms = np.atleast_2d(np.asarray(perms, dtype=np.intp))
        if len(mirrors) != len(perms):
            raise ValueError(f"need one permutation per mirror swarm, got {len(perms)} for {len(mirrors)}")
        if perms.shape[1] != main.dim or any(m.dim != main.dim for m in mirrors):
            raise ValueError(f"mirrors must be index permutations of the {main.dim} dofs")
        if any(m.cfg.iterations_run != main.cfg.iterations_run for m in mirrors):
            raise ValueError("the mirror swarms must run as many iterations as the main swarm")
        self.main, self.mirrors, self.perms = main, list(mirrors), perms
        self.swarms: list[SwarmOptimiser] = [main, *self.mirrors]
        self.cfg = main.cfg
        self.dim = main.dim
        self.sizes = [s.n for s in self.swarms]
        self.n = int(sum(self.sizes))
        self.bounds = np.cumsum([0] + self.sizes)
        self.x = np.zeros((self.n, self.dim))
        self.last_basin = 0
        self.basin_fitness = np.full(len(self.swarms), np.inf)

    @property
    def mirror_particles(self) -> int:
        return self.mirrors[0].n if self.mirrors else 0

    def _gather(self, parts: list[np.ndarray]) -> np.ndarray:
        """All swarms' positions in one ``(n, D)`` array (the internal ``x``)."""
        for a, b, part in zip(self.bounds[:-1], self.bounds[1:], parts):
            self.x[a:b] = part
        return self.x

    def _split(self, f: np.ndarray) -> list[np.ndarray]:
        return [f[a:b] for a, b in zip(self.bounds[:-1], self.bounds[1:])]

    def _best(self) -> tuple[int, float]:
        ys = [s.best()[1] for s in self.swarms]
        j = int(np.argmin(ys))
        return j, float(ys[j])

    def step(self, fitness: Fitness, center: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> StepResult:
        """One frame: every swarm re-diversified around its centre, ``cfg.iterations_run``
        iterations, one fitness call of all ``n`` particles each."""
        return drive(self.steps(center, sigma, rng), fitness)

    def steps(self, center: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> Steps:
        """``step``'s frame loop as a generator (``swarmcap.swarm.pso.Steps``): yields all ``n``
        particles at once."""
        K = self.cfg.iterations_run
        center = np.asarray(center, dtype=np.float64)
        history = np.empty(K + 1)
        parts = [self.main.begin(center, sigma, rng)]
        base = int(rng.integers(0, 2**63 - 1))
        rngs = [rng] + [np.random.default_rng([base, j]) for j in range(len(self.mirrors))]
        parts += [m.begin(center[p], sigma, r) for m, p, r in zip(self.mirrors, self.perms, rngs[1:])]
        for swarm, f in zip(self.swarms, self._split((yield self._gather(parts)))):
            swarm.init(f)
        history[0] = self._best()[1]
        for k in range(1, K + 1):
            parts = [s.propose(k, r) for s, r in zip(self.swarms, rngs)]
            for swarm, f in zip(self.swarms, self._split((yield self._gather(parts)))):
                swarm.update(k, f)
            history[k] = self._best()[1]
        self.basin_fitness = np.array([s.best()[1] for s in self.swarms])
        j, y = self._best()
        self.last_basin = j
        return StepResult(self.swarms[j].best()[0].copy(), y, self.n * (K + 1), history, self.basin_fitness.copy())
