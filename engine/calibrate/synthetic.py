"""A synthetic person for the calibration's tests and benchmarks: 33 BlazePose landmarks of a
standing body walking a circle and turning, arms and legs swinging, seen by a known rig.

``person(frames, seed, start)``: ``(F, 33, 3)`` mm at the times ``start``, ``start + 1``, ...
(frames); ``track(rig, frames, ...)``: what each camera sees as a ``PersonTrack`` (pixels with
Gaussian noise, a share of view-frames with left and right swapped as BlazePose does, and a
camera of ``shifts`` seeing the person ``shift`` frames later, the motion itself taken at
those times).
"""
from __future__ import annotations

import numpy as np

from ..vision.person import MIRROR_INDEX
from ..world.cameras import CameraGroup
from .extrinsics import EYE_HEIGHT
from .landmarks import PersonTrack

# a standing person facing +y, their left at -x, mm (one side; the other mirrored)
_HALF = {1: (15, 85, 1640), 2: (30, 85, 1640), 3: (45, 80, 1640), 7: (75, 0, 1620), 9: (25, 85, 1560),
         11: (190, 0, 1420), 13: (230, 20, 1130), 15: (250, 60, 870), 17: (255, 70, 790), 19: (245, 80, 780),
         21: (230, 90, 810), 23: (100, 0, 950), 25: (100, 20, 520), 27: (100, 0, 90), 29: (100, -50, 40),
         31: (100, 150, 20)}


def _template() -> np.ndarray:
    T = np.zeros((33, 3))
    T[0] = (0, 100, 1600)
    for j, (x, y, z) in _HALF.items():
        T[j] = (-x, y, z)
        T[MIRROR_INDEX[j]] = (x, y, z)
    return T


TEMPLATE = _template()
#: The template's stature (mm) as ``calibrate_extrinsics`` reads it from the eyes.
STATURE = TEMPLATE[2, 2] / EYE_HEIGHT


def person(frames: int, seed: int = 0, start: float = 0.0, radius: float = 900.0, centre=(0.0, 0.0)) -> np.ndarray:
    """``(F, 33, 3)`` mm: the template walking a circle of ``radius`` about ``centre``, turning,
    limbs swinging, at the times ``start``, ``start + 1``, ... (frames)."""
    rng = np.random.default_rng(seed)
    amp, w, ph = rng.uniform(20, 90, (33, 3)), rng.uniform(0.15, 0.35, (33, 3)), rng.uniform(0, 6.3, (33, 3))
    amp[:, 2] *= 0.3
    out = []
    for f in start + np.arange(frames):
        a = 0.08 * f
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        body = TEMPLATE + amp * np.sin(w * f + ph)
        body[:, 2] = np.maximum(body[:, 2], 0.0)
        out.append(body @ R.T + [centre[0] + radius * np.cos(0.05 * f), centre[1] + radius * np.sin(0.05 * f), 0])
    return np.stack(out)


def track(rig: CameraGroup, frames: int, noise_px: float = 1.0, seed: int = 1, shifts: dict[str, float] | None = None,
          swap_share: float = 0.0, visibility: float = 0.95, **motion) -> PersonTrack:
    """What each camera of ``rig`` sees of ``person(frames, **motion)`` (see the module)."""
    rng = np.random.default_rng(seed)
    views = [person(frames, start=(shifts or {}).get(c.name, 0.0), **motion) for c in rig]
    lm = np.stack([c.project(p.reshape(-1, 3)).reshape(frames, 33, 2) for c, p in zip(rig, views)])
    lm = lm + rng.normal(0, noise_px, lm.shape)
    if swap_share > 0:
        for v, f in np.argwhere(rng.random(lm.shape[:2]) < swap_share):
            lm[v, f] = lm[v, f, MIRROR_INDEX]
    return PersonTrack(names=tuple(rig.names), sizes=tuple(c.size for c in rig), frames=np.arange(frames),
                       landmarks=lm, visibility=np.full(lm.shape[:3], visibility), fps=60.0)
