"""Ordinary PSO with the Clerc-Kennedy constriction factor, and the shared optimiser frame.

All optimisers follow one ask/tell protocol so that :class:`~swarmcap.swarm.subswarms.SubSwarms`
can batch several swarms into one fitness call:

``begin(center, sigma, rng) -> x`` (positions to evaluate, ``(N, D)``), ``init(f)``,
then for each step j = 1..J of the frame loop (J = ``cfg.iterations_run``: K, or K + 1 with
``loop = "0..K"``): ``propose(j, rng) -> x``, ``update(j, f)``; ``best()`` gives ``(g, y)``
and ``adopt(pose, fitness)`` takes a best found elsewhere. :meth:`SwarmOptimiser.step` runs
that loop for one frame against a batched fitness ``(N, D) -> (N,)`` (minimised);
:meth:`SwarmOptimiser.steps` is the same loop as a generator that yields the positions to
evaluate and is sent their fitness, so that a caller can score several optimisers' positions
in one launch (``swarmcap.track.people_tracker``); ``drive(steps, fitness)`` runs one.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Generator

import numpy as np

from . import operators as ops
from .config import SwarmConfig

log = logging.getLogger(__name__)

Fitness = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class StepResult:
    """Outcome of one frame.

    best: ``(D,)`` best pose found; best_fitness: its fitness (lower is better);
    evaluations: number of fitness evaluations (rows) spent; history: ``(J + 1,)`` best
    fitness after the initial evaluation and after each of the J iterations (non-increasing);
    swarm_best_fitness: ``(S,)`` each sub-swarm's final best (SubSwarms only, else None).
    """

    best: np.ndarray
    best_fitness: float
    evaluations: int
    history: np.ndarray
    swarm_best_fitness: np.ndarray | None = None


def evaluate(fitness: Fitness, x: np.ndarray) -> np.ndarray:
    """Call the batched fitness on ``x (N, D)`` (passed read-only) and check its ``(N,)`` result.

    NaN values count as +inf (never selected as a best).
    """
    view = x.view()
    view.flags.writeable = False
    return checked(fitness(view), x)


def checked(f, x: np.ndarray) -> np.ndarray:
    """The fitness ``f`` of positions ``x (N, D)`` as ``(N,)`` float64, NaN as +inf."""
    f = np.asarray(f, dtype=np.float64)
    if f.shape != (x.shape[0],):
        raise ValueError(f"fitness must return shape ({x.shape[0]},) for a batch {x.shape}, got {f.shape}")
    if np.isnan(f).any():
        f = np.where(np.isnan(f), np.inf, f)
    return f


#: a frame loop as a generator: yields positions ``(N, D)`` to evaluate, is sent their
#: fitness ``(N,)`` (as ``checked`` gives it), returns the frame's ``StepResult``
Steps = Generator[np.ndarray, np.ndarray, StepResult]


def drive(steps: Steps, fitness: Fitness) -> StepResult:
    """Run the frame loop ``steps`` against the batched ``fitness``; its ``StepResult``."""
    try:
        x = next(steps)
        while True:
            x = steps.send(evaluate(fitness, x))
    except StopIteration as done:
        return done.value


class SwarmOptimiser:
    """Shared state and frame loop of the swarm optimisers (buffers allocated once).

    dim: D; lower, upper: ``(D,)`` joint limits; periodic: ``(D,)`` bool mask of
    dimensions that are never clipped (None = none).
    """

    name = "base"

    def __init__(
        self,
        cfg: SwarmConfig,
        dim: int,
        lower: np.ndarray,
        upper: np.ndarray,
        periodic: np.ndarray | None = None,
    ) -> None:
        self.cfg = cfg
        self.dim = int(dim)
        self.n = int(cfg.particles)
        self.lower = np.broadcast_to(np.asarray(lower, dtype=np.float64), (self.dim,)).copy()
        self.upper = np.broadcast_to(np.asarray(upper, dtype=np.float64), (self.dim,)).copy()
        if np.any(self.lower > self.upper):
            raise ValueError("lower must be <= upper in every dimension")
        if periodic is None:
            self.periodic = None
        else:
            self.periodic = np.broadcast_to(np.asarray(periodic, dtype=bool), (self.dim,)).copy()
            if not self.periodic.any():
                self.periodic = None
        shape = (self.n, self.dim)
        self.x = np.zeros(shape)
        self.f = np.full(self.n, np.inf)
        self.g = np.zeros(self.dim)
        self.y = np.inf
        self.sigma = np.zeros(self.dim)
        # scratch, reused every iteration (no per-iteration allocations of (N, D) arrays)
        self._bool_scratch = (np.empty(shape, bool), np.empty(shape, bool))
        self._better = np.empty(self.n, bool)

    # -- protocol -----------------------------------------------------------------
    def begin(self, center: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Re-diversify (lines 1-3): x ~ N(center, diag(sigma^2)), clipped. Returns x ``(N, D)``."""
        center = np.broadcast_to(np.asarray(center, dtype=np.float64), (self.dim,))
        self.sigma[:] = np.broadcast_to(np.abs(np.asarray(sigma, dtype=np.float64)), (self.dim,))
        ops.rediversify(center, self.sigma, rng, self.x)
        ops.apply_limits(self.x, None, self.lower, self.upper, self.periodic, scratch=self._bool_scratch)
        self.y = np.inf
        return self.x

    def init(self, f: np.ndarray) -> None:
        raise NotImplementedError

    def propose(self, k: int, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def update(self, k: int, f: np.ndarray) -> None:
        raise NotImplementedError

    def best(self) -> tuple[np.ndarray, float]:
        """Current best ``(g (D,), y)`` (g is the internal buffer; copy to keep it)."""
        return self.g, float(self.y)

    def adopt(self, pose: np.ndarray, fitness: float) -> bool:
        """Take a better best found elsewhere as g; returns True if adopted."""
        if fitness < self.y:
            self.g[:] = pose
            self.y = float(fitness)
            return True
        return False

    def _track_best(self, x: np.ndarray, f: np.ndarray) -> None:
        i = int(np.argmin(f))
        if f[i] < self.y:
            self.g[:] = x[i]
            self.y = float(f[i])

    # -- one frame ----------------------------------------------------------------
    def step(self, fitness: Fitness, center: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> StepResult:
        """Optimise one frame: re-diversify around ``center (D,)`` with std ``sigma (D,)``,
        then ``cfg.iterations_run`` iterations; ``cfg.evaluations`` evaluations in batches of N."""
        return drive(self.steps(center, sigma, rng), fitness)

    def steps(self, center: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> Steps:
        """``step``'s frame loop as a generator (see ``Steps``); yields the internal ``x``."""
        J = self.cfg.iterations_run
        history = np.empty(J + 1)
        x = self.begin(center, sigma, rng)
        self.init((yield x))
        evaluations = self.n
        history[0] = self.y
        for k in range(1, J + 1):
            x = self.propose(k, rng)
            self.update(k, (yield x))
            evaluations += self.n
            history[k] = self.y
        log.debug("%s frame: best %.6g after %d evaluations", self.name, self.y, evaluations)
        return StepResult(self.g.copy(), float(self.y), evaluations, history)


class PSO(SwarmOptimiser):
    """Global-best PSO, eq. (1) with the Clerc-Kennedy constriction chi(c1 + c2) as omega.

    Per frame: x ~ N(center, diag(sigma^2)), v initialised per ``velocity_init``, p = x,
    then K iterations of eq. (1), clamp to ``vmax_scale * sigma``, x += v, clip to limits
    (velocity zeroed/reflected on clipped coordinates), evaluate, update p, u, g, y.
    """

    name = "pso"

    def __init__(self, cfg, dim, lower, upper, periodic=None) -> None:
        super().__init__(cfg, dim, lower, upper, periodic)
        shape = (self.n, self.dim)
        self.v = np.zeros(shape)
        self.p = np.zeros(shape)
        self.u = np.full(self.n, np.inf)
        self.vmax: np.ndarray | None = None
        self._scratch = (np.empty(shape), np.empty(shape))
        self.chi = ops.constriction_factor(cfg.c1, cfg.c2) if cfg.algorithm == "pso" else None

    def begin(self, center, sigma, rng) -> np.ndarray:
        x = super().begin(center, sigma, rng)
        if self.cfg.velocity_init == "gaussian":
            rng.standard_normal(out=self.v)
            self.v *= self.cfg.velocity_scale * self.sigma
        else:
            self.v.fill(0.0)
        scale = self.cfg.vmax_scale
        self.vmax = scale * self.sigma if scale else None
        return x

    def init(self, f: np.ndarray) -> None:
        """Lines 4-6: p = x, u = f, g = argmin, y = its fitness."""
        self.p[:] = self.x
        self.u[:] = f
        self.f[:] = f
        self.y = np.inf
        self._track_best(self.p, self.u)

    def factor(self, k: int) -> float:
        """Multiplier of the eq. (1) bracket at iteration k (the constriction for PSO)."""
        return self.chi

    def attractor(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """Social attractor: g ``(D,)`` (global-best topology)."""
        return self.g

    def propose(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """Lines 15-16 (velocity and position), clamped and clipped."""
        attractor = self.attractor(k, rng)
        ops.velocity_update(self.v, self.x, self.p, attractor, self.factor(k), self.cfg.c1, self.cfg.c2, rng,
                            scratch=self._scratch)
        ops.clamp_velocity(self.v, self.vmax)
        self.x += self.v
        ops.apply_limits(self.x, self.v, self.lower, self.upper, self.periodic, self.cfg.boundary,
                         scratch=self._bool_scratch)
        return self.x

    def update(self, k: int, f: np.ndarray) -> None:
        """Lines 18-19: personal bests where f < u, global best where f < y."""
        self.f[:] = f
        better = np.less(f, self.u, out=self._better)
        np.copyto(self.p, self.x, where=better[:, None])
        np.copyto(self.u, f, where=better)
        self._after_improve(k, better)
        self._track_best(self.x, f)

    def _after_improve(self, k: int, better: np.ndarray) -> None:
        """Hook for the annealed variants (smoothed fitness bookkeeping)."""
