"""The person in each view: BlazePose landmarks and mask from a crop the tracker gives.

``PersonModels`` loads MediaPipe's two networks (``engine/data/models/mediapipe/``, Apache-2.0)
once, in LiteRT where it is installed or OpenCV's DNN module (``swarmcap.vision.inference``,
``evidence.runtime``): BlazePose GHUM full (one upright 256 x 256 crop of one person ->
33 landmarks with visibility, a presence score and that person's mask) and the selfie
segmenter (the whole frame squashed to 256 x 256 -> a coarse mask of everyone).

``observe_person(images, crops, models)`` gives one ``PersonView`` per view: landmarks (33, 2)
in image px, visibility (33,), the mask (H, W) over the whole image, the crop, the presence
and the time taken. A view whose crop is mostly outside the image, or whose presence is low,
is marked ``ok=False`` with the reason, and carries no landmarks (NaN) and an empty mask.
Views run concurrently, one network copy per worker thread (both runtimes release the GIL
while they run), each with its own reused input buffers.
"""
from __future__ import annotations

import queue
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from .crops import CROP_SIDE, Crop
from .inference import load_network, resolve_runtime

MODEL_DIR = Path(__file__).resolve().parent.parent / "data" / "models" / "mediapipe"
LANDMARK_MODEL = "pose_landmark_full.tflite"
SELFIE_MODEL = "selfie_segmentation.tflite"

N_LANDMARKS = 33
#: BlazePose's landmark names, in its order (odd = left).
LANDMARK_NAMES: tuple[str, ...] = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_heel", "right_heel", "left_foot_index", "right_foot_index",
)
#: BlazePose landmark index of each swarmcap joint it marks (``swarmcap.world.pose.JOINT_NAMES``).
LANDMARK_OF_JOINT: dict[str, int] = {
    "shoulder_l": 11, "shoulder_r": 12, "elbow_l": 13, "elbow_r": 14, "wrist_l": 15, "wrist_r": 16,
    "hip_l": 23, "hip_r": 24, "knee_l": 25, "knee_r": 26, "ankle_l": 27, "ankle_r": 28,
}

#: Each landmark's left/right counterpart: ``landmarks[MIRROR_INDEX]`` swaps the sides (BlazePose
#: now and then takes a person facing the camera for one facing away, and swaps every side).
MIRROR_INDEX = np.array([0, 4, 5, 6, 1, 2, 3, 8, 7, 10, 9] + [i + 1 - 2 * (i % 2 == 0) for i in range(11, 33)])

# output names of the networks (their order from forward() differs between OpenCV versions)
_OUT_LANDMARKS, _OUT_PRESENCE, _OUT_MASK = "Identity", "Identity_1", "Identity_2"
_OUT_SELFIE = "activation_10"
SELFIE_SIDE = 256

#: Defaults of ``observe_person``: below this presence a view is not ok; below this fraction
#: of the crop inside the image it is "out of frame".
MIN_PRESENCE = 0.5
MIN_INSIDE = 0.5
#: LiteRT threads of each network copy (the views run in parallel instead)
NETWORK_THREADS = 1


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -60.0, 60.0)))


