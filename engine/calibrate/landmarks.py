"""The person's BlazePose landmarks in every view of a recording, without a calibration.

Each view is followed on its own, as MediaPipe tracks: the first crop is the box of the
largest blob of the selfie segmenter's mask (the person nearest the camera when several
are in view), BlazePose runs on it and again on the crop its hips and shoulders place;
every later frame's crop comes from the previous frame's hips and shoulders. A view where
BlazePose loses the person (low presence, crop out of the image) starts again from the
mask at the next frame.

``PersonTrack`` holds ``landmarks (V, F, 33, 2)`` image px (NaN where none), ``visibility
(V, F, 33)`` in [0, 1], the frame indices ``frames (F,)`` and the camera names and sizes;
``save``/``load`` keep it in an ``.npz`` so that a recording's landmarks are found once.
"""
from __future__ import annotations

import io
import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..vision.crops import Crop
from ..vision.person import N_LANDMARKS, PersonModels, observe_person
from ..world.atomic import write_bytes_atomic

log = logging.getLogger(__name__)

_HIPS, _SHOULDERS = [23, 24], [11, 12]
#: Selfie-mask threshold, and the smallest blob (fraction of the image) taken for a person.
MASK_THRESHOLD = 0.5
MIN_BLOB = 0.002


class LandmarkError(ValueError):
    """Landmarks that cannot be found or a cache that does not fit; the message says which."""


@dataclass(frozen=True, eq=False)
class PersonTrack:
    """One person's landmarks over a recording's frames, in every view.

    names: V camera names; sizes: V ``(width, height)`` px; frames: ``(F,)`` int frame
    indices of the recording; landmarks: ``(V, F, 33, 2)`` float64 image px (NaN where
    BlazePose found nobody); visibility: ``(V, F, 33)`` in [0, 1] (0 where none); fps: the
    recording's frame rate.
    """

    names: tuple[str, ...]
    sizes: tuple[tuple[int, int], ...]
    frames: np.ndarray
    landmarks: np.ndarray
    visibility: np.ndarray
    fps: float

    def __post_init__(self) -> None:
        V, F = len(self.names), len(self.frames)
        if self.landmarks.shape != (V, F, N_LANDMARKS, 2) or self.visibility.shape != (V, F, N_LANDMARKS):
            raise LandmarkError(f"landmarks {self.landmarks.shape} / visibility {self.visibility.shape} do not fit "
                                f"{V} views x {F} frames x {N_LANDMARKS} landmarks")

    def save(self, path: str | Path) -> None:
        buf = io.BytesIO()
        np.savez_compressed(buf, names=np.array(self.names), sizes=np.array(self.sizes, np.int64),
                            frames=self.frames, landmarks=self.landmarks, visibility=self.visibility,
                            fps=np.float64(self.fps))
        write_bytes_atomic(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> "PersonTrack":
        try:
            with np.load(path, allow_pickle=False) as z:
                return cls(names=tuple(str(n) for n in z["names"]), sizes=tuple(tuple(int(v) for v in s) for s in z["sizes"]),
                           frames=z["frames"].astype(np.int64), landmarks=z["landmarks"].astype(np.float64),
                           visibility=z["visibility"].astype(np.float64), fps=float(z["fps"]))
        except (OSError, KeyError, ValueError) as exc:
            raise LandmarkError(f"{path}: not a landmarks file of swarmcap ({exc})") from None

    def subset(self, frames: np.ndarray) -> "PersonTrack":
        """The same track at the positions ``frames`` (indices into ``self.frames``)."""
        idx = np.asarray(frames, dtype=np.int64)
        return PersonTrack(self.names, self.sizes, self.frames[idx], self.landmarks[:, idx], self.visibility[:, idx],
                           self.fps)


def mask_crop(mask: np.ndarray) -> Crop | None:
    """An upright crop around the largest blob of a selfie mask ``(H, W)`` in [0, 1], or None."""
    binary = (mask >= MASK_THRESHOLD).astype(np.uint8)
    n, _, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if n < 2:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h, area = stats[k]
    if area < MIN_BLOB * mask.size:
        return None
    return Crop.from_box(float(x), float(y), float(x + w), float(y + h))


def _joint_crop(landmarks: np.ndarray) -> Crop | None:
    try:
        return Crop.from_joints(landmarks[_HIPS], landmarks[_SHOULDERS])
    except ValueError:
        return None


def find_landmarks(take, frames, models: PersonModels | None = None, progress: bool = True) -> PersonTrack:
    """BlazePose landmarks of the person in every view of ``take`` (a ``swarmcap.world.take.Take``)
    at ``frames`` (increasing frame indices), each view tracked on its own (see the module)."""
    from tqdm import tqdm

    frames = np.asarray(sorted(set(int(f) for f in frames)), dtype=np.int64)
    if len(frames) == 0:
        raise LandmarkError(f"{take.path}: no frames to find the person in")
    V = len(take.cameras)
    own = models is None
    models = models or PersonModels(threads=2)
    lm = np.full((V, len(frames), N_LANDMARKS, 2), np.nan)
    vis = np.zeros((V, len(frames), N_LANDMARKS))
    crops: list[Crop | None] = [None] * V
    try:
        for t, f in enumerate(tqdm(frames, unit="frame", desc="landmarks", disable=not progress)):
            images = [np.ascontiguousarray(im if im.ndim == 3 else cv2.cvtColor(im, cv2.COLOR_GRAY2BGR))
                      for im in take.images(int(f))]
            fresh = [c is None for c in crops]
            for v in np.flatnonzero(fresh):
                crops[v] = mask_crop(models.segment_all(images[v]))
            views = observe_person(images, crops, models)
            # a crop from a mask is only a start: run again on the crop the hips and shoulders place
            again = [v for v in range(V) if fresh[v] and views[v].ok]
            if again:
                redo = observe_person([images[v] for v in again], [_joint_crop(views[v].landmarks) for v in again],
                                      models)
                for v, view in zip(again, redo):
                    if view.ok:
                        views[v] = view
            for v, view in enumerate(views):
                if view.ok:
                    lm[v, t] = view.landmarks
                    vis[v, t] = view.visibility
                    crops[v] = _joint_crop(view.landmarks)
                else:
                    crops[v] = None
    finally:
        take.close()
        if own:
            models.close()
    return PersonTrack(names=tuple(take.cameras.names), sizes=tuple(c.size for c in take.cameras), frames=frames,
                       landmarks=lm, visibility=vis, fps=float(take.fps))


def cached_landmarks(take, frames, cache: str | Path | None, progress: bool = True) -> PersonTrack:
    """``find_landmarks``, read from ``cache`` (an ``.npz``) when it holds these cameras and
    frames, else found and written there."""
    frames = np.asarray(sorted(set(int(f) for f in frames)), dtype=np.int64)
    if cache is not None and Path(cache).is_file():
        track = PersonTrack.load(cache)
        if track.names == tuple(take.cameras.names) and set(frames) <= set(track.frames.tolist()):
            pos = {f: i for i, f in enumerate(track.frames.tolist())}
            log.info("%s: landmarks read from the cache", cache)
            return track.subset(np.array([pos[f] for f in frames.tolist()]))
        log.info("%s: cache of other cameras or frames, found again", cache)
    track = find_landmarks(take, frames, progress=progress)
    if cache is not None:
        track.save(cache)
    return track
