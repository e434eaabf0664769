"""Several swarms of one algorithm in one process, sharing bests through an :class:`Exchange`.

The N particles are split as evenly as possible over the S swarms (e.g. 300 = 8 x 37-38).
Each iteration concatenates all swarms' particles into ONE fitness call of N rows, then
each swarm updates itself; after the initial evaluation and every ``exchange_every``
iterations (and always after the last), every swarm publishes its best ``(g, y)`` and then
collects what the others published for this frame, adopting the best received pose as its
g if it is better than its own (APF: it also replaces the worst particle). All swarms
re-diversify around the ``center`` the caller passes. The frame's result is the best over
the swarms (after the final exchange, so it also covers remote swarms that published).

Randomness: each swarm draws from its own stream, seeded by one number drawn from the
``rng`` of ``step`` and the swarm's id. Processes that share a seed and a frame (every
node of a cluster derives its ``rng`` from ``(seed, frame)``) but run other swarm ids
therefore explore differently, while one process stays reproducible.
"""
from __future__ import annotations

import logging

import numpy as np

from .config import SwarmConfig
from .exchange import Exchange, LocalExchange
from .pso import Fitness, StepResult, SwarmOptimiser, evaluate

log = logging.getLogger(__name__)


def split_particles(total: int, count: int) -> list[int]:
    """Sizes of ``count`` swarms summing to ``total``, differing by at most one."""
    base, extra = divmod(int(total), int(count))
    return [base + (1 if i < extra else 0) for i in range(count)]


class SubSwarms:
    """S sub-swarms of ``cfg.algorithm``; same ``step`` as the single optimisers.

    count: S (default ``cfg.swarms``); exchange: an :class:`Exchange` (default a new
    :class:`LocalExchange`); swarm_ids: the ids these swarms publish under (default
    0..S-1; a network layer gives each process its own range). ``frame`` counts steps.
    """

    def __init__(
        self,
        cfg: SwarmConfig,
        count: int | None = None,
        exchange: Exchange | None = None,
        *,
        dim: int,
        lower: np.ndarray,
        upper: np.ndarray,
        periodic: np.ndarray | None = None,
        swarm_ids: list[int] | None = None,
    ) -> None:
        from . import _single_optimiser

        self.cfg = cfg
        self.count = int(cfg.swarms if count is None else count)
        if not 1 <= self.count <= cfg.particles:
            raise ValueError(f"need 1 <= count <= particles, got {self.count}")
        self.exchange = LocalExchange() if exchange is None else exchange
        self.swarm_ids = list(range(self.count)) if swarm_ids is None else [int(i) for i in swarm_ids]
        if len(self.swarm_ids) != self.count:
            raise ValueError("need one swarm id per swarm")
        self.sizes = split_particles(cfg.particles, self.count)
        self.swarms: list[SwarmOptimiser] = [
            _single_optimiser(cfg.with_(particles=n, swarms=1), dim, lower, upper, periodic) for n in self.sizes
        ]
        self.dim = int(dim)
        self.n = int(cfg.particles)
        self.bounds = np.cumsum([0] + self.sizes)
        self.x = np.zeros((self.n, self.dim))
        self.frame = 0
        self.adoptions = np.zeros(self.count, dtype=np.int64)

    def _evaluate_all(self, fitness: Fitness, parts: list[np.ndarray]) -> list[np.ndarray]:
        for (a, b), part in zip(zip(self.bounds[:-1], self.bounds[1:]), parts):
            self.x[a:b] = part
        f = evaluate(fitness, self.x)
        return [f[a:b] for a, b in zip(self.bounds[:-1], self.bounds[1:])]

    def _share(self) -> None:
        for sid, swarm in zip(self.swarm_ids, self.swarms):
            g, y = swarm.best()
            if np.isfinite(y):
                self.exchange.publish(sid, self.frame, g, y)
        for j, (sid, swarm) in enumerate(zip(self.swarm_ids, self.swarms)):
            received = self.exchange.collect(sid, self.frame)
            if received:
                pose, fit = min(received, key=lambda item: item[1])
                if swarm.adopt(pose, fit):
                    self.adoptions[j] += 1

    def _best(self) -> tuple[np.ndarray, float]:
        ys = [swarm.best()[1] for swarm in self.swarms]
        j = int(np.argmin(ys))
        return self.swarms[j].best()[0], float(ys[j])

    def swarm_streams(self, rng: np.random.Generator) -> list[np.random.Generator]:
        """One generator per swarm from ``(one draw of rng, swarm id)``."""
        base = int(rng.integers(0, 2**63 - 1))
        return [np.random.default_rng([base, sid]) for sid in self.swarm_ids]

    def step(self, fitness: Fitness, center: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> StepResult:
        """One frame for all swarms: ``cfg.evaluations`` evaluations, one call per iteration."""
        K = self.cfg.iterations_run
        every = self.cfg.exchange_every
        history = np.empty(K + 1)
        rngs = self.swarm_streams(rng)
        parts = [swarm.begin(center, sigma, r) for swarm, r in zip(self.swarms, rngs)]
        for swarm, f in zip(self.swarms, self._evaluate_all(fitness, parts)):
            swarm.init(f)
        evaluations = self.n
        self._share()
        history[0] = self._best()[1]
        for k in range(1, K + 1):
            parts = [swarm.propose(k, r) for swarm, r in zip(self.swarms, rngs)]
            for swarm, f in zip(self.swarms, self._evaluate_all(fitness, parts)):
                swarm.update(k, f)
            evaluations += self.n
            if k % every == 0 or k == K:
                self._share()
            history[k] = self._best()[1]
        g, y = self._best()
        per_swarm = np.array([swarm.best()[1] for swarm in self.swarms])
        log.debug("subswarms frame %d: best %.6g, per swarm %s", self.frame, y, per_swarm)
        self.frame += 1
        return StepResult(g.copy(), y, evaluations, history, per_swarm)
