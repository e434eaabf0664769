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
  ``(V, J)`` float32 >= 0 (0 = missing); both None when the frame has no keypoints;
- ``care_bits``: optional ``(V, W32, H)`` uint32 packed like ``silhouette_bits``: 1 where a
  pixel counts, 0 where it is hidden by someone standing in front of the person this
  observation is made for (several people tracked at once); None: every pixel counts.
  ``care`` is the same unpacked, ``(V, H, W)`` uint8. The silhouette never includes a
  hidden pixel. ``with_hidden(hidden)`` makes such an observation.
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


def unpack_bits(bits: np.ndarray, width: int) -> np.ndarray:
    """``(V, W32, H)`` uint32 packed as by ``pack_bits`` back to ``(V, H, W)`` uint8 0/1."""
    b = np.asarray(bits)
    if b.ndim != 3 or b.shape[1] != (width + 31) // 32:
        raise ValueError(f"bits must have shape (V, ceil({width}/32), H), got {b.shape}")
    v, words, h = b.shape
    as_bytes = np.ascontiguousarray(b.transpose(0, 2, 1).astype("<u4")).view(np.uint8)   # (V, H, words * 4)
    return np.unpackbits(as_bytes, axis=-1, bitorder="little")[:, :, :width]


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
    care_bits: np.ndarray | None = None

    def __post_init__(self) -> None:
        self._check_care()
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

    def _check_care(self) -> None:
        if self.care_bits is None:
            return
        care = np.asarray(self.care_bits)
        want = np.shape(self.silhouette_bits)
        if care.shape != want:
            raise ValueError(f"Observation.care_bits must be (V, W32, H) = {want} like silhouette_bits, "
                             f"got {care.shape}")
        if care.dtype != np.uint32:
            raise ValueError(f"Observation.care_bits must be uint32 (packed like silhouette_bits), got {care.dtype}")
        if np.any(np.asarray(self.silhouette_bits, dtype=np.uint32) & ~care):
            raise ValueError("Observation: the silhouette includes pixels whose care bit is 0 (hidden); "
                             "use with_hidden(), which takes them out of the silhouette")
        object.__setattr__(self, "care_bits", np.ascontiguousarray(care))

    @property
    def care(self) -> np.ndarray | None:
        """``(V, H, W)`` uint8, 1 where a pixel counts and 0 where it is hidden; None
        without care bits (every pixel counts)."""
        if self.care_bits is None:
            return None
        cached = self.__dict__.get("_care")
        if cached is None:
            cached = unpack_bits(self.care_bits, self.silhouette.shape[2])
            object.__setattr__(self, "_care", cached)
        return cached

    def with_hidden(self, hidden: np.ndarray | None) -> "Observation":
        """This observation for a person of whom the pixels ``hidden`` ``(V, H, W)`` bool
        (True = someone stands in front of them in that view) are not seen: a new object
        whose silhouette is ``silhouette & ~hidden`` (bits and area recomputed) and whose
        care bits are those of ``~hidden``. Pixels already hidden stay hidden (the care
        bits are and-ed). ``None`` or no True pixel: an equal observation (the same arrays;
        ``care_bits`` None when this one had none), which scores as with all pixels cared for.
        """
        if hidden is None:
            return replace(self)
        hid = np.asarray(hidden)
        want = tuple(self.silhouette.shape)
        if hid.shape != want:
            raise ValueError(f"hidden must be (V, H, W) = {want} like the silhouette, got {hid.shape}")
        if hid.dtype != np.bool_:
            if not (np.issubdtype(hid.dtype, np.integer) and ((hid == 0) | (hid == 1)).all()):
                raise ValueError(f"hidden must be bool (True = hidden) or 0/1 integers, got dtype {hid.dtype}")
            hid = hid != 0
        if not hid.any():
            return replace(self)
        sil = (np.asarray(self.silhouette) != 0) & ~hid
        care = pack_bits(~hid)
        if self.care_bits is not None:
            care &= self.care_bits
        sil8 = sil.astype(np.uint8)
        return replace(self, silhouette=sil8, silhouette_bits=pack_bits(sil8),
                       silhouette_area=sil8.reshape(sil8.shape[0], -1).sum(axis=1).astype(np.int64),
                       care_bits=care)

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
