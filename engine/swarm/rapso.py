"""Annealed PSO with resampling (RAPSO), lines 1-19 of Kwolek et al.

Per iteration k = 1..K, or k = 0..K with ``loop = "0..K"`` (the initialisation, lines
1-6, uses alpha_0):
  8.  omega_k from eq. (2);
  9.  s = linear scaling of the smoothed personal-best fitness u~ to [0, 1]; every u~
      recomputed now as u^alpha_k ("every", default), or u~ as line 18 left it ("improved");
  10. weights w = exp(-beta s) ("exp", default) or w = 1 - s ("linear"); lower is better;
  11. normalise;
  12. draw the record G of personal bests p by the weights (systematic resampling by
      default, or multinomial);
  14. particle i's attractor g^i from G u {g}: "uniform" (default) -> uniform over the
      |G| + 1 entries, or "indexed" -> the i-th entry of a random permutation of
      G (N - 1 draws) + [g];
  15-16. eq. (1) with omega_k and g^i in place of g, clamp, move, clip;
  17-19. evaluate, update p, u, u~ = u^alpha_k where improved, and g, y.
"""
from __future__ import annotations

import numpy as np

from . import operators as ops
from .apso import APSO


class RAPSO(APSO):
    """RAPSO; see the module docstring. Extra buffer: ``attractors (N, D)``."""

    name = "rapso"

    def __init__(self, cfg, dim, lower, upper, periodic=None) -> None:
        super().__init__(cfg, dim, lower, upper, periodic)
        self.attractors = np.zeros((self.n, self.dim))
        if cfg.attractor == "indexed":
            self.record = max(self.n - 1, 1)
        else:
            self.record = max(int(round(cfg.record_size * self.n)), 1)
        self.last_weights = np.full(self.n, 1.0 / self.n)
        self.last_record = np.zeros(self.record, dtype=np.intp)

    def attractor(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """Lines 9-14: per-particle attractors ``(N, D)`` drawn from G u {g}."""
        cfg = self.cfg
        scaled = ops.linear_scale(self.smooth_bests(k))
        self.last_weights = ops.fitness_weights(scaled, cfg.weight, cfg.beta)
        G = ops.resample(self.last_weights, self.record, rng, cfg.resampler)
        self.last_record = G
        if cfg.attractor == "indexed":
            slots = rng.permutation(self.n)
        else:
            slots = rng.integers(0, self.record + 1, size=self.n)
        from_g = slots >= self.record
        np.take(self.p, G[np.where(from_g, 0, slots)], axis=0, out=self.attractors)
        np.copyto(self.attractors, self.g, where=from_g[:, None])
        return self.attractors
