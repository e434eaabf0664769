"""Swarm optimisers for one frame of pose tracking: PSO, APSO, RAPSO, APF and sub-swarms.

What each one is:

- PSO: global-best PSO, eq. (1) of the paper with Clerc and Kennedy's constriction chi.
- APSO: eq. (1) with the annealed omega_k of eq. (2) in place of chi, and the smoothed
  fitness u^alpha_k kept as in lines 5 and 18; i.e. RAPSO without lines 9-14 (every
  particle follows g). This is all the paper specifies of annealing. Its introduction
  credits the idea to the PSO with a pool of best particles of its reference [11]
  (objective smoothed in an annealing scheme, then quantised into a pool of candidate
  bests), but gives neither the pool's size nor the quantisation nor how particles use
  it, so that algorithm is not reconstructed here; the paper's own pool is RAPSO's
  record G. Because u^alpha is monotone, the smoothing alone cannot change APSO's
  choices, and on the lab takes APSO does not beat PSO (docs/benchmarks.md, Accuracy): a
  measured finding about this annealing of omega, not a claim about [11].
- RAPSO: lines 1-19 of the pseudo-code (:mod:`.rapso`).
- APF: Deutscher and Reid's annealed particle filter, as a baseline at equal evaluations.
- MirroredSwarms: one of them around the centre and small ones around permuted centres,
  sharing its launches (:mod:`.basins`).

``make_optimiser(cfg, dim, lower, upper, periodic)`` returns an object with
``step(fitness, center, sigma, rng) -> StepResult``; ``fitness`` maps ``(N, D)`` float64
poses to ``(N,)`` values to MINIMISE and is always called with whole batches.

Choices where the paper is silent (all are :class:`SwarmConfig` fields):

===================  ===========================================================  ==============
what                 choice                                                        field/default
===================  ===========================================================  ==============
PSO multiplier       Clerc-Kennedy chi(c1+c2); c1 = c2 = 2.05 -> chi = 0.72984     c1, c2 = 2.05
APSO/RAPSO c1, c2    same c1, c2 as PSO; omega of eq. (2) replaces chi             c1, c2
iterations           K iterations after the initial evaluation; alpha_0 = 0.1     iterations = 20,
                     smooths the init (line 5), iteration k = 1..K uses alpha_k,   loop = "1..K"
                     omega_k (eq. 2) -> N (K + 1) evaluations per frame; "0..K":
                     the paper's line 7 literally, K + 1 iterations, N (K + 2)
Sigma_0              diag(sigma^2), sigma passed to ``step`` each frame            (argument)
velocity init        zero each frame (or N(0, (velocity_scale sigma)^2))           velocity_init = "zero"
velocity clamp       |v_d| <= vmax_scale * sigma_d (None: off); needed because     vmax_scale = 0.5
                     omega > 1 in the first iterations of APSO/RAPSO
joint limits         clip x to [lower, upper]; zero the clipped velocity           boundary = "zero"
                     ("reflect": flip its sign)
periodic dims (yaw)  never clipped, never wrapped (continuous angle)               periodic mask
smoothing            u~ = sign(u)|u|^alpha; at line 9 every u~ = u^alpha_k         smoothing = "every"
                     ("improved": only where p improves, line 18, as written)
RAPSO weights        s = linear scale of u~ to [0,1]; w = exp(-beta s)             weight = "exp", beta = 20
                     ("linear": w = 1 - s)
RAPSO resampling     systematic (low variance) or multinomial, of personal bests   resampler = "systematic"
RAPSO record G       round(record_size N) draws                                    record_size = 1.0
RAPSO attractor      uniform over G u {g} ("indexed": i-th of shuffled G + [g])    attractor = "uniform"
APF                  K + 1 layers of N; beta_l for ESS/N = survival; diffusion     apf_survival = 0.5,
                     apf_noise * weighted std (floor apf_min_noise sigma)          apf_noise = 0.5
APF estimate         best evaluated particle                                       -
failed evaluations   NaN fitness counts as +inf                                    -
sub-swarms           even split of N, one fitness call per iteration, publish      swarms = 1,
                     every m iterations + last, adopt best received if better      exchange_every = 1
randomness           only the Generator passed to ``step``                         seed (for the caller)
mirrored basins      :class:`MirroredSwarms`: small swarms around permuted centres    (the tracker's
                     (limbs swapped), in the main swarm's launches, no exchange    [recovery])
===================  ===========================================================  ==============

vmax_scale = 0.5 and beta = 20 were chosen on a drifting 12-D multimodal fitness in [0, 1]
with evaluation noise (tests/test_optimisers.py::noisy_tracking_error, 100 particles x 10
iterations, 30 frames), with smoothing = "improved": mean RMS error over seeds 10-29 was
PSO 0.096, APSO 0.097, RAPSO 0.086 (RAPSO better than PSO on 95 % of seeds); with
"every", RAPSO 0.088 (better than PSO on 90 %). Without noise PSO was best (0.029 vs
APSO 0.034, RAPSO 0.036); APSO did not robustly beat PSO in any setting tried.
smoothing = "every" and loop = "1..K" were chosen on the four lab walks (CMU 02_01 and
OpenSim, RAPSO 300x20, 10 seeds); the figures are in docs/benchmarks.md, "Two readings of
the pseudo-code" (generated from bench/results/rapso_*.json).
"""
from __future__ import annotations

import numpy as np

from .apf import APF
from .apso import APSO
from .basins import MirroredSwarms
from .config import SwarmConfig
from .exchange import Exchange, LocalExchange, NullExchange
from .pso import PSO, StepResult, SwarmOptimiser
from .rapso import RAPSO
from .single import single_optimiser
from .subswarms import SubSwarms



def make_optimiser(
    cfg: SwarmConfig,
    dim: int,
    lower: np.ndarray,
    upper: np.ndarray,
    periodic: np.ndarray | None = None,
    exchange: Exchange | None = None,
) -> SwarmOptimiser | SubSwarms:
    """The optimiser ``cfg`` describes: PSO/APSO/RAPSO/APF, or :class:`SubSwarms` if ``cfg.swarms > 1``
    (sharing through ``exchange``, default a new :class:`LocalExchange`)."""
    if cfg.swarms > 1:
        return SubSwarms(cfg, cfg.swarms, exchange, dim=dim, lower=lower, upper=upper, periodic=periodic)
    return single_optimiser(cfg, dim, lower, upper, periodic)


__all__ = [
    "APF", "APSO", "PSO", "RAPSO", "Exchange", "LocalExchange", "MirroredSwarms", "NullExchange", "StepResult",
    "SubSwarms", "SwarmConfig", "SwarmOptimiser", "make_optimiser",
]
