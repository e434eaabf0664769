"""The observation pipeline: camera images -> ``Observation`` (silhouettes + edge distances).

Per view, everything after the first step runs at the working scale:

1. ``cv2.resize`` (INTER_AREA) to ``scale`` of the camera's size (1/2, 1/4, 1/8 or 1);
2. the foreground silhouette: either the given masks (resized, > 50 %), or background
   subtraction against the empty-scene plate: a global gain estimate (illumination
   drift), colour difference (largest channel of |I - g B|) above ``threshold``,
   minus shadows (every channel's ratio I/(g B) within [shadow_low, shadow_high] and
   the ratios within ``shadow_spread`` of each other, i.e. darker with the same
   chromaticity, as in OpenCV's MOG2 shadow test), an optional opening, a closing, and
   connected blobs smaller than ``min_blob`` of the image dropped;
3. Canny edges of the grey image and ``cv2.distanceTransform`` of their complement.

Views run in parallel threads (OpenCV releases the GIL); per-view scratch buffers are
kept between frames, the arrays handed out in an ``Observation`` are new each call.
"""
from __future__ import annotations

import logging
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from ..world.cameras import CameraGroup
from .evidence import EvidenceConfig, fuse, grow_kernel
from .observation import Observation

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreprocessConfig:
    """Tuning of the pipeline. Grey levels are 0-255; morphology sizes are pixels
    of a 1920-px image (its longer side), scaled to the working image's longer side, so
    that portrait and landscape cameras get the same physical sizes.

    threshold: foreground where the largest |colour difference| over the channels
    (grey images: the |difference|) exceeds it.
    shadow_low, shadow_high, shadow_spread: the shadow test on per-channel ratios.
    open_px, close_px: morphology radii (pixels of a 1920-px long side; at least 1 px after scaling;
    open_px 0 = no opening).
    fill_holes: fill background regions that the foreground encloses (a dark garment in
    front of a dark background leaves such holes).
    min_blob: blobs smaller than this fraction of the image area are removed.
    canny_low, canny_high: Canny hysteresis thresholds on the grey working image.
    edge_band_px: 0 keeps the whole image's Canny edges; > 0 keeps only the edges within
    this distance (1920-wide pixels) of the silhouette, so that edges of the background
    do not pull the model, and runs Canny and the distance transform only on the
    silhouette's box grown by the band and ``EDGE_MARGIN`` working pixels; distances
    farther out are given as ``EDGE_MARGIN`` (the fitness ignores distances beyond its
    d_max, 12 px by default).
    gain: estimate a global illumination gain against the plate each frame.
    threads: worker threads over views (1 = serial).
    opencv_threads: when not None, ``cv2.setNumThreads`` is set to it (process-wide) on
    construction: with the views already in parallel, OpenCV's own threads only
    oversubscribe the cores (measured: 2 view threads + 1 OpenCV thread was fastest).
    """

    threshold: float = 11.0
    shadow_low: float = 0.62
    shadow_high: float = 0.97
    shadow_spread: float = 0.05
    open_px: float = 0.0
    close_px: float = 8.0
    min_blob: float = 2e-4
    canny_low: float = 40.0
    canny_high: float = 110.0
    edge_band_px: float = 40.0
    gain: bool = True
    fill_holes: bool = False
    threads: int = 2
    opencv_threads: int | None = 1

    def __post_init__(self) -> None:
        if not 0 < self.shadow_low <= self.shadow_high <= 1.5:
            raise ValueError(f"shadow ratios must satisfy 0 < low <= high <= 1.5, got {self.shadow_low}, {self.shadow_high}")
        if self.threshold <= 0 or self.canny_low < 0 or self.canny_high < self.canny_low:
            raise ValueError("threshold must be > 0 and 0 <= canny_low <= canny_high")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if not (math.isfinite(self.edge_band_px) and self.edge_band_px >= 0):
            raise ValueError(f"edge_band_px must be >= 0, got {self.edge_band_px}")


#: working pixels around the edge band where distances are exact (edge_band_px > 0)
EDGE_MARGIN = 32.0


def _size(img: np.ndarray) -> tuple[int, int]:
    return int(img.shape[1]), int(img.shape[0])


