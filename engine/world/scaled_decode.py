"""Decoding frames at the working scale instead of decoding them whole and resizing.

JPEG's DCT can be decoded at 1/2, 1/4 or 1/8 of the size directly (libjpeg's scaled IDCT,
``cv2.IMREAD_REDUCED_*``; FFmpeg's ``lowres`` for MJPEG and MPEG-4 part 2 video): a
1920 x 1080 JPEG takes about a quarter of the time at 1/4 (``bench.preprocess``).

The decoder's size is the full size divided by d and rounded up (``ceil``): its pixel j
covers the full image's pixels ``[d j, d j + d)``, the last one only partly where the size
is not a multiple of d. The tracker's working size is ``round(size x scale)``
(``Camera.scaled``, whose pixel grid at ``scale = 1/d`` is the decoder's). So the decoded
image is cut to ``round(size / d)`` (the partial last row or column dropped where rounding
drops it; no resampling at 1/2, 1/4, 1/8) and, at other scales, resized (area averaging)
from the smallest reduction that is still at least the working size.

``working_size(size, scale)`` is the working size ``(W, H)``; ``reduction(scale, size)`` and
``divisor_for(size, work_size)`` the divisor (1, 2, 4 or 8) to decode at; ``from_reduced(image, size, scale, d)`` a decoded image
brought to the working size; ``read_jpeg(path, size, scale, grey)`` one JPEG file at the
working size; ``to_size(image, size)`` an image resized to ``size`` unless it has it.
"""
from __future__ import annotations

import cv2
import numpy as np

#: divisor -> the libjpeg scaled-IDCT read flags (colour, grey); the EXIF orientation is
#: ignored, as the full-size read (``IMREAD_UNCHANGED``) ignores it
REDUCED_FLAGS = {d: (c | cv2.IMREAD_IGNORE_ORIENTATION, g | cv2.IMREAD_IGNORE_ORIENTATION) for d, c, g in (
    (2, cv2.IMREAD_REDUCED_COLOR_2, cv2.IMREAD_REDUCED_GRAYSCALE_2),
    (4, cv2.IMREAD_REDUCED_COLOR_4, cv2.IMREAD_REDUCED_GRAYSCALE_4),
    (8, cv2.IMREAD_REDUCED_COLOR_8, cv2.IMREAD_REDUCED_GRAYSCALE_8))}
#: divisor -> FFmpeg's ``lowres`` level
LOWRES = {2: 1, 4: 2, 8: 3}


def working_size(size: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(W, H)`` px of an image of ``size`` ``(W, H)`` at ``scale``, as ``Camera.scaled`` rounds it."""
    w, h = size
    return max(1, round(w * scale)), max(1, round(h * scale))


def divisor_for(size: tuple[int, int], work: tuple[int, int]) -> int:
    """The largest d of 2, 4, 8 whose decoded size ``round(size / d)`` is at least ``work``
    ``(W, H)`` in both sides, or 1."""
    for d in (8, 4, 2):
        if round(size[0] / d) >= work[0] and round(size[1] / d) >= work[1]:
            return d
    return 1


def reduction(scale: float | None, size: tuple[int, int] | None = None) -> int:
    """The divisor (1, 2, 4 or 8) to decode at for ``scale``: the largest d with ``1/d >= scale``
    (1 for no scale or one of 1 or more); with ``size`` ``(W, H)`` given, the one whose
    decoded size covers ``working_size(size, scale)`` (``divisor_for``)."""
    if scale is None or not 0.0 < scale < 1.0:
        return 1
    if size is not None:
        return divisor_for(size, working_size(size, scale))
    return next((d for d in (8, 4, 2) if 1.0 / d >= scale - 1e-9), 1)


def to_size(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` at ``size`` ``(W, H)``: as it is when it has that size, else resized (area
    averaging; linear where it grows)."""
    h, w = image.shape[:2]
    if (w, h) == tuple(size):
        return image
    grow = size[0] > w or size[1] > h
    return cv2.resize(image, tuple(size), interpolation=cv2.INTER_LINEAR if grow else cv2.INTER_AREA)


def reduced_size(size: tuple[int, int], d: int) -> tuple[int, int]:
    """``(W, H)`` a decoder gives at 1/``d`` for an image of ``size`` ``(W, H)``: ``ceil(size / d)``."""
    return -(-size[0] // d), -(-size[1] // d)


def from_reduced(image: np.ndarray, size: tuple[int, int], scale: float, d: int) -> np.ndarray:
    """An image of full size ``size`` ``(W, H)`` decoded at 1/``d`` (``reduced_size``) brought
    to ``working_size(size, scale)``: cut to ``round(size / d)``, then resized where the
    scale is not 1/``d``. ValueError when the image is not of the reduced size (an image of
    another size than ``size`` was decoded)."""
    got, want = (image.shape[1], image.shape[0]), reduced_size(size, d)
    if got != want:
        raise ValueError(f"decoded {got[0]}x{got[1]} at 1/{d}, where a {size[0]}x{size[1]} image gives "
                         f"{want[0]}x{want[1]}: the image is not {size[0]}x{size[1]}")
    w, h = max(1, round(size[0] / d)), max(1, round(size[1] / d))
    return to_size(image[:h, :w], working_size(size, scale))


def jpeg_header(data: bytes) -> tuple[int, int, int] | None:
    """``(width, height, components)`` from a JPEG's frame header (SOF marker) in ``data``
    (the file's first bytes), or None when none is found there."""
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:                       # fill byte
            i += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # markers without a length
            i += 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h = int.from_bytes(data[i + 5:i + 7], "big")
            w = int.from_bytes(data[i + 7:i + 9], "big")
            return w, h, data[i + 9]
        if marker == 0xDA:                        # start of scan before any frame header
            return None
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


def read_jpeg(path, size: tuple[int, int], scale: float, grey: bool) -> np.ndarray | None:
    """The JPEG file at ``path`` (full size ``size`` ``(W, H)``) decoded at the reduction that
    ``scale`` allows and resized to ``working_size(size, scale)`` where that differs; uint8
    BGR ``(h, w, 3)`` or, for a one-component JPEG (``grey``), ``(h, w)``. None if unreadable;
    ValueError if it is not of ``size``."""
    d = reduction(scale, size)
    flags = REDUCED_FLAGS[d][1 if grey else 0] if d > 1 else (
        cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR) | cv2.IMREAD_IGNORE_ORIENTATION
    img = cv2.imread(str(path), flags)
    if img is None:
        return None
    return from_reduced(img, size, scale, d)
