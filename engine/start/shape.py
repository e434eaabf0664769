"""The subject's widths from the recording, for a body that only knew its height.

A body scaled from the visual hull's height has the default proportions. Shoulder and hip
widths vary most between people and decide how the round torso and pelvis turn (a model
with too broad shoulders fits a silhouette best turned away from the truth, by 20-40 degrees
on the Pose2Sim trial). ``fit_widths`` estimates them from several frames with poses (from a
tracking pass) by coordinate search: for each width in turn, each factor of ``grid`` is
scored by re-optimising every frame's pose with that body (the widths and the pose are
coupled: with the poses held, any change of width fits worse) and taking the frames' mean
best fitness; the best factor stays, with its poses. Lengths are left alone: silhouettes
lengthen the limbs to cover hands and feet, which the cones lack, and the height comes from
the hull.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..world.body import Body

log = logging.getLogger(__name__)

WIDTHS = ("shoulder_half_width", "hip_half_width")
GRID = (0.8, 0.86, 0.92, 1.0, 1.08)


@dataclass(frozen=True)
class WidthFit:
    """The fitted body, the factors over the start body, and the mean fitness before/after."""

    body: Body
    factors: dict
    fitness_before: float
    fitness_after: float


def fit_widths(fitness, optimiser_factory, observations, poses, body: Body, sigma: np.ndarray,
               rng: np.random.Generator, rounds: int = 1, grid=GRID) -> WidthFit:
    """Widths of ``body`` fitted to ``observations`` (a list) whose poses ``(D,)`` are ``poses``.

    fitness: a ``Fitness`` of the observations' cameras (its body is left set to the fitted
    one); optimiser_factory(): a fresh optimiser (the pose refinements); sigma: their Sigma_0.
    """
    poses = [np.asarray(p, float).copy() for p in poses]
    factors = {k: 1.0 for k in WIDTHS}

    def body_of(f: dict) -> Body:
        return body.with_lengths(**{k: body.lengths[k] * f[k] for k in WIDTHS}).rounded()

    def score(f: dict) -> tuple[float, list[np.ndarray]]:
        fitness.set_body(body_of(f))
        refined, values = [], []
        for obs, pose in zip(observations, poses):
            result = optimiser_factory().step(lambda q: fitness.evaluate(obs, q), pose, sigma, rng)
            start = float(fitness.evaluate(obs, pose[None])[0])
            best = (np.asarray(result.best, float), float(result.best_fitness)) if result.best_fitness < start \
                else (pose, start)
            refined.append(best[0].copy())
            values.append(best[1])
        return float(np.mean(values)), refined

    fitness.set_body(body_of(factors))
    before = float(np.mean([fitness.evaluate(o, p[None])[0] for o, p in zip(observations, poses)]))
    best_value = before
    for _ in range(rounds):
        for name in WIDTHS:
            results = {}
            for g in grid:
                results[g] = score({**factors, name: g})
            g = min(results, key=lambda k: results[k][0])
            if results[g][0] < best_value:
                factors[name] = g
                best_value, poses = results[g][0], results[g][1]
    fitted = body_of(factors)
    fitness.set_body(fitted)
    log.info("widths from the recording: %s (mean fitness %.4f -> %.4f over %d frames)",
             ", ".join(f"{k} {fitted.lengths[k]:.0f} mm" for k in WIDTHS), before, best_value, len(observations))
    return WidthFit(body=fitted, factors=factors, fitness_before=before, fitness_after=best_value)