def _check_image(img, cam, what: str, working=None) -> np.ndarray:
    """``img`` as a uint8 (H, W) or (H, W, 3) array of ``cam``'s size (or, where
    ``working`` is given, of that camera's working size)."""
    arr = np.asarray(img)
    if arr.dtype != np.uint8:
        raise ValueError(f"camera {cam.name!r}: {what} must be uint8, got {arr.dtype}")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(f"camera {cam.name!r}: {what} must be (H, W) grey or (H, W, 3) BGR, got shape {arr.shape}")
    if _size(arr) != cam.size and (working is None or _size(arr) != working.size):
        also = "" if working is None else f" (or {working.size[0]}x{working.size[1]} at the working scale)"
        raise ValueError(f"camera {cam.name!r}: {what} is {arr.shape[1]}x{arr.shape[0]} but the camera is "
                         f"{cam.size[0]}x{cam.size[1]}{also}")
    return arr


def _check_plate(img, cam, small) -> np.ndarray:
    """A background plate at the camera's full size or already at the working size."""
    arr = np.asarray(img)
    if arr.ndim >= 2 and (arr.shape[1], arr.shape[0]) == small.size and small.size != cam.size:
        return _check_image(arr, small, "background")
    if arr.ndim >= 2 and (arr.shape[1], arr.shape[0]) != cam.size:
        raise ValueError(f"camera {cam.name!r}: background is {arr.shape[1]}x{arr.shape[0]}, neither the camera's "
                         f"{cam.size[0]}x{cam.size[1]} nor the working size {small.size[0]}x{small.size[1]}")
    return _check_image(arr, cam, "background")


_ROW3 = np.ones((1, 3), np.uint8)


