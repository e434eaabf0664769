"""The rendered subject: a clothed person built from ellipsoids around the 15 joints.

Deliberately not the tracker's 11-cone model: limbs are chains of overlapping
ellipsoids with elliptical cross-sections (a slightly bumpy, cloth-like outline),
radii unlike ``data/body.toml``, a torso wider than deep, an ellipsoidal head on a
neck, hands, feet pointing forward, flared sleeve cuffs and trouser hems, a belly
bulge and a collar. Limb lengths come from the recording's joints; a ``SubjectShape``
sets girths (mm) and clothing colours.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..world.pose import JOINT_INDEX

#: Material labels of the primitives (indices into ``SubjectShape.colours``).
MATERIALS: tuple[str, ...] = ("skin", "hair", "shirt", "trousers", "shoes", "sleeve")
SKIN, HAIR, SHIRT, TROUSERS, SHOES, SLEEVE = range(len(MATERIALS))

#: Clothing palettes (BGR, 0-255, linear-ish albedo), muted against the lab's greys.
_PALETTE = {
    "shirt": [(150, 110, 90), (90, 120, 150), (120, 135, 110), (110, 100, 150), (165, 160, 150)],
    "trousers": [(80, 70, 60), (110, 90, 70), (70, 85, 95), (120, 115, 110)],
    "shoes": [(45, 45, 50), (70, 80, 95), (95, 100, 112)],
    "skin": [(120, 150, 200), (100, 130, 175), (80, 105, 140)],
    "hair": [(40, 45, 55), (50, 80, 110), (90, 110, 130)],
}


@dataclass(frozen=True)
class SubjectShape:
    """Girths of the rendered person (mm) and its clothing colours (BGR 0-255).

    Each girth is (side, front) at the proximal and distal end of the segment:
    ``((side_p, front_p), (side_d, front_d))``. Torso pieces are (side, front, up).
    """

    name: str = "average"
    thigh: tuple = ((80.0, 90.0), (54.0, 60.0))
    shin: tuple = ((50.0, 56.0), (37.0, 42.0))
    upper_arm: tuple = ((47.0, 53.0), (38.0, 41.0))
    forearm: tuple = ((37.0, 40.0), (27.0, 23.0))
    hips: tuple = (175.0, 118.0, 125.0)
    belly: tuple = (150.0, 112.0, 150.0)
    chest: tuple = (165.0, 118.0, 165.0)
    bulge: tuple = (95.0, 45.0, 80.0)
    head: tuple = (78.0, 97.0, 114.0)
    neck: tuple = (50.0, 56.0)
    hand: tuple = (44.0, 19.0, 88.0)    # width, thickness, half length
    foot: tuple = (47.0, 38.0, 128.0)   # width, height, half length
    cuff_flare: float = 1.25            # sleeve and trouser hems, radius ratio
    colours: tuple = field(default_factory=lambda: (
        (120, 150, 200), (40, 45, 55), (150, 110, 90), (80, 70, 60), (45, 45, 50), (150, 110, 90)))


def _scale_pairs(value: tuple, side: float, front: float) -> tuple:
    return tuple((a * side, b * front) for a, b in value)


def _scaled(shape: SubjectShape, limbs: float, torso_side: float, torso_front: float, name: str) -> SubjectShape:
    return replace(
        shape, name=name,
        thigh=_scale_pairs(shape.thigh, limbs, limbs), shin=_scale_pairs(shape.shin, limbs, limbs),
        upper_arm=_scale_pairs(shape.upper_arm, limbs, limbs), forearm=_scale_pairs(shape.forearm, limbs, limbs),
        hips=(shape.hips[0] * torso_side, shape.hips[1] * torso_front, shape.hips[2]),
        belly=(shape.belly[0] * torso_side, shape.belly[1] * torso_front, shape.belly[2]),
        chest=(shape.chest[0] * torso_side, shape.chest[1] * torso_front, shape.chest[2]),
        neck=(shape.neck[0] * limbs, shape.neck[1] * limbs))


PRESETS: dict[str, SubjectShape] = {
    "average": SubjectShape(),
    "slim": _scaled(SubjectShape(), 0.86, 0.88, 0.85, "slim"),
    "broad": _scaled(SubjectShape(), 1.08, 1.18, 1.05, "broad"),
    "heavy": _scaled(SubjectShape(), 1.15, 1.12, 1.30, "heavy"),
}


def make_subject(preset: str = "average", rng: np.random.Generator | None = None) -> SubjectShape:
    """A preset shape, with girths varied by +-6 % and clothes drawn from a palette when ``rng``."""
    try:
        shape = PRESETS[preset]
    except KeyError:
        raise ValueError(f"unknown subject {preset!r}; choose one of {', '.join(PRESETS)}") from None
    if rng is None:
        return shape

    def jitter(v):
        if isinstance(v, tuple):
            return tuple(jitter(x) for x in v)
        return float(v) * float(rng.uniform(0.94, 1.06))

    girths = {k: jitter(getattr(shape, k)) for k in
              ("thigh", "shin", "upper_arm", "forearm", "hips", "belly", "chest", "bulge", "head", "neck")}
    pick = {k: np.array(v[rng.integers(len(v))], float) for k, v in _PALETTE.items()}
    pick = {k: tuple(float(c) for c in np.clip(v * rng.uniform(0.92, 1.08, 3), 0, 255)) for k, v in pick.items()}
    colours = (pick["skin"], pick["hair"], pick["shirt"], pick["trousers"], pick["shoes"], pick["shirt"])
    return replace(shape, colours=colours, **girths)


@dataclass(frozen=True)
class Ellipsoids:
    """P ellipsoids: ``centres (P, 3)`` mm; ``inv (P, 3, 3)`` maps ``p - c`` to the unit
    sphere (rows = unit axes / radii); ``labels (P,)`` material indices."""

    centres: np.ndarray
    inv: np.ndarray
    labels: np.ndarray

    def __len__(self) -> int:
        return len(self.centres)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each point ``(N, 3)`` is inside any ellipsoid ``(N,)``."""
        d = np.asarray(points, float)[:, None, :] - self.centres[None]
        u = np.einsum("pij,npj->npi", self.inv, d)
        return np.any(np.sum(u * u, axis=-1) <= 1.0, axis=1)

    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        """Half-extents ``(P, 3)`` of each ellipsoid's axis-aligned box (mm) and the centres."""
        A = np.linalg.inv(self.inv)          # columns = axes * radii
        return np.sqrt(np.sum(A * A, axis=2)), self.centres