def _check_image(image, what: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise ValueError(f"{what} must be an (H, W, 3) uint8 BGR image, got shape {shape} dtype {dtype}")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise ValueError(f"{what} is too small: shape {image.shape}")
    return image


@dataclass(frozen=True, eq=False)
class CropLandmarks:
    """BlazePose on one crop, in crop px (0..``CROP_SIDE``): ``points`` (33, 2), ``z`` (33,)
    (relative depth, crop px scale), ``visibility`` (33,) in [0, 1], ``presence`` in [0, 1],
    ``mask`` (side, side) float32 in [0, 1] (this person alone)."""

    points: np.ndarray
    z: np.ndarray
    visibility: np.ndarray
    presence: float
    mask: np.ndarray


@dataclass(frozen=True, eq=False)
class PersonView:
    """The person in one view.

    ok: whether the view is usable; reason: "" when ok, else why not ("no crop",
    "out of frame (31% of the crop inside)", "low presence 0.12"). crop: the crop used (image
    px) or None. presence: BlazePose's person probability in [0, 1] (0 when not run).
    landmarks: (33, 2) float64 image px (NaN when not ok). visibility: (33,) in [0, 1] (0 when
    not ok). mask: (H, W) float32 in [0, 1] over the whole image, 0 outside the crop (all 0
    when not ok). ms: wall time of this view (cut, inference, mapping back).
    """

    ok: bool
    reason: str
    crop: Crop | None
    presence: float
    landmarks: np.ndarray
    visibility: np.ndarray
    mask: np.ndarray
    ms: float

    @classmethod
    def failed(cls, reason: str, crop: Crop | None, shape, presence: float = 0.0, ms: float = 0.0) -> "PersonView":
        return cls(ok=False, reason=reason, crop=crop, presence=float(presence),
                   landmarks=np.full((N_LANDMARKS, 2), np.nan), visibility=np.zeros(N_LANDMARKS),
                   mask=np.zeros(shape[:2], np.float32), ms=ms)

    def mirrored(self) -> "PersonView":
        """The same view with every landmark's left and right swapped (``MIRROR_INDEX``)."""
        return PersonView(ok=self.ok, reason=self.reason, crop=self.crop, presence=self.presence,
                          landmarks=self.landmarks[MIRROR_INDEX], visibility=self.visibility[MIRROR_INDEX],
                          mask=self.mask, ms=self.ms)

    def joints(self) -> dict[str, np.ndarray]:
        """The landmarks of swarmcap's joints as ``name -> (2,)`` image px."""
        return {j: self.landmarks[i] for j, i in LANDMARK_OF_JOINT.items()}


class _Slot:
    """One network copy with its reused input buffers (one per worker thread)."""

    def __init__(self, path: Path, runtime: str, threads: int):
        self.net = load_network(path, [_OUT_LANDMARKS, _OUT_PRESENCE, _OUT_MASK], CROP_SIDE, runtime, threads)
        self.crop = np.zeros((CROP_SIDE, CROP_SIDE, 3), np.uint8)
        self.rgb = np.zeros((CROP_SIDE, CROP_SIDE, 3), np.uint8)

    def run(self, crop_bgr: np.ndarray) -> CropLandmarks:
        cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2RGB, dst=self.rgb)
        np.multiply(self.rgb, np.float32(1.0 / 255.0), out=self.net.input)
        lm, presence, mask = self.net.run()
        lm = lm.reshape(-1, 5)[:N_LANDMARKS].astype(np.float64)
        p = float(np.ravel(presence)[0])
        if not 0.0 <= p <= 1.0:            # a logit
            p = float(_sigmoid(np.float64(p)))
        return CropLandmarks(points=lm[:, :2].copy(), z=lm[:, 2].copy(), visibility=_sigmoid(lm[:, 3]),
                             presence=p, mask=_sigmoid(mask.reshape(CROP_SIDE, CROP_SIDE)).astype(np.float32))


