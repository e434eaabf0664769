"""Configuration of the swarm optimisers (one frozen dataclass for all of them).

Every choice the paper leaves open is a field here, with the default used by
swarmcap. See the table in :mod:`swarmcap.swarm` for the reasoning.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

ALGORITHMS = ("pso", "apso", "rapso", "apf")
VELOCITY_INITS = ("zero", "gaussian")
BOUNDARIES = ("zero", "reflect")
WEIGHT_FUNCTIONS = ("exp", "linear")
RESAMPLERS = ("systematic", "multinomial")
ATTRACTORS = ("indexed", "uniform")
SMOOTHINGS = ("improved", "every")
LOOPS = ("1..K", "0..K")


@dataclass(frozen=True)
class SwarmConfig:
    """Parameters of one frame's optimisation.

    algorithm: "pso" | "apso" | "rapso" | "apf".
    particles: N, particles per frame (all sub-swarms together).
    iterations: K of the paper's schedule alpha_k = 0.1 + k / (K + 1). It is the number
        of iterations run only with ``loop = "1..K"`` (the default); with "0..K" K + 1 run.
        :attr:`iterations_run` is the number run.
    loop: "1..K": K iterations after the initial evaluation, iteration k using
        alpha_k, omega_k (the initialisation has alpha_0): ``particles * (K + 1)``
        evaluations per frame. "0..K": the paper's line 7 read literally, K + 1
        iterations k = 0..K (the first one with alpha_0 like the initialisation):
        ``particles * (K + 2)`` evaluations. Applies to every algorithm (APF: one
        layer per iteration). See :attr:`iterations_run` and :attr:`evaluations`.
    smoothing: how RAPSO's smoothed personal-best fitness u~ is kept.
        "improved": as written at line 18, u~ = u^alpha_k is set only where the
        personal best improves, so u~ mixes the exponents of the iterations in which
        each particle last improved and the weights need not be monotone in u.
        "every": at line 9 of iteration k every u~ is recomputed as u^alpha_k
        before the linear scaling, so the weights are non-increasing in u.
        APSO and PSO do not depend on it (u -> u^alpha is monotone).
    c1, c2: cognitive / social acceleration of eq. (1). For "pso" the
        Clerc-Kennedy constriction chi(c1 + c2) multiplies the bracket; for
        "apso"/"rapso" the annealed omega of eq. (2) does.
    seed: seed the tracker uses to build its ``numpy.random.Generator``; the
        optimisers themselves only draw from the generator passed to ``step``.
    velocity_init: "zero" (v = 0 each frame) or "gaussian"
        (v ~ N(0, diag((velocity_scale * sigma)^2))).
    velocity_scale: see ``velocity_init`` (dimensionless, times sigma).
    vmax_scale: velocity clamp per dimension, ``vmax = vmax_scale * sigma``
        (sigma of the frame's re-diversification); ``None`` or 0 disables it.
    boundary: velocity of a coordinate clipped at a joint limit: "zero" or
        "reflect" (sign flipped).
    weight: RAPSO weight of the linearly scaled smoothed fitness s in [0, 1]:
        "exp": w = exp(-beta * s); "linear": w = 1 - s (+1e-12).
    beta: sharpness of the "exp" weight (dimensionless).
    resampler: "systematic" or "multinomial" draw of the record G.
    record_size: |G| as a fraction of the swarm size (rounded, at least 1).
    attractor: how particle i picks g^i from G u {g}: "indexed" -> the i-th
        entry of the shuffled list G + [g] (g occupies one slot, so exactly one
        particle per iteration follows g when |G| = N - 1, see ``record_size``),
        "uniform" -> uniformly at random from G u {g}.
    apf_survival: APF target survival rate (effective sample size / N) that
        sets beta of each layer.
    apf_noise: APF diffusion: std of the layer's Gaussian noise = apf_noise *
        weighted std of the particle set (per dimension), so it shrinks as the
        set concentrates.
    apf_min_noise: floor of the APF diffusion std, as a fraction of sigma.
    swarms: number of sub-swarms (> 1 gives :class:`SubSwarms`).
    exchange_every: sub-swarms publish their best every m iterations (and
        always after the last one).
    """

    algorithm: str = "rapso"
    particles: int = 300
    iterations: int = 20
    c1: float = 2.05
    c2: float = 2.05
    seed: int = 0
    velocity_init: str = "zero"
    velocity_scale: float = 0.1
    vmax_scale: float | None = 0.5
    boundary: str = "zero"
    weight: str = "exp"
    beta: float = 20.0
    resampler: str = "systematic"
    record_size: float = 1.0
    attractor: str = "uniform"
    smoothing: str = "every"
    loop: str = "1..K"
    apf_survival: float = 0.5
    apf_noise: float = 0.5
    apf_min_noise: float = 1e-3
    swarms: int = 1
    exchange_every: int = 1

    def __post_init__(self) -> None:
        def choose(name: str, options: tuple[str, ...]) -> None:
            if getattr(self, name) not in options:
                raise ValueError(f"SwarmConfig.{name} must be one of {options}, got {getattr(self, name)!r}")

        choose("algorithm", ALGORITHMS)
        choose("velocity_init", VELOCITY_INITS)
        choose("boundary", BOUNDARIES)
        choose("weight", WEIGHT_FUNCTIONS)
        choose("resampler", RESAMPLERS)
        choose("attractor", ATTRACTORS)
        choose("smoothing", SMOOTHINGS)
        choose("loop", LOOPS)
        if self.particles < 1 or self.iterations < 0:
            raise ValueError(f"need particles >= 1 and iterations >= 0, got {self.particles}, {self.iterations}")
        if self.swarms < 1 or self.swarms > self.particles:
            raise ValueError(f"need 1 <= swarms <= particles, got swarms={self.swarms}, particles={self.particles}")
        if self.exchange_every < 1:
            raise ValueError(f"exchange_every must be >= 1, got {self.exchange_every}")
        if self.c1 < 0 or self.c2 < 0:
            raise ValueError(f"c1, c2 must be >= 0, got {self.c1}, {self.c2}")
        if self.algorithm == "pso" and self.c1 + self.c2 <= 4.0:
            raise ValueError(f"Clerc-Kennedy constriction needs c1 + c2 > 4, got {self.c1 + self.c2}")
        if not 0.0 < self.apf_survival < 1.0:
            raise ValueError(f"apf_survival must lie in (0, 1), got {self.apf_survival}")
        if not 0.0 < self.record_size <= 1.0:
            raise ValueError(f"record_size must lie in (0, 1], got {self.record_size}")
        if self.beta < 0 or self.apf_noise < 0 or self.apf_min_noise < 0 or self.velocity_scale < 0:
            raise ValueError("beta, apf_noise, apf_min_noise and velocity_scale must be >= 0")

    @property
    def iterations_run(self) -> int:
        """Iterations run per frame after the initial evaluation: K = ``iterations`` with
        ``loop = "1..K"``, K + 1 with "0..K" (``iterations`` is K of the annealing schedule)."""
        return self.iterations + (1 if self.loop == "0..K" else 0)

    @property
    def evaluations(self) -> int:
        """Fitness evaluations per frame: particles * (iterations_run + 1)."""
        return self.particles * (self.iterations_run + 1)

    def with_(self, **changes) -> "SwarmConfig":
        """A copy with some fields changed."""
        return replace(self, **changes)
