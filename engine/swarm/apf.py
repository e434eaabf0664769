"""Annealed particle filter (Deutscher, Blake & Reid 2000) with the PSOs' evaluation budget.

One frame = L = J + 1 layers of N particles (J = ``cfg.iterations_run``, so ``cfg.evaluations``
evaluations, like the PSOs):
layer 0 draws x ~ N(center, diag(sigma^2)) and evaluates it; each later layer
  1. picks beta_l so that the weights w = exp(-beta_l f) have effective sample size
     ESS = apf_survival * N (bisection, :func:`operators.annealing_beta`);
  2. resamples N particles by w (``resampler``);
  3. diffuses them with N(0, diag(s_l^2)), s_l = apf_noise * weighted std of the layer
     (per dimension, floored at apf_min_noise * sigma): the covariance shrinks as the
     particle set concentrates, as in Deutscher & Reid's adaptive diffusion;
  4. clips to the limits (periodic dimensions are not clipped) and evaluates.
No crossover operator. The estimate is the best evaluated particle (so it has a known
fitness without an extra evaluation); ``mean()`` gives the last layer's weighted mean.
``adopt`` puts a received best in place of the layer's worst particle.
"""
from __future__ import annotations

import numpy as np

from . import operators as ops
from .pso import SwarmOptimiser


class APF(SwarmOptimiser):
    """Annealed particle filter; see the module docstring. Buffers: ``x (N, D)``, ``f, w (N,)``."""

    name = "apf"

    def __init__(self, cfg, dim, lower, upper, periodic=None) -> None:
        super().__init__(cfg, dim, lower, upper, periodic)
        self.w = np.full(self.n, 1.0 / self.n)
        self.noise = np.zeros((self.n, self.dim))
        self.betas = np.zeros(cfg.iterations_run + 1)

    def init(self, f: np.ndarray) -> None:
        self.f[:] = f
        self.y = np.inf
        self._track_best(self.x, self.f)

    def propose(self, k: int, rng: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        beta = ops.annealing_beta(self.f, cfg.apf_survival)
        self.betas[k] = beta
        self.w = ops.annealing_weights(self.f, beta)
        spread = np.maximum(cfg.apf_noise * ops.weighted_std(self.x, self.w), cfg.apf_min_noise * self.sigma)
        idx = ops.resample(self.w, self.n, rng, cfg.resampler)
        rng.standard_normal(out=self.noise)
        self.noise *= spread
        np.add(self.x[idx], self.noise, out=self.x)
        ops.apply_limits(self.x, None, self.lower, self.upper, self.periodic)
        return self.x

    def update(self, k: int, f: np.ndarray) -> None:
        self.f[:] = f
        self._track_best(self.x, self.f)

    def adopt(self, pose: np.ndarray, fitness: float) -> bool:
        if fitness < self.y:
            worst = int(np.argmax(self.f))
            self.x[worst] = pose
            self.f[worst] = fitness
        return super().adopt(pose, fitness)

    def mean(self) -> np.ndarray:
        """Weighted mean ``(D,)`` of the last layer (weights from its own annealing rate)."""
        w = ops.annealing_weights(self.f, ops.annealing_beta(self.f, self.cfg.apf_survival))
        return w @ self.x
