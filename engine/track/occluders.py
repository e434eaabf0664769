"""The other people's bodies in one person's views: who hides whom, whose pixels are whose.

Per frame every tracked body is drawn once per view at the working scale
(``swarmcap.fitness.silhouettes``), with its pelvis depth per camera; ``Occluders`` keeps
these drawings and the same grown by the occluder growth (each body grown once, however
many people it hides), so that making each person's observation (``explain``) is a few
whole-array boolean operations and two bit packings:

- where someone **nearer the camera** covers a pixel (their grown drawing), the pixel is
  hidden: it counts neither for nor against this person's model (care bit 0, out of the
  silhouette);
- where someone **farther away** covers a pixel (their drawing) that this person's grown
  prediction does not, the pixel is theirs and leaves this person's silhouette.
"""
from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from ..fitness.silhouettes import model_silhouettes
from ..vision.observation import Observation
from ..world.body import Body
from ..world.cameras import CameraGroup
from ..world.kinematics import forward_kinematics
from ..world.pose import JOINT_INDEX


def pack_rows(mask: np.ndarray) -> np.ndarray:
    """Masks ``(V, H, W)`` (non-zero = set) to ``(V, ceil(W/32), H)`` uint32, packed as
    ``swarmcap.vision.observation.pack_bits`` packs a silhouette (bit j of word w in row y
    is pixel x = 32 w + j), with one copy fewer where W is a multiple of 32."""
    m = np.asarray(mask)
    if m.ndim != 3:
        raise ValueError(f"mask must have shape (V, H, W), got {m.shape}")
    v, h, w = m.shape
    words = (w + 31) // 32
    if w != 32 * words or m.dtype not in (np.bool_, np.uint8):
        padded = np.zeros((v, h, 32 * words), np.bool_)
        padded[:, :, :w] = m != 0
        m = padded
    packed = np.packbits(m, axis=-1, bitorder="little")           # (V, H, 4 words) bytes
    return np.ascontiguousarray(packed.view("<u4").transpose(0, 2, 1)).astype(np.uint32, copy=False)


def body_views(cameras: CameraGroup, pose: np.ndarray, body: Body) -> tuple[np.ndarray, np.ndarray]:
    """The model's silhouettes ``(V, H, W)`` bool in ``cameras`` (the working scale) and the
    distance ``(V,)`` mm of its pelvis from each camera along the camera's axis (one
    forward kinematics for both)."""
    kin = forward_kinematics(np.asarray(pose, float), body)
    pelvis = kin.joints[0, JOINT_INDEX["pelvis"]]
    depths = np.array([float(c.to_camera(pelvis[None])[0, 2]) for c in cameras])
    return model_silhouettes(cameras, pose, body, kinematics=kin), depths


def grown(masks: np.ndarray, grow_px: int) -> np.ndarray:
    """``masks`` ``(V, H, W)`` bool dilated by an ellipse of radius ``grow_px`` px, view by view."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow_px + 1, 2 * grow_px + 1))
    m = np.ascontiguousarray(masks, dtype=np.bool_)
    return np.stack([cv2.dilate(view.view(np.uint8), kernel) for view in m]).astype(np.bool_)


class Occluders:
    """The tracked bodies of one frame in its views: per id the drawing ``(V, H, W)`` bool,
    the drawing grown by ``grow_px`` px and the pelvis depths ``(V,)`` mm."""

    def __init__(self, cameras: CameraGroup, grow_px: int):
        self.cameras, self.grow_px = cameras, int(grow_px)
        self.masks: dict[int, np.ndarray] = {}
        self.grown: dict[int, np.ndarray] = {}
        self.depths: dict[int, np.ndarray] = {}

    def put(self, person: int, pose: np.ndarray, body: Body) -> None:
        """Draw ``person``'s body at ``pose`` ``(D,)`` (replacing their earlier drawing)."""
        masks, depths = body_views(self.cameras, pose, body)
        self.set(person, masks, depths)

    def set(self, person: int, masks: np.ndarray, depths: np.ndarray) -> None:
        """Take ``person``'s drawing ``(V, H, W)`` bool and depths ``(V,)`` mm as given."""
        self.masks[person] = np.asarray(masks, dtype=np.bool_)
        self.grown[person] = grown(self.masks[person], self.grow_px)
        self.depths[person] = np.asarray(depths, dtype=np.float64)

    def explain(self, observation: Observation, person: int) -> Observation:
        """``observation`` for ``person`` (see the module docstring): a new observation with
        the others' pixels out of the silhouette and the hidden ones' care bits 0; the
        observation itself when nobody else is drawn. Care bits it has already stay."""
        others = [j for j in self.masks if j != person]
        if not others:
            return observation
        V, H, W = observation.silhouette.shape
        hidden = np.zeros((V, H, W), np.bool_)
        claimed = np.zeros((V, H, W), np.bool_)
        mine = self.depths[person]
        for j in others:
            for v in range(V):
                if self.depths[j][v] < mine[v]:
                    hidden[v] |= self.grown[j][v]
                else:
                    claimed[v] |= self.masks[j][v]
        claimed &= ~self.grown[person]
        drop = claimed | hidden
        sil = np.asarray(observation.silhouette) != 0
        sil &= ~drop
        sil8 = sil.view(np.uint8)
        care = observation.care_bits
        if hidden.any():
            care = pack_rows(~hidden)
            if observation.care_bits is not None:
                care &= observation.care_bits
        return replace(observation, silhouette=sil8, silhouette_bits=pack_rows(sil8),
                       silhouette_area=np.count_nonzero(sil8.reshape(V, -1), axis=1).astype(np.int64),
                       care_bits=care)


def explain(observation: Observation, person: int, masks: dict[int, np.ndarray], depths: dict[int, np.ndarray],
            grow_px: int = 2) -> Observation:
    """``observation`` for ``person`` with the others' bodies ``masks`` (id -> ``(V, H, W)``
    bool, the person's own prediction among them) in the depth order ``depths`` (id -> ``(V,)``
    mm): ``Occluders.explain`` of these drawings grown by ``grow_px`` px."""
    occ = Occluders(observation.cameras, grow_px)
    for j in masks:
        occ.set(j, masks[j], depths[j])
    return occ.explain(observation, person)
