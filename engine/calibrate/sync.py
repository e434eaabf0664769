"""Time offsets between cameras from the person's motion.

Convention: camera ``c``'s frame ``i`` shows the common time ``i + offset[c]`` (frames of
the recording's rate); the first camera's offset is 0. So a camera that started recording
3 frames late has offset +3.

Two cameras see one person: at the right offset every landmark pair obeys one epipolar
geometry; at a wrong one the person has moved between the two images and the landmarks
fit no geometry as well. For each camera against the first:

1. **Whole frames**: for every offset in ``[-max_offset, max_offset]`` an essential matrix
   (LMedS) is fitted to the landmark pairs and scored by their mean capped Sampson distance
   (px); under the geometry of the best, every offset is scored again (three rounds: a
   geometry fitted at a wrong offset absorbs part of the motion).
2. **Sub-frame**: near the true offset the mean squared Sampson distance grows as the
   square of the offset's error, so a parabola through it gives the fraction: at quarter
   frames within one frame of the best, the other camera's landmarks resampled (linear
   interpolation), each offset scored under its own geometry (LMedS, then the pose refined
   on the Sampson distances): a geometry fitted at one offset draws the minimum toward it.
3. **Confidence**: how much higher the cost is one frame away than at the minimum, over the
   spread of the costs: near 0 a flat curve (the person barely moves, or one view is
   unreliable), near 1 a sharp one.

``find_offsets(track, cameras, max_offset)`` returns a ``SyncResult``; an offset at the edge
of the searched range is an error (the true one may lie beyond it).
"""
from __future__ import annotations

import json
from itertools import combinations
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..world.atomic import write_text_atomic
from ..world.cameras import CameraGroup
from .landmarks import PersonTrack

#: Frames each side of the best whole offset that the sub-frame parabola spans.
SUBFRAME_REACH = 1


class SyncError(ValueError):
    """The offsets cannot be found; the message says why."""


@dataclass
class SyncResult:
    """``offsets``: camera name -> offset (frames; the first camera 0); ``confidence``: camera
    name -> in [0, 1] (the mean over its pairs); ``cost``: camera pair -> {offset: mean capped
    Sampson distance px} of the integer search; ``pairs``: landmark pairs used at the best
    offset; ``pair_offsets``: each pair's own offset (the second camera's against the first);
    ``loop_residual``: how far the joint offsets are from each pair's (frames); ``warnings``."""

    offsets: dict[str, float]
    confidence: dict[str, float]
    cost: dict[str, dict[int, float]]
    pairs: dict[str, int]
    warnings: list[str] = field(default_factory=list)
    pair_offsets: dict[str, float] = field(default_factory=dict)
    loop_residual: dict[str, float] = field(default_factory=dict)

    def write(self, path) -> None:
        """``{"<camera>": offset}`` as JSON (atomic)."""
        write_text_atomic(path, json.dumps({k: round(v, 3) for k, v in self.offsets.items()}, indent=2) + "\n")


def _normalised_series(track: PersonTrack, cameras: CameraGroup, min_vis: float) -> np.ndarray:
    """``(V, F, 33, 2)`` undistorted normalised coordinates (NaN where unseen or below ``min_vis``)."""
    V, F = track.landmarks.shape[:2]
    out = np.full(track.landmarks.shape, np.nan)
    for v, cam in enumerate(cameras):
        flat = track.landmarks[v].reshape(-1, 2)
        ok = np.isfinite(flat).all(axis=1) & (track.visibility[v].reshape(-1) >= min_vis)
        if ok.any():
            und = cv2.undistortPoints(flat[ok].reshape(-1, 1, 2), cam.matrix, cam.dist).reshape(-1, 2)
            tmp = np.full((F * 33, 2), np.nan)
            tmp[ok] = und
            out[v] = tmp.reshape(F, 33, 2)
    return out