def _unit(v: np.ndarray, fallback=(0.0, 0.0, 1.0)) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.asarray(fallback, float)


class _Builder:
    def __init__(self):
        self.c: list[np.ndarray] = []
        self.m: list[np.ndarray] = []
        self.lab: list[int] = []

    def add(self, centre, axes, radii, label: int) -> None:
        """axes: 3 orthonormal rows (3, 3); radii (3,) mm."""
        self.c.append(np.asarray(centre, float))
        self.m.append(np.asarray(axes, float) / np.asarray(radii, float)[:, None])
        self.lab.append(label)

    def frame(self, along: np.ndarray, side_hint: np.ndarray) -> np.ndarray:
        """Orthonormal rows (side, front, along) with ``along`` exact."""
        a = _unit(along)
        s = side_hint - np.dot(side_hint, a) * a
        if np.linalg.norm(s) < 1e-6:
            s = np.cross(a, [0.0, 1.0, 0.0]) if abs(a[1]) < 0.9 else np.cross(a, [1.0, 0.0, 0.0])
        s = _unit(s)
        return np.stack([s, np.cross(a, s), a])

    def limb(self, p, q, girth, side_hint, label, pieces=4, overlap=2.0):
        """A chain of ``pieces`` ellipsoids from joint p to joint q with tapering girth."""
        axes = self.frame(q - p, side_hint)
        length = np.linalg.norm(q - p)
        half = overlap * length / (2 * pieces)
        (sp, fp), (sd, fd) = girth
        for k in range(pieces):
            t = (k + 0.5) / pieces
            self.add(p + t * (q - p), axes, (sp + t * (sd - sp), fp + t * (fd - fp), max(half, 1.05 * max(sp, fp) * 0.6)),
                     label)

    def build(self) -> Ellipsoids:
        return Ellipsoids(np.array(self.c), np.array(self.m), np.array(self.lab, dtype=np.int16))


