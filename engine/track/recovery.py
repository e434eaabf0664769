"""Noticing that the fit has degraded, so that the tracker can look for the person again.

``FitMonitor`` keeps the fitness of recent good frames. A frame is *degraded* when its
fitness exceeds the recent median by more than ``jump`` (absolute) and by more than
``mads`` robust standard deviations (1.4826 MAD), or when the model covers less than
``min_coverage`` of the silhouette in at least half the views (the silhouettes disagree
with the estimate). After ``patience`` degraded frames in a row the tracker searches the
current frame for the person (``swarmcap.start.auto_init``, with the last estimate as one
more candidate) and takes what it finds when that fits better: a re-initialisation.

Losses that no verdict on the fitness alone can see: a pair of limbs swapped, left for
right. Silhouettes from four sides hardly tell the left leg (or arm) from the right, so when
the legs cross in a walk the swarm can follow them onto the wrong sides, and the fit then
costs only 0.01-0.03 more than the true pose's, less than the true pose's own fitness varies
over a gait cycle (0.15-0.18 on the lab walks): the monitor's jump test never fires, the
lost frames enter its history and raise the median it tests against, and the per-frame
swarm N(g, Sigma_0) cannot get back, since that takes two limbs moving far at once. So
every frame, for each pair in ``swaps``, a small swarm of ``swap_swarm`` particles is
re-diversified around the centre with that pair swapped
(``swap_permutation``) and run in the main swarm's launches without sharing its bests
(``swarmcap.swarm.MirroredSwarms``): each basin is refined by its own particles, at no
extra launches, and the estimate is the best over the swarms. A frame where a swapped
swarm won is reported ``"swapped"``, and its estimate, found by the small swarm, is refined
by a swarm of ``swap_particles`` x ``swap_iterations`` (those frames only).

Where the swarm is not one swarm in this process (sub-swarms, or sub-swarms on worker
daemons), each swapped estimate is refined instead by a small swarm of its own
(``swap_particles`` x ``swap_iterations``); when it fits better than the estimate, the
estimate is refined by the same swarm too, and the swapped pose replaces it only if it
still fits better (the two basins compared at equal effort).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..world.pose import LAYOUT

#: Left-right pairs whose swap the tracker checks: name -> prefixes of their dofs.
LIMB_PAIRS = {"legs": ("hip_", "knee_"), "arms": ("shoulder_", "elbow_")}


def swap_permutation(pair: str) -> np.ndarray:
    """Index permutation ``(D,)`` that swaps the left and right dofs of ``pair`` ("legs", "arms")
    in a pose (the layout's side signs make swapping the values enough)."""
    try:
        prefixes = LIMB_PAIRS[pair]
    except KeyError:
        raise ValueError(f"unknown limb pair {pair!r}; choose from {', '.join(LIMB_PAIRS)}") from None
    names = list(LAYOUT.names)
    perm = np.arange(len(names))
    for i, n in enumerate(names):
        if not n.startswith(prefixes):
            continue
        stem, side, rest = n.partition("_l") if "_l" in n else n.partition("_r")
        other = stem + ("_r" if side == "_l" else "_l") + rest
        perm[i] = names.index(other)
    return perm


def swapped(pose: np.ndarray, pair: str) -> np.ndarray:
    """``pose`` ``(D,)`` with the left and right limbs of ``pair`` swapped."""
    return LAYOUT.clip(np.asarray(pose, dtype=np.float64)[swap_permutation(pair)])


@dataclass(frozen=True)
class RecoveryConfig:
    """The ``[recovery]`` table: enabled, window (frames of history), warmup (frames
    before any check), jump, mads, min_coverage, patience, cooldown (frames after a search
    before the next); swaps (limb pairs of ``LIMB_PAIRS`` checked swapped every frame, empty:
    none); swap_swarm (particles of the small swarm around the centre with each pair
    swapped, beside the main swarm; 0: the sub-swarms' refining check instead); swap_particles x
    swap_iterations (the swarm that refines a swapped swarm's estimate, and with sub-swarms
    each swapped estimate after the frame's search)."""

    enabled: bool = True
    window: int = 30
    warmup: int = 10
    jump: float = 0.04
    mads: float = 5.0
    min_coverage: float = 0.25
    patience: int = 2
    cooldown: int = 10
    swaps: tuple[str, ...] = ("legs", "arms")
    swap_swarm: int = 30
    swap_particles: int = 100
    swap_iterations: int = 10

    def __post_init__(self) -> None:
        unknown = [p for p in self.swaps if p not in LIMB_PAIRS]
        if unknown:
            raise ValueError(f"recovery: unknown swaps {unknown}; choose from {', '.join(LIMB_PAIRS)}")
        if self.swap_particles < 2 or self.swap_iterations < 0:
            raise ValueError("recovery: need swap_particles >= 2 and swap_iterations >= 0")
        if self.swap_swarm == 1 or self.swap_swarm < 0:
            raise ValueError(f"recovery: swap_swarm {self.swap_swarm} must be 0 (off) or at least 2 particles")
        if self.window < 3 or self.warmup < 1 or self.patience < 1 or self.cooldown < 0:
            raise ValueError("recovery: need window >= 3, warmup >= 1, patience >= 1, cooldown >= 0")
        if not (self.jump >= 0 and self.mads >= 0 and 0 <= self.min_coverage < 1):
            raise ValueError("recovery: jump, mads >= 0 and min_coverage in [0, 1)")


class FitMonitor:
    """Per-frame verdicts on the fit (see the module docstring)."""

    def __init__(self, config: RecoveryConfig):
        self.config = config
        self.history: deque[float] = deque(maxlen=config.window)
        self.degraded_run = 0
        self.quiet = 0
        self.frames = 0

    def reset(self) -> None:
        self.history.clear()
        self.degraded_run = 0
        self.quiet = 0
        self.frames = 0

    def state(self) -> dict:
        """The counts and fitness history, as JSON values (``restore`` takes them back)."""
        return {"history": [float(f) for f in self.history], "degraded_run": self.degraded_run, "quiet": self.quiet,
                "frames": self.frames}

    def restore(self, state: dict) -> None:
        self.reset()
        self.history.extend(float(f) for f in state["history"])
        self.degraded_run, self.quiet, self.frames = int(state["degraded_run"]), int(state["quiet"]), int(state["frames"])

    def degraded(self, fitness: float, coverage: np.ndarray | None = None) -> bool:
        """Record one frame; True when it is degraded (before ``patience`` is applied)."""
        cfg = self.config
        self.frames += 1
        bad = False
        if len(self.history) >= min(cfg.warmup, cfg.window):
            h = np.asarray(self.history)
            med = float(np.median(h))
            spread = 1.4826 * float(np.median(np.abs(h - med)))
            bad = fitness > med + cfg.jump and fitness > med + cfg.mads * spread
        if coverage is not None and self.frames > cfg.warmup:
            cov = np.asarray(coverage, float)
            bad = bad or np.mean(cov < cfg.min_coverage) >= 0.5
        if not bad:
            self.history.append(float(fitness))
        return bad

    def should_search(self, fitness: float, coverage: np.ndarray | None = None) -> bool:
        """Record a frame; True when the tracker should search for the person now."""
        if self.quiet > 0:
            self.quiet -= 1
            self.degraded(fitness, coverage)
            self.degraded_run = 0
            return False
        if self.degraded(fitness, coverage):
            self.degraded_run += 1
        else:
            self.degraded_run = 0
        if self.config.enabled and self.degraded_run >= self.config.patience:
            self.degraded_run = 0
            self.quiet = self.config.cooldown
            return True
        return False