def _sample(series: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``series`` ``(F, 33, 2)`` at fractional frame ``times`` ``(T,)`` by linear interpolation
    (NaN outside ``[0, F - 1]`` or where either neighbour is NaN)."""
    F = len(series)
    i0 = np.floor(times).astype(np.int64)
    a = (times - i0)[:, None, None]
    inside = (i0 >= 0) & (i0 <= F - 1)
    i0c = np.clip(i0, 0, F - 1)
    i1c = np.clip(i0 + 1, 0, F - 1)
    out = (1 - a) * series[i0c] + a * series[i1c]
    exact = a[:, 0, 0] == 0
    out[exact] = series[i0c[exact]]
    out[~inside] = np.nan
    out[(i0 + 1 > F - 1) & ~exact] = np.nan
    return out


def _pairs(s0: np.ndarray, s1: np.ndarray, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Landmark pairs ``(N, 2)``, ``(N, 2)``: camera 0's frame ``T`` against camera 1 at ``T - offset``."""
    T = np.arange(len(s0), dtype=np.float64)
    x0, x1 = s0.reshape(-1, 2), _sample(s1, T - offset).reshape(-1, 2)
    ok = np.isfinite(x0).all(axis=1) & np.isfinite(x1).all(axis=1)
    return x0[ok], x1[ok]


#: Most pairs an essential matrix is fitted to (every k-th pair beyond it).
FIT_PAIRS = 1500


def _fit(a: np.ndarray, b: np.ndarray, refine: bool = False) -> np.ndarray | None:
    """Essential matrix of normalised pairs (at most ``FIT_PAIRS`` of them), or None: LMedS,
    and with ``refine`` the relative pose refined on the Sampson distances of its inliers
    (soft L1)."""
    if len(a) < 30:
        return None
    k = max(1, len(a) // FIT_PAIRS)
    a, b = a[::k], b[::k]
    E, mask = cv2.findEssentialMat(a, b, np.eye(3), method=cv2.LMEDS, prob=0.999)
    if E is None or E.shape[0] < 3:
        return None
    if not refine:
        return E[:3]
    _, R, t, _ = cv2.recoverPose(E[:3], a, b, np.eye(3), mask=mask.copy())
    keep = mask.ravel() > 0
    a, b = a[keep], b[keep]
    scale = float(np.median(_sampson(E[:3], a, b))) + 1e-9

    def essential(x):
        R_ = cv2.Rodrigues(x[:3])[0]
        t_ = x[3:] / np.linalg.norm(x[3:])
        return np.array([[0, -t_[2], t_[1]], [t_[2], 0, -t_[0]], [-t_[1], t_[0], 0]]) @ R_

    x0 = np.concatenate([cv2.Rodrigues(R)[0].ravel(), t.ravel()])
    res = least_squares(lambda x: _sampson(essential(x), a, b), x0, loss="soft_l1", f_scale=2 * scale,
                        max_nfev=50)
    return essential(res.x)


def _sampson(E: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sampson distances (normalised units) of pairs under ``E``."""
    ha, hb = np.hstack([a, np.ones((len(a), 1))]), np.hstack([b, np.ones((len(b), 1))])
    Ea, Etb = ha @ E.T, hb @ E
    num = np.einsum("ij,ij->i", hb, Ea) ** 2
    den = Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Etb[:, 0] ** 2 + Etb[:, 1] ** 2
    return np.sqrt(num / den)


#: Cap on one pair's Sampson distance in the cost (px): the few wild landmarks (a swapped
#: side, a hand taken for the other) must not drown the motion's signal.
CAP_PX = 30.0
#: Rounds of (fit the geometry at the best offset, search the offsets under it).
ROUNDS = 3


def _cost(E: np.ndarray | None, a: np.ndarray, b: np.ndarray, focal: float) -> float:
    """Mean capped Sampson distance (px) of the pairs under ``E`` (inf with too few pairs)."""
    if E is None or len(a) < 30:
        return float("inf")
    return float(np.minimum(_sampson(E, a, b) * focal, CAP_PX).mean())


def _essential(a, b) -> np.ndarray:
    """Essential matrix of camera ``b`` against camera ``a`` (``swarmcap.world.cameras.Camera``)."""
    R = b.rotation @ a.rotation.T
    t = b.tvec - R @ a.tvec
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return tx @ R


def _squared(E: np.ndarray | None, a: np.ndarray, b: np.ndarray, focal: float) -> float:
    """Mean of the squared Sampson distances (px²), each capped at ``CAP_PX``²: near the true
    offset it grows as the square of the offset's error (the person's speed times the time
    apart), so a parabola through it gives the sub-frame offset."""
    if E is None or len(a) < 30:
        return float("inf")
    return float(np.minimum((_sampson(E, a, b) * focal) ** 2, CAP_PX ** 2).mean())


def _search(s0, s1, focal: float, max_offset: int, E_known: np.ndarray | None = None):
    """Best integer offset and the cost curve ``{offset: px}`` under the geometry fitted there
    (or under ``E_known``, the calibration's)."""
    offsets = range(-max_offset, max_offset + 1)
    if E_known is not None:
        curve = {o: _cost(E_known, *_pairs(s0, s1, float(o)), focal) for o in offsets}
        finite = {o: v for o, v in curve.items() if np.isfinite(v)}
        return (min(finite, key=finite.get) if finite else None), curve, E_known
    own = {}
    for o in offsets:
        a, b = _pairs(s0, s1, float(o))
        own[o] = _cost(_fit(a, b), a, b, focal)
    finite = {o: v for o, v in own.items() if np.isfinite(v)}
    if not finite:
        return None, own, None
    best = min(finite, key=finite.get)
    curve, E = own, None
    for _ in range(ROUNDS):
        E = _fit(*_pairs(s0, s1, float(best)))
        curve = {o: _cost(E, *_pairs(s0, s1, float(o)), focal) for o in offsets}
        finite = {o: v for o, v in curve.items() if np.isfinite(v)}
        new = min(finite, key=finite.get)
        if new == best:
            break
        best = new
    return best, curve, E


def find_offsets(track: PersonTrack, cameras: CameraGroup, max_offset: int = 10, min_visibility: float = 0.6,
                 reference: int = 0, use_poses: bool = False) -> SyncResult:
    """Each camera's time offset against camera ``reference`` (see the module).

    track: all frames of the recording, in order (``PersonTrack``); cameras: the track's V
    cameras (their intrinsics undistort the landmarks). use_poses: judge the offsets under
    the epipolar geometry of the cameras' poses (a calibration of the rig) instead of one
    fitted to the landmarks. max_offset: the search range (frames, each way).
    """
    names = list(track.names)
    V, F = track.landmarks.shape[:2]
    if V < 2:
        raise SyncError(f"{V} camera: nothing to synchronise")
    if not (isinstance(max_offset, int) and max_offset >= 1):
        raise SyncError(f"max_offset must be an int >= 1 (frames), got {max_offset!r}")
    if np.any(np.diff(track.frames) != 1):
        raise SyncError("the landmarks must cover consecutive frames to find time offsets (no --step)")
    if F < 4 * max_offset + 10:
        raise SyncError(f"{F} frames: too few to search offsets of up to {max_offset} frames "
                        f"(at least {4 * max_offset + 10}; lower --max-offset)")
    series = _normalised_series(track, cameras, min_visibility)
    warnings: list[str] = []
    # every pair, the offsets then solved jointly (o_b - o_a = the pair's, weighted)
    found, costs, pairs = _pair_offsets(series, cameras, names, reference, max_offset, use_poses, warnings)
    o = _joint_offsets(found, names, reference, max_offset)
    offsets, confidence = {}, {}
    for v in range(V):
        mine = [found[k][1] for k in found if v in k]
        offsets[names[v]] = round(float(o[v]), 3)
        confidence[names[v]] = 1.0 if v == reference else round(float(np.mean(mine)) if mine else 0.0, 3)
        if v != reference and confidence[names[v]] < 0.05:
            warnings.append(f"{names[v]}: the cost hardly changes with its offset (confidence "
                            f"{confidence[names[v]]:.2f}): the offset is not pinned down")
    residual = {f"{names[a]}-{names[b]}": round(float(o[b] - o[a] - e), 3) for (a, b), (e, _, _) in found.items()}
    return SyncResult(offsets=offsets, confidence=confidence, cost=costs, pairs=pairs, warnings=warnings,
                      pair_offsets={f"{names[a]}-{names[b]}": round(e, 3) for (a, b), (e, _, _) in found.items()},
                      loop_residual=residual)


def _pair_offsets(series, cameras: CameraGroup, names: list[str], reference: int, max_offset: int,
                  use_poses: bool, warnings: list[str]) -> tuple[dict, dict, dict]:
    """The offset of every pair of cameras that see the person together: ``(a, b) ->
    (offset, confidence, frames)``, each pair's cost curve and frame count by name; a pair
    that never does is a warning."""
    focal = np.array([np.sqrt(c.matrix[0, 0] * c.matrix[1, 1]) for c in cameras])
    found, costs, pairs = {}, {}, {}
    for a, b in combinations(range(len(names)), 2):
        f = float(np.sqrt(focal[a] * focal[b]))
        E_known = _essential(cameras[a], cameras[b]) if use_poses else None
        # two cameras other than the first may be up to twice the range apart
        reach = max_offset if reference in (a, b) else 2 * max_offset
        got = _pair_offset(series[a], series[b], f, reach, E_known)
        key = f"{names[a]}-{names[b]}"
        if got is None:
            warnings.append(f"{names[a]} and {names[b]} never see the person together: no offset between them")
            continue
        est, conf, curve, n = got
        costs[key], pairs[key] = {o: round(v, 3) for o, v in curve.items()}, n
        if abs(round(est)) >= reach:
            raise SyncError(f"{names[b]} against {names[a]}: the best offset is {est:+.1f} frames, the edge of the "
                            f"search range (±{reach}): the true one may lie beyond; raise --max-offset")
        found[(a, b)] = (est, conf, n)
    return found, costs, pairs


def _joint_offsets(found: dict, names: list[str], reference: int, max_offset: int) -> np.ndarray:
    """Offsets ``(V,)`` of all cameras at once, ``reference``'s 0: o_b - o_a = the pair's
    offset for every pair in ``found``, weighted by its confidence."""
    V = len(names)
    links = [(a, b, e, max(c, 1e-3) * np.sqrt(n)) for (a, b), (e, c, n) in found.items()]
    reached = {reference}
    grew = True
    while grew:
        grew = False
        for a, b, _, _ in links:
            if (a in reached) != (b in reached):
                reached |= {a, b}
                grew = True
    missing = [names[v] for v in range(V) if v not in reached]
    if missing:
        raise SyncError(f"{', '.join(missing)} never see the person together with {names[reference]} or any "
                        "camera linked to it: no offset")
    A = np.zeros((len(links) + 1, V))
    y = np.zeros(len(links) + 1)
    for k, (a, b, e, wt) in enumerate(links):
        A[k, a], A[k, b], y[k] = -wt, wt, wt * e
    A[-1, reference] = 1e3
    o = np.linalg.lstsq(A, y, rcond=None)[0]
    o -= o[reference]
    beyond = [f"{names[v]} {o[v]:+.1f}" for v in range(V) if abs(o[v]) > max_offset]
    if beyond:
        raise SyncError(f"offsets beyond the search range (±{max_offset} frames): {', '.join(beyond)}; "
                        "raise --max-offset")
    return o


def _pair_offset(s0, s1, f: float, max_offset: int, E_known):
    """Offset of camera 1 against camera 0 (frames), its confidence, the integer cost curve and
    the pairs used; None when the two never see the person together."""
    best, curve, E = _search(s0, s1, f, max_offset, E_known)
    if best is None:
        return None
    # sub-frame: a parabola through the squared distances at the whole offsets around the
    # best (whole offsets only: resampled landmarks are smoother than the measured ones, and
    # would draw the minimum toward half frames)
    # sub-frame: each offset's own geometry (a geometry fitted at one offset favours it), at
    # quarter frames around the best, the other camera resampled; a parabola through them
    if E_known is None:
        near = best + np.arange(-SUBFRAME_REACH, SUBFRAME_REACH + 1e-9, 0.25)
        sq = np.array([_squared(_fit(*_pairs(s0, s1, float(o)), refine=True), *_pairs(s0, s1, float(o)), f)
                       for o in near])
    else:
        near = best + np.arange(-SUBFRAME_REACH, SUBFRAME_REACH + 1e-9, 0.25)
        sq = np.array([_squared(E, *_pairs(s0, s1, float(o)), f) for o in near])
    ok = np.isfinite(sq)
    est = float(best)
    if ok.sum() >= 3:
        A = np.polyfit(near[ok] - best, sq[ok], 2)
        if A[0] > 0:
            est = float(np.clip(best - A[1] / (2 * A[0]), best - 1.0, best + 1.0))
    finite = {o: v for o, v in curve.items() if np.isfinite(v)}
    vals = np.array(list(finite.values()))
    rise = np.nanmean([finite.get(best - 1, np.nan), finite.get(best + 1, np.nan)]) - finite[best]
    spread = np.nanmax(vals) - finite[best]
    conf = float(np.clip(rise / spread, 0.0, 1.0)) if spread > 0 else 0.0
    return est, conf, curve, len(_pairs(s0, s1, est)[0])


def shifted(track: PersonTrack, shifts: dict[str, float]) -> PersonTrack:
    """The track as cameras out of sync by ``shifts`` (camera -> offset in frames) would have
    seen it: camera ``c``'s frame ``i`` is the original at ``i + shift`` (linear interpolation
    for fractions), NaN past the ends. ``find_offsets`` on the result gives the shifts back."""
    lm = track.landmarks.copy()
    vis = track.visibility.copy()
    F = lm.shape[1]
    for name, s in shifts.items():
        v = list(track.names).index(name)
        times = np.arange(F) + float(s)
        lm[v] = _sample(track.landmarks[v], times)
        i0 = np.clip(np.round(times).astype(np.int64), 0, F - 1)
        vis[v] = np.where(np.isfinite(lm[v]).all(axis=2), track.visibility[v][i0], 0.0)
    return PersonTrack(track.names, track.sizes, track.frames, lm, vis, track.fps)
