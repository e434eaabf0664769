"""Which evidence the fitness sees, and how a person's learned mask and background
subtraction make one silhouette.

``EvidenceConfig`` is the ``[evidence]`` table of ``tracker.toml``:

- ``kind``: ``"auto"`` (learned evidence, ``AUTO_LEARNED``, for recordings that bring no
  empty-scene plates or masks; background subtraction for those that do, such as the
  lab's takes), ``"background"`` (background subtraction alone, the paper's silhouettes),
  ``"masks"`` (the person's learned mask in the silhouette), ``"keypoints"`` (background
  silhouettes plus the landmark term f3), ``"all"`` (masks and keypoints);
- ``fusion``: how a view's learned mask ``m`` (soft, ``(H, W)`` in [0, 1]) and its
  background subtraction ``b`` (0/1) make the silhouette, where a plate exists:
  ``"restrict"``: ``b`` where ``m``, grown by ``grow_px``, allows (shadows, reflections
  and other people outside the person are dropped; what subtraction lost stays lost);
  ``"mask"``: ``m > threshold`` alone; ``"union"``: ``(b and grown m) or m > threshold``
  (also gives back dark legs on a dark floor that subtraction missed). Without a plate
  the mask alone is used. A view whose person is not found keeps ``b`` (or, without a
  plate, an empty silhouette);
- ``runtime``: what runs the person models: ``"auto"`` (LiteRT where ``ai-edge-litert``
  is installed, else OpenCV's DNN module), ``"litert"`` or ``"opencv"``
  (``swarmcap.vision.inference``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .inference import RUNTIMES

KINDS = ("auto", "background", "masks", "keypoints", "all")
#: What ``kind = "auto"`` becomes for a recording without plates or masks of its own (real
#: video, whose plates are learned from it); with plates or masks it is "background".
AUTO_LEARNED = "all"
FUSIONS = ("restrict", "mask", "union")


@dataclass(frozen=True)
class EvidenceConfig:
    """The ``[evidence]`` settings (see the module docstring).

    threshold: a mask pixel is the person's where its probability exceeds this;
    grow_px: the mask grown by this radius (pixels of a 1920-px long side) where it
    restricts background subtraction; min_presence: a view's person counts only where
    the landmark model's presence exceeds this; min_visibility: landmarks less visible
    than this get no weight in f3; w3: the exponent of f3 when keypoints are used;
    disagree: when the model's agreement with the landmarks (f3's per-view term, averaged
    over the views) falls under this, the pose fitted to the frame's triangulated
    landmarks is tried (and taken when it fits better); refresh: each view runs the person
    models every ``refresh`` frames, staggered (1: every frame), and keeps its last result
    in between, its landmarks weighted by ``held_weight``; runtime: what runs the person
    models (``RUNTIMES``).
    """

    kind: str = "auto"
    fusion: str = "restrict"
    threshold: float = 0.5
    grow_px: float = 24.0
    min_presence: float = 0.5
    min_visibility: float = 0.5
    w3: float = 1.0
    disagree: float = 0.2
    refresh: int = 1
    held_weight: float = 0.5
    runtime: str = "auto"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"evidence.kind must be one of {KINDS}, got {self.kind!r}")
        if self.runtime not in RUNTIMES:
            raise ValueError(f"evidence.runtime must be one of {RUNTIMES}, got {self.runtime!r}")
        if self.fusion not in FUSIONS:
            raise ValueError(f"evidence.fusion must be one of {FUSIONS}, got {self.fusion!r}")
        for name in ("threshold", "min_presence", "min_visibility", "disagree"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v < 1.0):
                raise ValueError(f"evidence.{name} must lie in [0, 1), got {v!r}")
        if not (isinstance(self.grow_px, (int, float)) and math.isfinite(self.grow_px) and self.grow_px >= 0):
            raise ValueError(f"evidence.grow_px must be >= 0 pixels, got {self.grow_px!r}")
        if not (isinstance(self.refresh, int) and 1 <= self.refresh <= 8):
            raise ValueError(f"evidence.refresh must be an integer in [1, 8] frames, got {self.refresh!r}")
        if not (isinstance(self.held_weight, (int, float)) and 0.0 <= self.held_weight <= 1.0):
            raise ValueError(f"evidence.held_weight must lie in [0, 1], got {self.held_weight!r}")
        if not (isinstance(self.w3, (int, float)) and math.isfinite(self.w3) and self.w3 >= 0):
            raise ValueError(f"evidence.w3 must be a finite number >= 0, got {self.w3!r}")

    def resolved(self, has_plates: bool) -> "EvidenceConfig":
        """This config with ``"auto"`` made concrete for a recording with or without plates."""
        if self.kind != "auto":
            return self
        from dataclasses import replace

        return replace(self, kind="background" if has_plates else AUTO_LEARNED)

    @property
    def masks(self) -> bool:
        """Whether learned masks go into the silhouettes."""
        return self.kind in ("masks", "all")

    @property
    def keypoints(self) -> bool:
        """Whether landmarks go into the fitness (f3)."""
        return self.kind in ("keypoints", "all")

    @property
    def learned(self) -> bool:
        """Whether the person models run at all (``"auto"`` only once ``resolved``)."""
        return self.masks or self.keypoints


def grow_kernel(config: EvidenceConfig, long_side: int) -> np.ndarray | None:
    """The disc that grows masks by ``grow_px`` (of a 1920-px long side) at a working size
    whose longer side is ``long_side`` pixels; None for no growth."""
    r = round(config.grow_px * long_side / 1920.0)
    if r < 1:
        return None
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def fuse(person: np.ndarray, subtracted: np.ndarray | None, config: EvidenceConfig,
         kernel: np.ndarray | None, out: np.ndarray) -> None:
    """Write into ``out`` ``(H, W)`` uint8 0/1 the silhouette of one view from the person's
    mask ``person`` ``(H, W)`` float in [0, 1] and the subtraction ``subtracted`` ``(H, W)``
    uint8 0/1 (None without a plate; it may be ``out`` itself), by ``config.fusion``."""
    if person.shape != out.shape:
        raise ValueError(f"person mask is {person.shape} but the view is {out.shape}")
    core = (person > config.threshold).astype(np.uint8)
    if subtracted is None or config.fusion == "mask":
        out[...] = core
        return
    if subtracted.shape != out.shape:
        raise ValueError(f"background subtraction is {subtracted.shape} but the view is {out.shape}")
    allowed = cv2.dilate(core, kernel) if kernel is not None else core
    cv2.bitwise_and(subtracted, allowed, dst=out)
    if config.fusion == "union":
        cv2.bitwise_or(out, core, dst=out)
