"""Points seen in several calibrated views -> 3D, by weighted linear triangulation.

Each view's pixels are undistorted to normalised image coordinates with
``cv2.undistortPoints``; each observation of a point gives two rows of the direct linear
transform (Hartley & Zisserman, 12.2) weighted by its confidence, and the point is the
smallest right singular vector. A point is solved from the largest subset of its views that
reprojects within ``max_error_px`` in every one of them (at least ``min_views``): one
wrong landmark in one view does not drag the point.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .cameras import CameraGroup


@dataclass(frozen=True)
class Triangulated:
    """``points`` ``(J, 3)`` mm (NaN where fewer than ``min_views`` views saw the point),
    ``error`` ``(J,)`` mean reprojection error over the views used (pixels of the cameras
    given), ``used`` ``(V, J)`` bool: the views each point was solved from."""

    points: np.ndarray
    error: np.ndarray
    used: np.ndarray


def _normalised(cameras: CameraGroup, pixels: np.ndarray) -> np.ndarray:
    out = np.empty_like(pixels)
    for v, cam in enumerate(cameras):
        pts = pixels[v].reshape(-1, 1, 2)
        out[v] = cv2.undistortPoints(pts, cam.matrix, cam.dist).reshape(-1, 2)
    return out


def _solve(P: np.ndarray, uv: np.ndarray, w: np.ndarray) -> np.ndarray:
    """One point from views' projection matrices ``(K, 3, 4)``, normalised ``(K, 2)``, weights ``(K,)``."""
    rows = np.concatenate([uv[:, :1] * P[:, 2] - P[:, 0], uv[:, 1:] * P[:, 2] - P[:, 1]]) * np.tile(w, 2)[:, None]
    _, _, vt = np.linalg.svd(rows)
    X = vt[-1]
    return X[:3] / X[3] if abs(X[3]) > 1e-12 else np.full(3, np.nan)


def triangulate(cameras: CameraGroup, pixels: np.ndarray, weights: np.ndarray, min_views: int = 2,
                max_error_px: float = 15.0) -> Triangulated:
    """Triangulate ``J`` points from pixels ``(V, J, 2)`` in the cameras' images and
    weights ``(V, J)`` (0: not seen; NaN pixels count as not seen)."""
    pix = np.asarray(pixels, dtype=np.float64)
    wts = np.asarray(weights, dtype=np.float64)
    V = len(cameras)
    if pix.ndim != 3 or pix.shape[0] != V or pix.shape[2] != 2:
        raise ValueError(f"pixels must have shape (V={V}, J, 2), got {pix.shape}")
    if wts.shape != pix.shape[:2]:
        raise ValueError(f"weights must have shape {pix.shape[:2]}, got {wts.shape}")
    if min_views < 2:
        raise ValueError(f"min_views must be >= 2, got {min_views}")
    J = pix.shape[1]
    seen = (wts > 0) & np.all(np.isfinite(pix), axis=2)
    safe = np.where(seen[..., None], pix, 0.0)
    norm = _normalised(cameras, safe)
    P = np.stack([np.hstack([c.rotation, c.tvec[:, None]]) for c in cameras])       # (V, 3, 4)
    points = np.full((J, 3), np.nan)
    error = np.full(J, np.nan)
    used = np.zeros((V, J), bool)
    for j in range(J):
        views = tuple(int(v) for v in np.flatnonzero(seen[:, j]))
        best = _consistent_subset(cameras, P, norm[:, j], pix[:, j], wts[:, j], views, min_views, max_error_px)
        if best is not None:
            subset, X, err = best
            points[j], error[j] = X, err
            used[list(subset), j] = True
    return Triangulated(points=points, error=error, used=used)


def _consistent_subset(cameras, P, norm, pix, w, views, min_views, max_error_px):
    """The largest subset of ``views`` whose solution reprojects within ``max_error_px``
    in each of them (the smallest mean error among equally large ones): ``(subset, X,
    mean error)``, or None. Least squares spreads one wrong view's error over all the
    others, so subsets are tried rather than dropping the worst view in turn."""
    from itertools import combinations

    for size in range(len(views), min_views - 1, -1):
        found = None
        for subset in combinations(views, size):
            idx = list(subset)
            X = _solve(P[idx], norm[idx], w[idx])
            if not np.all(np.isfinite(X)) or any(cameras[v].to_camera(X)[2] <= 0 for v in subset):
                continue
            err = np.array([np.linalg.norm(cameras[v].project(X[None])[0] - pix[v]) for v in subset])
            if err.max() <= max_error_px and (found is None or err.mean() < found[2]):
                found = (subset, X, float(err.mean()))
        if found is not None:
            return found
    return None
