"""What the fitness kernels see of one frame: per-view silhouettes and edge distances.

An ``Observation`` holds, for V views at one image scale:

- ``silhouette``: ``(V, H, W)`` uint8, foreground 1, background 0;
- ``silhouette_bits``: ``(V, W32, H)`` uint32, the silhouette bit-packed along x and
  stored transposed (``[view][word][row]``): bit ``j`` of word ``w`` in row ``y`` is
  pixel ``x = 32 w + j``; bits past the image width are 0;
- ``silhouette_area``: ``(V,)`` foreground pixel counts;
- ``edge_distance``: ``(V, H, W)`` float32, distance in pixels from each pixel to the
  nearest image edge (``cv2.distanceTransform`` of the inverted Canny map);
- ``cameras``: the ``CameraGroup`` scaled to this resolution;
- ``scale``: image scale against the cameras' full size (0.25 for 1/4);
- ``keypoints``: optional ``(V, J, 2)`` float32, 2D targets of the J model keypoints
  (``swarmcap.vision.keypoints``) in pixels at this scale, and ``keypoint_weight``
  ``(V, J)`` float32 >= 0 (0 = missing); both None when the frame has no keypoints.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..world.cameras import CameraGroup


def pack_bits(silhouette: np.ndarray) -> np.ndarray:
    """Silhouettes ``(V, H, W)`` (non-zero = foreground) to ``(V, ceil(W/32), H)`` uint32."""
    sil = np.asarray(silhouette)
    if sil.ndim != 3:
        raise ValueError(f"silhouette must have shape (V, H, W), got {sil.shape}")
    v, h, w = sil.shape
    words = (w + 31) // 32
    padded = np.zeros((v, h, words * 32), dtype=bool)
    padded[:, :, :w] = sil != 0
    # little-endian bit order inside each 32-bit word: bit j is pixel 32 w + j
    packed = np.packbits(padded.reshape(v, h, words, 4, 8), axis=-1, bitorder="little")
    as_u32 = packed.reshape(v, h, words, 4).view("<u4").reshape(v, h, words)
    return np.ascontiguousarray(as_u32.transpose(0, 2, 1).astype(np.uint32))


@dataclass(frozen=True, eq=False)
class Observation:
    silhouette: np.ndarray
    silhouette_bits: np.ndarray
    silhouette_area: np.ndarray
    edge_distance: np.ndarray
    cameras: CameraGroup
    scale: float
    keypoints: np.ndarray | None = None
    keypoint_weight: np.ndarray | None = None

    def __post_init__(self) -> None:
        kp, w = self.keypoints, self.keypoint_weight
        if kp is None and w is None:
            return
        if kp is None or w is None:
            raise ValueError("Observation: keypoints and keypoint_weight come together (both or neither); got "
                             f"keypoints {None if kp is None else np.shape(kp)}, "
                             f"keypoint_weight {None if w is None else np.shape(w)}")
        kp = np.ascontiguousarray(kp, dtype=np.float32)
        w = np.ascontiguousarray(w, dtype=np.float32)
        V = self.silhouette.shape[0]
        if kp.ndim != 3 or kp.shape[0] != V or kp.shape[2] != 2:
            raise ValueError(f"Observation.keypoints must be (V, J, 2) with V = {V}, got {kp.shape}")
        if w.shape != kp.shape[:2]:
            raise ValueError(f"Observation.keypoint_weight must be (V, J) = {kp.shape[:2]}, got {w.shape}")
        if not (np.isfinite(w).all() and (w >= 0).all()):
            raise ValueError("Observation.keypoint_weight must be finite and >= 0")
        if not np.isfinite(kp[w > 0]).all():
            raise ValueError("Observation.keypoints must be finite where keypoint_weight > 0")
        kp = np.where((w > 0)[..., None], kp, 0.0).astype(np.float32)
        object.__setattr__(self, "keypoints", kp)
        object.__setattr__(self, "keypoint_weight", w)

    def with_keypoints(self, keypoints: np.ndarray | None, keypoint_weight: np.ndarray | None) -> "Observation":
        """This observation with keypoints ``(V, J, 2)`` px (at this scale) and weights ``(V, J)``
        (None, None: without keypoints); validated, a new object."""
        return replace(self, keypoints=keypoints, keypoint_weight=keypoint_weight)

    @property
    def views(self) -> int:
        return self.silhouette.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of every view at this scale."""
        return self.silhouette.shape[1:3]

    @classmethod
    def from_arrays(cls, silhouette: np.ndarray, edge_distance: np.ndarray, cameras: CameraGroup,
                    scale: float, keypoints: np.ndarray | None = None,
                    keypoint_weight: np.ndarray | None = None) -> "Observation":
        """Build from silhouettes ``(V, H, W)`` and edge distances ``(V, H, W)`` (and optional
        keypoints ``(V, J, 2)`` px with weights ``(V, J)``), validating shapes."""
        sil = (np.asarray(silhouette) != 0).astype(np.uint8)
        dt = np.ascontiguousarray(edge_distance, dtype=np.float32)
        if sil.ndim != 3 or dt.shape != sil.shape:
            raise ValueError(f"silhouette and edge_distance must both be (V, H, W); got {sil.shape} and {dt.shape}")
        if len(cameras) != sil.shape[0]:
            raise ValueError(f"{len(cameras)} cameras for {sil.shape[0]} views")
        for cam in cameras:
            if cam.size != (sil.shape[2], sil.shape[1]):
                raise ValueError(f"camera {cam.name!r} is {cam.size[0]}x{cam.size[1]} but the views are "
                                 f"{sil.shape[2]}x{sil.shape[1]}")
        return cls(silhouette=sil, silhouette_bits=pack_bits(sil),
                   silhouette_area=sil.reshape(sil.shape[0], -1).sum(axis=1).astype(np.int64),
                   edge_distance=dt, cameras=cameras, scale=float(scale), keypoints=keypoints,
                   keypoint_weight=keypoint_weight)
