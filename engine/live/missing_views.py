"""An observation with some views left out, for tracking while a camera is missing.

The fitness averages its per-view terms over the views (``swarmcap.fitness``: f1 the mean
of (o_v + c_v) / 2, f2 the mean of e_v). A view with an empty silhouette has o_v = c_v = 0
for every pose, and one whose edge distances are all beyond ``d_max`` has e_v = 0, so in
such a view every pose scores the same: f1 and f2 become the other views' means times
(V - m) / V. f(x) is then a monotone function of the fitness over the views present,
and the swarm finds what it would find with those views alone, without rebuilding the
kernels for another camera set. Its landmarks get no weight (f3 leaves the view out).

The f(x) reported for such a frame is put back on the scale of a frame with every view
(``over_present_views``): ``1 - (1 - f) (V / (V - m))^(w1 + w2)``, the fitness over the
views present, so that a camera dropping out does not read as a poor fit.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

#: edge distance (px) given to a left-out view: beyond any ``d_max``
FAR_PX = 1.0e4


def without_views(obs, missing: Sequence[int]):
    """``obs`` (an ``Observation``) with the views ``missing`` left out (see the module
    docstring); a new object, ``obs`` unchanged."""
    missing = sorted(set(int(k) for k in missing))
    if not missing:
        return obs
    V = obs.silhouette.shape[0]
    if missing[0] < 0 or missing[-1] >= V:
        raise ValueError(f"views {missing} out of range 0..{V - 1}")
    sil = obs.silhouette.copy()
    bits = obs.silhouette_bits.copy()
    area = np.array(obs.silhouette_area, copy=True)
    edge = obs.edge_distance.copy()
    sil[missing] = 0
    bits[missing] = 0
    area[missing] = 0
    edge[missing] = FAR_PX
    kp, w = obs.keypoints, obs.keypoint_weight
    if w is not None:
        w = w.copy()
        w[missing] = 0.0
    return replace(obs, silhouette=sil, silhouette_bits=bits, silhouette_area=area, edge_distance=edge,
                   keypoints=kp, keypoint_weight=w)


def over_present_views(est, missing: Sequence[int], views: int, w1: float, w2: float):
    """``est`` (a ``FrameEstimate`` scored on ``without_views(obs, missing)``) with its
    fitness over the ``views - len(missing)`` views present (see the module docstring),
    and its per-view overlap, coverage and landmark agreement NaN in the missing views
    (not measured there); ``est`` itself unchanged."""
    missing = sorted(set(int(k) for k in missing))
    if not missing:
        return est
    present = views - len(missing)
    if present < 1:
        raise ValueError(f"no view present: {missing} missing of {views}")
    keep = 1.0 - float(est.fitness)
    fitness = float(np.clip(1.0 - keep * (views / present) ** (w1 + w2), 0.0, 1.0))
    per_view = {}
    for name in ("overlap", "coverage", "agreement"):
        a = getattr(est, name)
        if a is not None:
            a = np.array(a, dtype=float, copy=True)
            a[missing] = np.nan
        per_view[name] = a
    return replace(est, fitness=fitness, **per_view)