def body_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal unit ``right`` and ``forward`` ``(3,)`` of a pose from its hips and shoulders."""
    J = lambda n: joints[JOINT_INDEX[n]]
    right = (J("hip_r") - J("hip_l")) + (J("shoulder_r") - J("shoulder_l"))
    right = _unit(np.array([right[0], right[1], 0.0]), (1.0, 0.0, 0.0))
    forward = np.cross([0.0, 0.0, 1.0], right)
    return right, forward


def build_subject(joints: np.ndarray, shape: SubjectShape, forward: np.ndarray | None = None) -> Ellipsoids:
    """Ellipsoids of the person at one frame. joints ``(15, 3)`` mm (all finite);
    ``forward`` the walking direction ``(3,)`` for the feet (default: facing)."""
    joints = np.asarray(joints, float)
    if joints.shape != (len(JOINT_INDEX), 3) or not np.all(np.isfinite(joints)):
        raise ValueError(f"joints must be a finite (15, 3) array, got shape {joints.shape}")
    J = lambda n: joints[JOINT_INDEX[n]]
    right, facing = body_frame(joints)
    fwd = facing if forward is None else _unit(np.array([forward[0], forward[1], 0.0]), facing)
    b = _Builder()
    _legs(b, J, shape, right, fwd)
    up, sh_right = _torso(b, J, shape)
    _head(b, J, shape, up, sh_right)
    _arms(b, J, shape, fwd)
    return b.build()


def _legs(b: "_Builder", J, shape: SubjectShape, right: np.ndarray, fwd: np.ndarray) -> None:
    """Thigh, shin, knee, ankle blob, flared trouser hem and foot of each leg."""
    flare = shape.cuff_flare
    for s in ("l", "r"):
        hip, knee, ankle = J(f"hip_{s}"), J(f"knee_{s}"), J(f"ankle_{s}")
        b.limb(hip, knee, shape.thigh, right, TROUSERS)
        b.limb(knee, ankle, shape.shin, right, TROUSERS)
        kr = shape.thigh[1]
        b.add(knee, b.frame(ankle - knee, right), (kr[0] * 1.02, kr[1] * 1.0, kr[1] * 1.1), TROUSERS)
        hem = ankle + 0.13 * (knee - ankle)
        sr = shape.shin[1]
        b.add(hem, b.frame(knee - ankle, right), (sr[0] * flare, sr[1] * flare, 45.0), TROUSERS)
        b.add(ankle, b.frame(knee - ankle, right), (sr[0] * 1.05, sr[1] * 1.1, 50.0), SHOES)
        fw, fh, fl = shape.foot
        centre = ankle + fwd * (fl * 0.45)
        centre[2] = max(fh, 0.55 * ankle[2])
        toe_down = np.array([fwd[0], fwd[1], 0.0])
        b.add(centre, b.frame(toe_down, right), (fw, fh, fl), SHOES)


def _torso(b: "_Builder", J, shape: SubjectShape) -> tuple[np.ndarray, np.ndarray]:
    """Hips, belly, chest, shoulders, bulge and collar; returns the torso's up and the
    shoulders' right directions."""
    pelvis, neck = J("pelvis"), J("neck")
    up = _unit(neck - pelvis)
    hip_right = _unit(J("hip_r") - J("hip_l"))
    sh_right = _unit(J("shoulder_r") - J("shoulder_l"))
    torso_len = np.linalg.norm(neck - pelvis)
    hx, hy, hz = shape.hips
    b.add(pelvis + 0.06 * torso_len * up, b.frame(up, hip_right), (hx, hy, hz), TROUSERS)
    mid_right = _unit(hip_right + sh_right)
    bx, by, bz = shape.belly
    belly_c = pelvis + 0.38 * (neck - pelvis)
    b.add(belly_c, b.frame(up, mid_right), (bx, by, bz), SHIRT)
    cx, cy, cz = shape.chest
    chest_c = pelvis + 0.70 * (neck - pelvis)
    b.add(chest_c, b.frame(up, sh_right), (cx, cy, cz), SHIRT)
    axes = b.frame(up, mid_right)
    gx, gy, gz = shape.bulge
    b.add(belly_c + axes[1] * (by * 0.62) - up * 20.0, axes, (gx, gy, gz), SHIRT)
    for s in ("l", "r"):
        b.add(J(f"shoulder_{s}"), b.frame(up, sh_right), (52.0, 56.0, 56.0), SHIRT)
    axes = b.frame(up, sh_right)
    b.add(neck - axes[1] * 30.0 + up * 5.0, axes, (75.0, 45.0, 40.0), SHIRT)   # collar
    return up, sh_right


def _head(b: "_Builder", J, shape: SubjectShape, up: np.ndarray, sh_right: np.ndarray) -> None:
    """Neck, head and hair (the head top just inside the ellipsoid)."""
    neck, head_top = J("neck"), J("head_top")
    hd = _unit(head_top - neck, up)
    hsx, hsy, hsz = shape.head
    head_c = head_top + 10.0 * hd - hsz * hd
    b.limb(neck, head_c, (shape.neck, shape.neck), sh_right, SKIN, pieces=1, overlap=1.3)
    axes = b.frame(hd, sh_right)
    b.add(head_c + axes[1] * 8.0, axes, (hsx, hsy, hsz), SKIN)
    b.add(head_c + hd * (hsz * 0.30) - axes[1] * 12.0, axes, (hsx * 1.03, hsy * 0.98, hsz * 0.75), HAIR)


def _arms(b: "_Builder", J, shape: SubjectShape, fwd: np.ndarray) -> None:
    """Upper arm, elbow, forearm, flared sleeve cuff (short sleeves) and hand of each arm."""
    flare = shape.cuff_flare
    for s in ("l", "r"):
        sh, el, wr = J(f"shoulder_{s}"), J(f"elbow_{s}"), J(f"wrist_{s}")
        side_hint = np.cross(_unit(el - sh), fwd)
        b.limb(sh, el, shape.upper_arm, side_hint, SLEEVE, pieces=3)
        ar = shape.upper_arm[1]
        b.add(el, b.frame(wr - el, side_hint), (ar[0] * 1.02, ar[1] * 1.0, ar[1] * 1.1), SKIN)
        b.limb(el, wr, shape.forearm, side_hint, SKIN, pieces=3)
        cuff = sh + 0.82 * (el - sh)
        b.add(cuff, b.frame(el - sh, side_hint), (ar[0] * flare, ar[1] * flare, 40.0), SLEEVE)
        hw, ht, hl = shape.hand
        d = _unit(wr - el)
        b.add(wr + d * (hl * 0.8), b.frame(d, side_hint), (ht, hw, hl), SKIN)
