"""Annealed PSO (APSO): eq. (1) with the annealed inertia omega of eq. (2) instead of the constriction.

alpha_k = 0.1 + k / (K + 1), omega_k = -0.8 alpha_k + 1.4. The initial evaluation uses
alpha_0 (line 5); the iterations use omega_k for the velocity and alpha_k for the smoothed
personal-best fitness u~ = u^alpha_k of line 18, k = 1..K or, with ``loop = "0..K"``,
k = 0..K (:func:`operators.iteration_schedule`). With ``smoothing = "improved"`` u~ is set
only where the personal best improves, as written; with "every" :meth:`APSO.smooth_bests`
recomputes all of it with the current alpha_k (line 9). Since u -> u^alpha is monotone,
u~ does not change any APSO decision (p, g and y are chosen on u); it is kept because
RAPSO's weights are built from it.

This is the annealing of eq. (2) on the global-best PSO of eq. (1), and nothing more: the
paper specifies APSO only through eq. (2) and the smoothing, and its RAPSO without the
resampling (lines 9-14) is exactly this. The earlier PSO of its reference [11], which
smooths the fitness in an annealing scheme and keeps a quantised pool of best particles,
is not described in the paper and is not what "APSO" means here.
"""
from __future__ import annotations

import numpy as np

from . import operators as ops
from .pso import PSO


class APSO(PSO):
    """Annealed PSO; see the module docstring. Buffers: ``alpha, omega (J + 1,)`` by step of
    the frame loop (entry 0: the initialisation), ``u_smooth (N,)``."""

    name = "apso"

    def __init__(self, cfg, dim, lower, upper, periodic=None) -> None:
        super().__init__(cfg, dim, lower, upper, periodic)
        self.alpha, self.omega = ops.iteration_schedule(cfg.iterations, cfg.loop)
        self.u_smooth = np.full(self.n, np.inf)
        self._smoothed = np.empty(self.n)

    def init(self, f: np.ndarray) -> None:
        """Lines 4-6 with u~ = u^alpha_0."""
        super().init(f)
        ops.smooth(self.u, self.alpha[0], out=self.u_smooth)

    def factor(self, k: int) -> float:
        """Line 8: omega of step k (eq. 2)."""
        return float(self.omega[k])

    def smooth_bests(self, k: int) -> np.ndarray:
        """Line 9 of step k: with "every", recompute ``u_smooth`` as u^alpha_k (in place);
        with "improved", keep it as line 18 left it. Returns u~ ``(N,)``."""
        if self.cfg.smoothing == "every":
            ops.smooth(self.u, self.alpha[k], out=self.u_smooth)
        return self.u_smooth

    def _after_improve(self, k: int, better: np.ndarray) -> None:
        """Line 18: u~ = u^alpha_k for particles whose personal best improved."""
        np.copyto(self.u_smooth, ops.smooth(self.u, self.alpha[k], out=self._smoothed), where=better)
