"""One swarm of the algorithm a ``SwarmConfig`` names (what ``make_optimiser`` and each
sub-swarm of ``SubSwarms`` build)."""
from __future__ import annotations

from .apf import APF
from .apso import APSO
from .config import SwarmConfig
from .pso import PSO, SwarmOptimiser
from .rapso import RAPSO

CLASSES = {"pso": PSO, "apso": APSO, "rapso": RAPSO, "apf": APF}


def single_optimiser(cfg: SwarmConfig, dim: int, lower, upper, periodic=None) -> SwarmOptimiser:
    """PSO, APSO, RAPSO or APF (``cfg.algorithm``) over ``dim`` dofs within ``[lower, upper]``."""
    return CLASSES[cfg.algorithm](cfg, dim, lower, upper, periodic)
