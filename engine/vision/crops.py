"""Square, rotated crops of one person, and the affine maps between an image and a crop.

A ``Crop`` lives in the pixels of the image it is cut from: ``centre`` (2,) px, ``size`` px
(the side of the square) and ``angle`` (radians). ``angle`` is the rotation that turns the
mid-hip -> mid-shoulder direction upright: the crop's content is the image rotated by
``angle`` counter-clockwise (as displayed) about ``centre`` (OpenCV's
``getRotationMatrix2D`` convention), so a person leaning to the right of the image gets a
positive angle. BlazePose expects that upright crop, centred on the mid-hip.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

#: The side of the square crops BlazePose reads (px).
CROP_SIDE = 256

#: Side of the crop as a multiple of the mid-hip to mid-shoulder distance. MediaPipe's own
#: rule is about 2 x 2.5 x that distance. Tuned on frames 0-49 of the Pose2Sim balancing trial
#: at 1/4 scale (bench.person, factors 3.5 to 6.0): 5.5 is the smallest with every reference
#: joint inside the crop and no view lost to low presence (at 5.0 one view of 200 is).
TORSO_FACTOR = 5.5

#: Margin around a box (hull or selfie mask) in ``Crop.from_box``, as MediaPipe's detector ROI (x1.25).
BOX_MARGIN = 1.25


def _points(points, name: str) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) pixels, got {np.shape(points)}")
    return arr


@dataclass(frozen=True, eq=False)
class Crop:
    """One square crop: ``centre`` (2,) px, ``angle`` radians, ``size`` px, in the pixels
    of the image it is cut from."""

    centre: np.ndarray
    angle: float
    size: float

    def __post_init__(self) -> None:
        c = np.asarray(self.centre, dtype=np.float64)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"Crop centre must be 2 finite pixels (x, y), got shape {np.shape(self.centre)}: {self.centre!r}")
        if not (math.isfinite(self.angle)):
            raise ValueError(f"Crop angle must be finite radians, got {self.angle!r}")
        if not (math.isfinite(self.size) and self.size > 1.0):
            raise ValueError(f"Crop size must be a finite side over 1 px, got {self.size!r}")
        c.setflags(write=False)
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "angle", float(self.angle))
        object.__setattr__(self, "size", float(self.size))

    def __repr__(self) -> str:
        return (f"Crop(centre=({self.centre[0]:.1f}, {self.centre[1]:.1f}), "
                f"angle={math.degrees(self.angle):.1f} deg, size={self.size:.1f})")

    # ---- construction
    @classmethod
    def from_joints(cls, hips, shoulders, factor: float = TORSO_FACTOR) -> "Crop":
        """MediaPipe's rule: centre on the mid-hip, rotate mid-hip -> mid-shoulder upright,
        side ``factor`` x the hip-to-shoulder distance. ``hips``, ``shoulders``: (2, 2) px
        (two joints each, any order of left/right)."""
        hips, shoulders = _points(hips, "hips"), _points(shoulders, "shoulders")
        if hips.shape != (2, 2) or shoulders.shape != (2, 2):
            raise ValueError(f"hips and shoulders must each be (2, 2) px, got {hips.shape} and {shoulders.shape}")
        if not (np.all(np.isfinite(hips)) and np.all(np.isfinite(shoulders))):
            raise ValueError("hips and shoulders must be finite pixels")
        h, s = hips.mean(axis=0), shoulders.mean(axis=0)
        d = s - h
        length = float(np.hypot(*d))
        if length < 1.0:
            raise ValueError(f"mid-hip and mid-shoulder are {length:.2f} px apart: no torso to size a crop by")
        angle = math.pi / 2 - math.atan2(-d[1], d[0])
        angle = math.atan2(math.sin(angle), math.cos(angle))
        return cls(centre=h, angle=angle, size=factor * length)

    @classmethod
    def from_box(cls, x0: float, y0: float, x1: float, y1: float, margin: float = BOX_MARGIN) -> "Crop":
        """An upright crop around a box (px, e.g. of a hull or a selfie mask): the box's centre,
        side ``margin`` x its longer side."""
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"box must have x1 > x0 and y1 > y0, got ({x0}, {y0}, {x1}, {y1})")
        return cls(centre=np.array([(x0 + x1) / 2, (y0 + y1) / 2]), angle=0.0, size=margin * max(x1 - x0, y1 - y0))

    def scaled(self, factor: float) -> "Crop":
        """The same crop in an image resized by ``factor`` (pixel centres kept: x' = (x + 0.5) f - 0.5)."""
        return Crop(centre=(self.centre + 0.5) * factor - 0.5, angle=self.angle, size=self.size * factor)

    # ---- maps
    def to_crop_matrix(self, side: int = CROP_SIDE) -> np.ndarray:
        """(2, 3) affine from image px to crop px (the crop is ``side`` x ``side``)."""
        # cv2.getRotationMatrix2D's convention, in float64 (it takes the centre as float32)
        k = side / self.size
        a, b = k * math.cos(self.angle), k * math.sin(self.angle)
        cx, cy = self.centre
        mid = (side - 1) / 2.0
        return np.array([[a, b, mid - a * cx - b * cy], [-b, a, mid + b * cx - a * cy]])

    def to_image_matrix(self, side: int = CROP_SIDE) -> np.ndarray:
        """(2, 3) affine from crop px back to image px."""
        return cv2.invertAffineTransform(self.to_crop_matrix(side))

    def image_to_crop(self, points, side: int = CROP_SIDE) -> np.ndarray:
        """``points`` (N, 2) image px -> (N, 2) crop px."""
        p = _points(points, "points")
        m = self.to_crop_matrix(side)
        return p @ m[:, :2].T + m[:, 2]

    def crop_to_image(self, points, side: int = CROP_SIDE) -> np.ndarray:
        """``points`` (N, 2) crop px -> (N, 2) image px."""
        p = _points(points, "points")
        m = self.to_image_matrix(side)
        return p @ m[:, :2].T + m[:, 2]

    def corners(self) -> np.ndarray:
        """(4, 2) image px: the square's corners (top-left, top-right, bottom-right, bottom-left of the crop)."""
        s = CROP_SIDE
        return self.crop_to_image(np.array([[-0.5, -0.5], [s - 0.5, -0.5], [s - 0.5, s - 0.5], [-0.5, s - 0.5]]))

    def fraction_inside(self, shape) -> float:
        """Fraction of the crop's area inside an image of ``shape`` (H, W[, C])."""
        h, w = int(shape[0]), int(shape[1])
        frame = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]], np.float32)
        area, _ = cv2.intersectConvexConvex(self.corners().astype(np.float32), frame)
        return float(max(area, 0.0)) / (self.size * self.size)

    def cut(self, image: np.ndarray, side: int = CROP_SIDE, out: np.ndarray | None = None) -> np.ndarray:
        """The crop of ``image`` (H, W, C) as ``side`` x ``side`` (black outside the image);
        written into ``out`` when given (``(side, side, C)``, same dtype)."""
        shape = (side, side) + image.shape[2:]
        if out is not None and (out.shape != shape or out.dtype != image.dtype):
            raise ValueError(f"out must be {shape} {image.dtype}, got {out.shape} {out.dtype}")
        return cv2.warpAffine(image, self.to_crop_matrix(side), (side, side), dst=out, flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def paste(self, crop_image: np.ndarray, shape, out: np.ndarray | None = None) -> np.ndarray:
        """``crop_image`` (side, side) float mapped back onto an image of ``shape`` (H, W): 0 outside the crop."""
        side = crop_image.shape[0]
        h, w = int(shape[0]), int(shape[1])
        return cv2.warpAffine(crop_image, self.to_image_matrix(side), (w, h), dst=out, flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)