class PersonModels:
    """Both networks, loaded once.

    threads: the cores the views are spread over: one network copy per thread runs one view at
    a time in a thread pool (both runtimes release the GIL while they run), each with reused
    input buffers; network_threads: LiteRT's threads in each network copy (and the selfie
    segmenter's; default ``NETWORK_THREADS``, see ``bench.person``). OpenCV's
    own thread count (``cv2.setNumThreads``, process-wide) is left as it is. runtime:
    ``"auto"`` (LiteRT where it imports, else OpenCV's DNN), ``"litert"`` or ``"opencv"``
    (``swarmcap.vision.inference``); ``self.runtime`` is the one chosen. ``model_dir``:
    another folder with the two ``.tflite`` files (default: the copies shipped in
    ``swarmcap/data/models/mediapipe``).
    """

    def __init__(self, threads: int = 2, model_dir: str | Path | None = None, runtime: str = "auto",
                 network_threads: int = NETWORK_THREADS):
        for name, v in (("threads", threads), ("network_threads", network_threads)):
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        self.runtime = resolve_runtime(runtime)
        folder = Path(model_dir) if model_dir is not None else MODEL_DIR
        paths = [folder / LANDMARK_MODEL, folder / SELFIE_MODEL]
        for p in paths:
            if not p.is_file():
                raise FileNotFoundError(f"{p}: BlazePose / selfie model missing (see {folder / 'SOURCE.md'})")
        self.threads = self.workers = threads
        self._slots: queue.SimpleQueue[_Slot] = queue.SimpleQueue()
        for _ in range(self.workers):
            self._slots.put(_Slot(paths[0], self.runtime, network_threads))
        self._selfie = load_network(paths[1], [_OUT_SELFIE], SELFIE_SIDE, self.runtime, network_threads)
        self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="blazepose") if self.workers > 1 else None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self) -> "PersonModels":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _with_slot(self, fn):
        slot = self._slots.get()
        try:
            return fn(slot)
        finally:
            self._slots.put(slot)

    def map(self, fn, items: Sequence) -> list:
        """``[fn(slot, item) for item in items]``, spread over the workers (order kept)."""
        if self._pool is None or len(items) < 2:
            return [self._with_slot(lambda s, it=it: fn(s, it)) for it in items]
        return list(self._pool.map(lambda it: self._with_slot(lambda s: fn(s, it)), items))

    def landmarks(self, crops_images: Sequence[np.ndarray]) -> list[CropLandmarks]:
        """BlazePose on each ``(256, 256, 3)`` uint8 BGR crop: one ``CropLandmarks`` each (crop px)."""
        for i, c in enumerate(crops_images):
            _check_image(c, f"crop image {i}")
            if c.shape[:2] != (CROP_SIDE, CROP_SIDE):
                raise ValueError(f"crop image {i} must be ({CROP_SIDE}, {CROP_SIDE}, 3), got shape {c.shape}")
        return self.map(lambda slot, c: slot.run(np.ascontiguousarray(c)), list(crops_images))

    def segment_all(self, image: np.ndarray) -> np.ndarray:
        """Selfie segmentation of everyone in ``image`` (H, W, 3) uint8 BGR: (H, W) float32 in [0, 1]."""
        image = _check_image(image, "image")
        small = cv2.resize(image, (SELFIE_SIDE, SELFIE_SIDE), interpolation=cv2.INTER_AREA)
        small = cv2.cvtColor(small, cv2.COLOR_BGR2RGB)
        np.multiply(small, np.float32(1.0 / 255.0), out=self._selfie.input)
        out = self._selfie.run()[0].reshape(SELFIE_SIDE, SELFIE_SIDE)
        if out.min() < 0.0 or out.max() > 1.0:   # logits
            out = _sigmoid(out)
        return np.clip(cv2.resize(out.astype(np.float32), (image.shape[1], image.shape[0]),
                                  interpolation=cv2.INTER_LINEAR), 0.0, 1.0)


def observe_person(images: Sequence[np.ndarray], crops: Sequence[Crop | None], models: PersonModels,
                   min_presence: float = MIN_PRESENCE, min_inside: float = MIN_INSIDE) -> list[PersonView]:
    """The person in each view.

    images: V images (H, W, 3) uint8 BGR (any scale; the crops in the same pixels).
    crops: V crops (``Crop`` or None: no crop, view not ok). Returns V ``PersonView``; a view
    is not ok when its crop has under ``min_inside`` of its area inside the image ("out of
    frame") or BlazePose's presence is under ``min_presence`` ("low presence").
    """
    images, crops = list(images), list(crops)
    if len(images) != len(crops):
        raise ValueError(f"{len(images)} images but {len(crops)} crops: one crop (or None) per view")
    for v, (img, c) in enumerate(zip(images, crops)):
        _check_image(img, f"view {v} image")
        if c is not None and not isinstance(c, Crop):
            raise TypeError(f"view {v} crop must be a Crop or None, got {type(c).__name__}")

    def one(slot: _Slot, item) -> PersonView:
        img, crop = item
        t0 = time.perf_counter()
        if crop is None:
            return PersonView.failed("no crop", None, img.shape)
        inside = crop.fraction_inside(img.shape)
        if inside < min_inside:
            return PersonView.failed(f"out of frame ({inside:.0%} of the crop inside)", crop, img.shape,
                                     ms=1e3 * (time.perf_counter() - t0))
        crop.cut(img, out=slot.crop)
        out = slot.run(slot.crop)
        if not out.presence >= min_presence:
            return PersonView.failed(f"low presence {out.presence:.2f}", crop, img.shape, presence=out.presence,
                                     ms=1e3 * (time.perf_counter() - t0))
        mask = crop.paste(out.mask, img.shape)
        np.clip(mask, 0.0, 1.0, out=mask)
        return PersonView(ok=True, reason="", crop=crop, presence=out.presence,
                          landmarks=crop.crop_to_image(out.points), visibility=out.visibility, mask=mask,
                          ms=1e3 * (time.perf_counter() - t0))

    return models.map(one, list(zip(images, crops)))