def _drop_small_blobs(fg: np.ndarray, min_area: float) -> None:
    """Set to 0, in place, the 8-connected blobs of ``fg`` (0/255) with fewer than
    ``min_area`` pixels. Blobs are found by their outer contours (much cheaper than
    labelling every pixel); a blob's pixel count lies between its contour's area and
    its bounding box's, so only blobs between the two are counted exactly."""
    contours, _ = cv2.findContours(fg, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    small = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        if w * h < min_area:
            small.append(c)
        elif cv2.contourArea(c) < min_area:
            inside = np.zeros((h, w), np.uint8)
            cv2.drawContours(inside, [c], -1, 255, cv2.FILLED, offset=(-x, -y))
            cv2.bitwise_and(inside, fg[y:y + h, x:x + w], dst=inside)
            if cv2.countNonZero(inside) < min_area:
                small.append(c)
    if small:
        cv2.drawContours(fg, small, -1, 0, cv2.FILLED)


def _fill_holes(fg: np.ndarray) -> None:
    """Set to 255, in place, the background pixels of ``fg`` (0/255) not connected to the border."""
    h, w = fg.shape
    flood = np.zeros((h + 2, w + 2), np.uint8)
    flood[1:-1, 1:-1] = fg
    cv2.floodFill(flood, None, (0, 0), 255)            # the padded frame reaches every border pixel
    fg |= ~flood[1:-1, 1:-1]


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


class _View:
    """Scratch buffers and the resized plate of one camera at the working size."""

    def __init__(self, size: tuple[int, int], background: np.ndarray | None):
        w, h = size
        self.size = size
        self.small = np.empty((h, w, 3), np.uint8)
        self.small_grey = np.empty((h, w), np.uint8)
        self.grey = np.empty((h, w), np.uint8)
        self.mask = np.empty((h, w), np.uint8)
        self.edges = np.empty((h, w), np.uint8)
        self.bg = self.bg_grey = None
        if background is not None:
            if background.ndim == 2:
                self.bg_grey = cv2.resize(background, size, interpolation=cv2.INTER_AREA)
                self.bg = cv2.cvtColor(self.bg_grey, cv2.COLOR_GRAY2BGR)
            else:
                self.bg = cv2.resize(background, size, interpolation=cv2.INTER_AREA)
                self.bg_grey = cv2.cvtColor(self.bg, cv2.COLOR_BGR2GRAY)
            step = max(1, min(w, h) // 40)
            self.sample = (slice(step // 2, None, step), slice(step // 2, None, step))
            self.bg_sample = self.bg_grey[self.sample].astype(np.float32) + 1.0


class Preprocessor:
    """Turns the images of one frame into an ``Observation`` at ``scale``.

    cameras: the full-size ``CameraGroup`` (the images' size). scale: working scale
    (0.5, 0.25, 0.125 or 1). backgrounds: per-camera empty-scene plates (uint8, BGR or
    grey, at the cameras' full size or at the working size) for background subtraction,
    or None when masks are always given. always_foreground: per-camera masks at the
    working size of pixels counted as foreground whatever the subtraction says (where a
    plate learned from the recording never saw the background: the person was there).
    evidence: how the person's learned masks and landmarks, when ``observe`` is given
    them, enter the observation (``swarmcap.vision.evidence``; None: background only).
    """

    def __init__(self, cameras: CameraGroup, scale: float = 0.25, backgrounds: Sequence[np.ndarray] | None = None,
                 config: PreprocessConfig = PreprocessConfig(), always_foreground: Sequence[np.ndarray] | None = None,
                 evidence: EvidenceConfig | None = None):
        scale = float(scale)
        if not 0 < scale <= 1:
            raise ValueError(f"scale must be in (0, 1] (e.g. 0.5, 0.25, 0.125), got {scale}")
        self.cameras = cameras
        self.scale = scale
        self.config = config
        self.scaled = cameras.scaled(scale)
        plates = [None] * len(cameras)
        if backgrounds is not None:
            if len(backgrounds) != len(cameras):
                raise ValueError(f"{len(backgrounds)} background images for {len(cameras)} cameras ({', '.join(cameras.names)})")
            plates = [_check_plate(b, cam, small) for b, cam, small in zip(backgrounds, cameras, self.scaled)]
        self.has_backgrounds = backgrounds is not None
        self.always = None
        if always_foreground is not None:
            self.always = np.stack([np.asarray(m, bool) for m in always_foreground]).astype(np.uint8)
            want = (len(cameras),) + tuple(reversed(self.scaled[0].size))
            if self.always.shape != want:
                raise ValueError(f"always_foreground must be {len(cameras)} masks of the working size "
                                 f"{self.scaled[0].size[0]}x{self.scaled[0].size[1]}, got {self.always.shape}")
        self.views = [_View(c.size, p) for c, p in zip(self.scaled, plates)]
        self.evidence = evidence if evidence is not None else EvidenceConfig()
        self._grow = grow_kernel(self.evidence, max(self.scaled[0].size))
        # morphology sizes are in pixels of a 1920-px long side, whatever the cameras' size
        per_px = max(self.scaled[0].size) / 1920.0
        self.open_kernel = _disk(max(1, round(config.open_px * per_px))) if config.open_px > 0 else None
        self.close_kernel = _disk(max(1, round(config.close_px * per_px)))
        self.band = max(1, round(config.edge_band_px * per_px)) if config.edge_band_px > 0 else 0
        self.band_kernel = _disk(self.band) if self.band else None
        if config.opencv_threads is not None and config.threads > 1:
            cv2.setNumThreads(int(config.opencv_threads))
        self._pool = ThreadPoolExecutor(config.threads, thread_name_prefix="preprocess") if config.threads > 1 else None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self) -> "Preprocessor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------ per view

    def _resize(self, img: np.ndarray, view: _View) -> np.ndarray:
        if _size(img) == view.size:          # decoded at the working size already
            if img.ndim == 2:
                view.grey[...] = img
                return img
            cv2.cvtColor(img, cv2.COLOR_BGR2GRAY, dst=view.grey)
            return img
        if img.ndim == 2:
            cv2.resize(img, view.size, dst=view.small_grey, interpolation=cv2.INTER_AREA)
            view.grey[...] = view.small_grey
            return view.small_grey
        cv2.resize(img, view.size, dst=view.small, interpolation=cv2.INTER_AREA)
        cv2.cvtColor(view.small, cv2.COLOR_BGR2GRAY, dst=view.grey)
        return view.small

    def _subtract(self, small: np.ndarray, view: _View, out: np.ndarray) -> None:
        cfg = self.config
        g = 1.0
        if cfg.gain:
            ratio = (view.grey[view.sample].astype(np.float32) + 1.0) / view.bg_sample
            g = float(np.median(ratio))
        h, w = out.shape
        if small.ndim == 2:
            bg = cv2.convertScaleAbs(view.bg_grey, alpha=g)
            diff = cv2.absdiff(small, bg)
            _, fg = cv2.threshold(diff, cfg.threshold, 255, cv2.THRESH_BINARY)
            ratio = cv2.divide(small, bg, scale=128.0)
            shadow = cv2.inRange(ratio, cfg.shadow_low * 128.0, cfg.shadow_high * 128.0)
        else:
            bg = cv2.convertScaleAbs(view.bg, alpha=g)
            diff = cv2.absdiff(small, bg)
            # foreground where the largest channel difference exceeds the threshold, i.e.
            # not every channel within [0, floor(threshold)] (differences are integers)
            t = float(math.floor(cfg.threshold))
            fg = cv2.inRange(diff, (0.0, 0.0, 0.0), (t, t, t))
            cv2.bitwise_not(fg, dst=fg)
            ratio = cv2.divide(small, bg, scale=128.0)
            # shadow: every channel's ratio within [low, high] (one test for min and max) ...
            lo_b, hi_b = cfg.shadow_low * 128.0, cfg.shadow_high * 128.0
            shadow = cv2.inRange(ratio, (lo_b, lo_b, lo_b), (hi_b, hi_b, hi_b))
            # ... and their spread max - min small: a 1x3 dilation / erosion of the
            # interleaved rows, read at each pixel's middle byte
            flat = ratio.reshape(h, w * 3)
            spread = cv2.subtract(cv2.dilate(flat, _ROW3), cv2.erode(flat, _ROW3))[:, 1::3]
            cv2.bitwise_and(shadow, cv2.inRange(spread, 0, cfg.shadow_spread * 128.0), dst=shadow)
        cv2.bitwise_and(fg, cv2.bitwise_not(shadow), dst=fg)
        if self.open_kernel is not None:
            cv2.morphologyEx(fg, cv2.MORPH_OPEN, self.open_kernel, dst=fg)
        cv2.morphologyEx(fg, cv2.MORPH_CLOSE, self.close_kernel, dst=fg)
        if cfg.fill_holes:
            _fill_holes(fg)
        _drop_small_blobs(fg, cfg.min_blob * fg.size)
        cv2.threshold(fg, 127, 1, cv2.THRESH_BINARY, dst=out)

    def _one(self, k: int, img: np.ndarray, mask: np.ndarray | None, sil: np.ndarray, dist: np.ndarray,
             person: np.ndarray | None = None) -> None:
        view = self.views[k]
        small = self._resize(img, view)
        if mask is not None:
            cv2.resize(mask, view.size, dst=view.mask, interpolation=cv2.INTER_AREA)
            cv2.threshold(view.mask, 127, 1, cv2.THRESH_BINARY, dst=sil)
        elif person is not None:
            if view.bg is not None:
                self._subtract(small, view, sil)       # fused in place
            fuse(person, sil if view.bg is not None else None, self.evidence, self._grow, sil)
        elif view.bg is not None:
            self._subtract(small, view, sil)
        else:
            sil.fill(0)            # no plate and the person not found in this view: no silhouette
        if self.band:
            self._band_edges(view, sil, dist)
            return
        cv2.Canny(view.grey, self.config.canny_low, self.config.canny_high, edges=view.edges)
        cv2.bitwise_not(view.edges, dst=view.edges)
        cv2.distanceTransform(view.edges, cv2.DIST_L2, 3, dst=dist)

    def _band_edges(self, view: _View, sil: np.ndarray, dist: np.ndarray) -> None:
        """Edges within ``band`` px of the silhouette and their distance transform, both
        computed on the silhouette's box grown by band + EDGE_MARGIN only."""
        dist.fill(EDGE_MARGIN)
        x, y, w, h = cv2.boundingRect(sil)
        if w == 0 or h == 0:
            return
        grow = self.band + int(EDGE_MARGIN)
        H, W = sil.shape
        x0, y0, x1, y1 = max(0, x - grow), max(0, y - grow), min(W, x + w + grow), min(H, y + h + grow)
        roi = (slice(y0, y1), slice(x0, x1))
        edges = cv2.Canny(view.grey[roi], self.config.canny_low, self.config.canny_high)
        near = cv2.dilate(sil[roi], self.band_kernel)                  # 0/1: within the band
        cv2.multiply(edges, near, dst=edges)                            # edges (0/255) off the band -> 0
        cv2.bitwise_not(edges, dst=edges)
        cv2.distanceTransform(edges, cv2.DIST_L2, 3, dst=dist[roi])

    # ------------------------------------------------------------ frame

    def observe(self, images: Sequence[np.ndarray], masks: Sequence[np.ndarray] | None = None,
                person=None) -> Observation:
        """Images of one frame (one uint8 BGR or grey image per camera, full size or
        already at the working size) -> ``Observation`` at ``scale``. masks: per-camera foreground masks (non-zero =
        foreground; > 127 after resizing counts) used instead of background subtraction.
        person: the frame's learned evidence (``swarmcap.vision.person_evidence.PersonFrame``
        at the working scale): with ``evidence.masks`` the person's masks make the
        silhouettes (fused with subtraction as ``evidence.fusion`` says; views where the
        person was not found keep the subtraction), with ``evidence.keypoints`` the
        landmarks become the observation's keypoints."""
        cams = self.cameras
        if len(images) != len(cams):
            raise ValueError(f"got {len(images)} images for {len(cams)} cameras ({', '.join(cams.names)})")
        imgs = [_check_image(im, cam, "image", small) for im, cam, small in zip(images, cams, self.scaled)]
        if masks is not None:
            if len(masks) != len(cams):
                raise ValueError(f"got {len(masks)} masks for {len(cams)} cameras ({', '.join(cams.names)})")
            mks = [_check_image(m, cam, "mask") for m, cam in zip(masks, cams)]
            mks = [m if m.ndim == 2 else m[..., 0] for m in mks]
            mks = [np.where(m > 0, 255, 0).astype(np.uint8) if m.max(initial=0) < 128 else m for m in mks]
        elif not self.has_backgrounds and not (person is not None and self.evidence.masks):
            raise ValueError("no masks given and no background plates to subtract: pass masks= or backgrounds= "
                             "(or learned person masks)")
        else:
            mks = [None] * len(cams)
        w, h = self.scaled[0].size
        sizes = {c.size for c in self.scaled}
        if len(sizes) != 1:
            raise ValueError(f"all cameras must have the same size at scale {self.scale}, got {sorted(sizes)}")
        sil = np.empty((len(cams), h, w), np.uint8)
        dist = np.empty((len(cams), h, w), np.float32)
        people = [None] * len(cams)
        if person is not None and masks is None and self.evidence.masks:
            if len(person.views) != len(cams):
                raise ValueError(f"person evidence has {len(person.views)} views for {len(cams)} cameras")
            people = []
            for cam, pv in zip(self.scaled, person.views):
                if pv.ok and pv.mask.shape != (cam.size[1], cam.size[0]):
                    raise ValueError(f"camera {cam.name!r}: person mask is {pv.mask.shape}, the working size is "
                                     f"{cam.size[0]}x{cam.size[1]}")
                people.append(pv.mask if pv.ok else None)
        jobs = range(len(cams))
        if self._pool is None:
            for k in jobs:
                self._one(k, imgs[k], mks[k], sil[k], dist[k], people[k])
        else:
            for f in [self._pool.submit(self._one, k, imgs[k], mks[k], sil[k], dist[k], people[k]) for k in jobs]:
                f.result()
        if self.always is not None and masks is None:
            for k in jobs:
                if people[k] is None:      # a learned mask knows where the person is: no guesses added
                    sil[k] |= self.always[k]
        kp = w = None
        if person is not None and self.evidence.keypoints:
            kp, w = person.keypoints, person.keypoint_weight
        return Observation(silhouette=sil, silhouette_bits=pack_bits_fast(sil),
                           silhouette_area=np.count_nonzero(sil.reshape(len(cams), -1), axis=1).astype(np.int64),
                           edge_distance=dist, cameras=self.scaled, scale=self.scale, keypoints=kp,
                           keypoint_weight=w)


def pack_bits_fast(sil: np.ndarray) -> np.ndarray:
    """Silhouettes ``(V, H, W)`` uint8 0/1 -> ``(V, ceil(W/32), H)`` uint32, exactly as
    ``swarmcap.vision.observation.pack_bits`` (bit j of word w in row y is pixel 32 w + j)."""
    v, h, w = sil.shape
    words = (w + 31) // 32
    if w != words * 32:
        padded = np.zeros((v, h, words * 32), np.uint8)
        padded[:, :, :w] = sil
    else:
        padded = sil
    packed = np.packbits(padded, axis=-1, bitorder="little")          # (V, H, words * 4) bytes
    as_u32 = packed.view("<u4")                                      # (V, H, words)
    return np.ascontiguousarray(as_u32.transpose(0, 2, 1)).astype(np.uint32, copy=False)
