"""Empty-scene plates learned from the recording itself, for takes that have none.

A per-pixel temporal median of frames sampled over the recording shows the background
wherever the person moved on, but keeps a ghost of them where they stayed (a subject on
a treadmill stays put). So the median is taken over the samples in which the pixel is
NOT covered by the person, using masks of where the person is in each sampled frame:
first the projections of the visual hull carved from the previous plates' silhouettes,
later the projected body model of a tracking pass. Pixels covered in (nearly) every
sample keep the plain median; their share is reported as ``unknown``.

The masked median runs on uint8 data: each covered sample is replaced by 0 or 255
alternately, which leaves the median of the remaining samples where it was (to one rank
when their number is odd), at the cost of a plain ``np.median``.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from ..world.cameras import CameraGroup

log = logging.getLogger(__name__)

#: what masks the people out of the plate samples after the hull passes
PERSON_MASKS = ("auto", "segmenter", "model")


@dataclass(frozen=True)
class BackgroundConfig:
    """How plates are learned when a take has none (the ``[background]`` table).

    samples: frames sampled evenly over the recording. hull_passes: rounds of masking the
    person by the projected visual hull of the previous plates' silhouettes. model_passes:
    whole tracking passes whose projected body model masks the person for the next plates
    (each costs a pass over the take). min_samples: fewer free samples than this leave a
    pixel to the plain median. margin_px: masks grown by this many pixels of a 1920-px long
    side. hull_voxel: voxel edge of the hull (mm). model_fps: the frames a model pass tracks,
    per second of the take, besides the samples (0: every frame). person_masks: what masks
    the people out of the samples after the hull passes: ``"segmenter"`` (the selfie
    segmenter on each sample: everyone it sees, at a cost that does not grow with the
    take), ``"model"`` (``model_passes`` tracking passes) or ``"auto"`` (the segmenter
    where the evidence is learned and its models run anyway, else the model passes).
    """

    samples: int = 48
    hull_passes: int = 2
    model_passes: int = 1
    min_samples: int = 3
    margin_px: float = 40.0
    hull_voxel: float = 50.0
    model_fps: float = 0.0
    person_masks: str = "auto"

    def __post_init__(self) -> None:
        if self.person_masks not in PERSON_MASKS:
            raise ValueError(f"background: person_masks must be one of {PERSON_MASKS}, got {self.person_masks!r}")
        if not self.model_fps >= 0:
            raise ValueError(f"background: model_fps must be >= 0 (0: every frame), got {self.model_fps!r}")
        if self.samples < 1 or self.min_samples < 1:
            raise ValueError("background: samples and min_samples must be >= 1")
        if self.hull_passes < 0 or self.model_passes < 0 or self.margin_px < 0 or self.hull_voxel <= 0:
            raise ValueError("background: hull_passes, model_passes, margin_px must be >= 0, hull_voxel > 0")


@dataclass(frozen=True)
class PlateStats:
    """How a set of plates was made: samples used, per view the share of pixels for which
    fewer than ``min_samples`` samples showed the background (``unknown``), and those
    pixels (``unknown_masks``, ``V x (H, W)`` bool): the person covered them nearly always,
    so the tracker counts them as foreground (``Preprocessor(always_foreground=...)``)."""

    samples: int
    unknown: tuple[float, ...]
    source: str
    unknown_masks: tuple[np.ndarray, ...] | None = None


class RecordingBackground:
    """Frames sampled over a recording, at the working size, to estimate plates from.

    samples: ``(K, V, H, W, 3)`` uint8 (or ``(K, V, H, W)`` grey); frames: ``(K,)`` the
    recording's frame index of each sample; cameras: the cameras at the samples' size.
    """

    def __init__(self, samples: np.ndarray, frames: np.ndarray, cameras: CameraGroup):
        samples = np.asarray(samples)
        if samples.dtype != np.uint8 or samples.ndim not in (4, 5):
            raise ValueError(f"samples must be uint8 (K, V, H, W[, 3]), got {samples.dtype} {samples.shape}")
        if len(frames) != len(samples) or samples.shape[1] != len(cameras):
            raise ValueError(f"{len(samples)} samples of {samples.shape[1]} views for {len(frames)} frame indices "
                             f"and {len(cameras)} cameras")
        h, w = samples.shape[2:4]
        for cam in cameras:
            if cam.size != (w, h):
                raise ValueError(f"camera {cam.name!r} is {cam.size[0]}x{cam.size[1]}, the samples are {w}x{h}")
        self.samples = samples
        self.frames = np.asarray(frames, dtype=np.int64)
        self.cameras = cameras

    @classmethod
    def from_frames(cls, read: Callable[[int], list[np.ndarray]], frame_count: int, cameras: CameraGroup,
                    scale: float, max_samples: int = 48, progress: bool = False) -> "RecordingBackground":
        """Sample up to ``max_samples`` frames evenly over ``frame_count``; ``read(i)`` gives the
        full-size images of frame i; resized like the observation pipeline (INTER_AREA)."""
        count = min(int(max_samples), int(frame_count))
        if count < 1:
            raise ValueError("a background needs at least one frame")
        frames = np.unique(np.round(np.linspace(0, frame_count - 1, count)).astype(np.int64))
        scaled = cameras.scaled(scale)
        iterator = frames
        if progress:
            from tqdm import tqdm

            iterator = tqdm(frames, unit="frame", desc="sampling the background", leave=False)
        out = None
        for k, i in enumerate(iterator):
            imgs = read(int(i))
            for v, (img, cam) in enumerate(zip(imgs, scaled)):
                small = cv2.resize(img, cam.size, interpolation=cv2.INTER_AREA)
                if out is None:
                    out = np.empty((len(frames), len(scaled)) + small.shape, np.uint8)
                out[k, v] = small
        return cls(out, frames, scaled)

    def plates(self, covered: np.ndarray | None = None, min_samples: int = 3,
               source: str = "median") -> tuple[list[np.ndarray], PlateStats]:
        """Plates ``V x (H, W[, 3])`` uint8: per pixel the median over the samples where
        ``covered (K, V, H, W)`` (bool, the person) is False; the plain median where fewer
        than ``min_samples`` samples are free."""
        K, V = self.samples.shape[:2]
        plain = None
        plates, unknown, masks = [], [], []
        for v in range(V):
            data = self.samples[:, v]
            if covered is None:
                plates.append(np.median(data, axis=0).round().astype(np.uint8))
                unknown.append(0.0)
                continue
            cov = np.asarray(covered[:, v], dtype=bool)
            if cov.shape != data.shape[:3]:
                raise ValueError(f"covered must be (K, V, H, W) = {(K, V) + data.shape[1:3]}, got {covered.shape}")
            # replace covered samples by 0, 255, 0, ... in the order they occur at each pixel
            rank = np.cumsum(cov, axis=0)
            filler = np.where(rank % 2 == 1, 0, 255).astype(np.uint8)
            if data.ndim == 4:
                masked = np.where(cov[..., None], filler[..., None], data)
            else:
                masked = np.where(cov, filler, data)
            plate = np.median(masked, axis=0).round().astype(np.uint8)
            free = K - rank[-1]
            few = free < min_samples
            if few.any():
                plain = np.median(data, axis=0).round().astype(np.uint8)
                plate[few] = plain[few]
            plates.append(plate)
            unknown.append(float(few.mean()))
            masks.append(few)
        stats = PlateStats(samples=int(K), unknown=tuple(unknown), source=source,
                           unknown_masks=tuple(masks) if covered is not None else None)
        log.info("background plates from %d samples (%s); unknown pixels per view: %s", K, source,
                 ", ".join(f"{u:.1%}" for u in unknown))
        return plates, stats
