"""Where a take's frames come from: one source per camera, behind one protocol.

``FrameSource`` is what ``Take`` reads a camera's views and masks from: a folder of numbered
images (``ImageSource``; JPEGs decoded near the working size by libjpeg's scaled IDCT), a
video read by PyAV (``PyAVSource``; MJPEG and MPEG-4 part 2 decoded at 1/2 to 1/8 by
FFmpeg's ``lowres``) or, without PyAV, by OpenCV (``VideoSource``); the trial layouts pad
sources (``swarmcap.world.trials``) and a live start holds its frames in memory
(``swarmcap.live.start``), under the same protocol. Also here: the take's small files
(``read_meta``, ``optional_joints``) and ``TakeError``.
"""
from __future__ import annotations

import logging
import re
import tomllib
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from .joints_csv import JointTrack, read_joints_csv
from .scaled_decode import LOWRES, from_reduced, jpeg_header, read_jpeg, reduction, working_size

log = logging.getLogger(__name__)


class TakeError(ValueError):
    """A take folder is incomplete or inconsistent; the message names the file."""


@runtime_checkable
class FrameSource(Protocol):
    """One camera's frames, by index: ``len()`` frames; ``read(i, scale)`` the frame ``i``
    as uint8 ``(H, W[, 3])`` BGR, at ``scale`` of the camera's size where ``reduces(scale)``
    says the source decodes at that size itself (else whole, for the caller to resize);
    ``close()`` its files and decoders."""

    def __len__(self) -> int: ...

    def reduces(self, scale: float | None) -> bool: ...

    def read(self, i: int, scale: float | None = None) -> np.ndarray: ...

    def close(self) -> None: ...


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv")


def _frame_number(p: Path) -> int | None:
    m = re.search(r"(\d+)$", p.stem)
    return int(m.group(1)) if m else None


def index_images(folder: Path) -> dict[int, Path]:
    out: dict[int, Path] = {}
    for p in folder.iterdir():
        if p.suffix.lower() in IMAGE_SUFFIXES and (n := _frame_number(p)) is not None:
            out[n] = p
    return out


def _read_image(path: Path, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    img = cv2.imread(str(path), flags)
    if img is None:
        raise TakeError(f"{path}: unreadable image")
    return img


_JPEG_SUFFIXES = (".jpg", ".jpeg")


def _jpeg_header(path: Path) -> tuple[int, int, int] | None:
    """``(width, height, components)`` of a JPEG file (its SOF marker), None if not found."""
    with open(path, "rb") as fh:
        return jpeg_header(fh.read(65536))


class ImageSource:
    """Frames of one camera from numbered image files.

    JPEG files are decoded at a reduced ``scale`` by libjpeg's scaled IDCT and brought to
    the working size (``swarmcap.world.scaled_decode``); the first file's header gives the
    size and whether the camera is grey."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.files = index_images(folder)
        if not self.files:
            raise TakeError(f"{folder}: no numbered images")
        self.first = min(self.files)
        first = self.files[self.first]
        header = _jpeg_header(first) if first.suffix.lower() in _JPEG_SUFFIXES else None
        self.jpeg = header is not None
        self.size = header[:2] if header else None
        self._grey = bool(header) and header[2] == 1

    def __len__(self) -> int:
        return max(self.files) - self.first + 1

    def reduces(self, scale: float | None) -> bool:
        """Whether ``read(i, scale)`` decodes at ``scale`` itself (JPEG, any scale under 1)."""
        return self.jpeg and reduction(scale) > 1

    def read(self, i: int, scale: float | None = None) -> np.ndarray:
        path = self.files.get(self.first + i)
        if path is None:
            raise TakeError(f"{self.folder}: frame {i} is missing")
        if self.reduces(scale):
            try:
                img = read_jpeg(path, self.size, scale, self._grey)
            except ValueError as exc:
                raise TakeError(f"{path}: {exc}, as the first image {self.files[self.first].name} is") from None
            if img is None:
                raise TakeError(f"{path}: unreadable image")
            return img
        return _read_image(path)

    def close(self) -> None:
        pass


def _have_pyav() -> bool:
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


#: FFmpeg decoders that can decode at 1/2, 1/4, 1/8 of the size themselves ("lowres")
_LOWRES_CODECS = ("mjpeg", "mpeg4", "h263", "mpeg1video", "mpeg2video")


class PyAVSource:
    """Frames of one camera from a video file, decoded by PyAV (FFmpeg), in order.

    At a reduced scale each frame is scaled and converted to BGR by swscale in one pass
    (area averaging), which costs a fraction of converting the full frame. Decoders
    that can (MJPEG, MPEG-4 part 2, ...) decode at 1/2, 1/4 or 1/8 of the size
    themselves (FFmpeg's ``lowres``); H.264 and VP9 decode whole frames.
    One decoder thread: the cameras are decoded in parallel instead. Reading another
    frame than the next one reopens the file and decodes up to it.
    """

    def __init__(self, path: Path):
        import av

        self.path = path
        self._av = av
        try:
            with av.open(str(path)) as c:
                stream = c.streams.video[0]
                self.codec = stream.codec_context.name
                self.width, self.height = stream.codec_context.width, stream.codec_context.height
                count = stream.frames
                if not count and stream.duration and stream.average_rate:
                    count = int(round(float(stream.duration * stream.time_base * stream.average_rate)))
                rate = stream.average_rate or stream.guessed_rate
                self.fps = float(rate) if rate else 0.0
        except (av.error.FFmpegError, IndexError) as exc:
            raise TakeError(f"{path}: cannot open video ({exc})") from None
        self.size = (int(self.width), int(self.height))
        self._iter = None
        self._scale = None
        self._reduced_by = 1        # the divisor the open decoder decodes at (lowres)
        self.next = 0
        self.count = int(count or 0)
        if self.count <= 0:
            self.count = sum(1 for _ in self._frames(None))
        if self.count <= 0 or min(self.size) <= 0:
            raise TakeError(f"{path}: video reports {self.count} frames of {self.size[0]}x{self.size[1]}; "
                            "unreadable or empty")

    def _frames(self, scale: float | None):
        container = self._av.open(str(self.path))
        stream = container.streams.video[0]
        ctx = stream.codec_context
        ctx.thread_count = 1
        options = {}
        self._reduced_by = reduction(scale, self.size) if self.codec in _LOWRES_CODECS else 1
        if self._reduced_by > 1:
            options["lowres"] = str(LOWRES[self._reduced_by])
        # (H.264's deblocking filter is kept: skipping it saved a sixth of the decoding but
        # left block edges that differ from frame to frame; on the Pose2Sim trial the learned
        # plates and silhouettes degraded so far that the visual hull lost a third of the
        # person's height, 1020 mm against 1620 mm)
        ctx.options = options
        try:
            yield from container.decode(stream)
        finally:
            container.close()

    def __len__(self) -> int:
        return self.count

    def reduces(self, scale: float | None) -> bool:
        return scale is not None and scale < 1.0

    def read(self, i: int, scale: float | None = None) -> np.ndarray:
        scale = scale if self.reduces(scale) else None
        if self._iter is None or i < self.next or scale != self._scale:
            self.close()
            self._iter, self.next, self._scale = self._frames(scale), 0, scale
        try:
            while self.next <= i:
                frame = next(self._iter)
                self.next += 1
        except (StopIteration, self._av.error.FFmpegError) as exc:
            self.close()
            raise TakeError(f"{self.path}: frame {i} could not be decoded ({exc or 'end of file'})") from None
        if scale is not None:
            d = self._reduced_by
            if d > 1:              # decoded at 1/d (lowres): converted at that size, cut or resized
                try:
                    return from_reduced(frame.to_ndarray(format="bgr24"), self.size, scale, d)
                except ValueError as exc:
                    raise TakeError(f"{self.path}: frame {i}: {exc}, as the video's header says") from None
            w, h = working_size(self.size, scale)
            return frame.reformat(width=w, height=h, format="bgr24", interpolation="AREA").to_ndarray()
        return frame.to_ndarray(format="bgr24")

    def close(self) -> None:
        if self._iter is not None:
            self._iter.close()
            self._iter = None


class VideoSource:
    """Frames of one camera from a video file through OpenCV (used when PyAV is missing),
    streamed: read forwards (a jump back reopens the file), never loaded whole. ``fps``
    and ``size`` come from the file."""

    def __init__(self, path: Path):
        self.path = path
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise TakeError(f"{path}: cannot open video (unreadable, or a codec OpenCV's FFmpeg lacks)")
        self.count = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.size = (int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        if self.count <= 0 or min(self.size) <= 0:
            raise TakeError(f"{path}: video reports {self.count} frames of {self.size[0]}x{self.size[1]}; "
                            "unreadable or empty")
        self.next = 0

    def __len__(self) -> int:
        return self.count

    def reduces(self, scale: float | None) -> bool:
        return False

    def read(self, i: int, scale: float | None = None) -> np.ndarray:
        # decode forwards to frame i: OpenCV's seek (CAP_PROP_POS_FRAMES) lands on nearby
        # frames with some codecs (seen with VP9), and a resumed run must see the frames
        # an uninterrupted one saw
        if i < self.next or self.next < 0:
            self.cap.release()
            self.cap = cv2.VideoCapture(str(self.path))
            self.next = 0
        while self.next < i:
            if not self.cap.grab():
                lost, self.next = self.next, -1
                raise TakeError(f"{self.path}: frame {lost} could not be decoded")
            self.next += 1
        ok, img = self.cap.read()
        if not ok:
            self.next = -1
            raise TakeError(f"{self.path}: frame {i} could not be decoded")
        self.next = i + 1
        return img

    def close(self) -> None:
        pass


def video_source(path: Path):
    return PyAVSource(path) if _have_pyav() else VideoSource(path)


def read_meta(path: Path) -> dict:
    if not path.exists():
        return {}
    try:
        return tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise TakeError(f"{path}: unreadable meta.toml: {exc}") from None


def optional_joints(path: Path) -> JointTrack | None:
    return read_joints_csv(path) if path.exists() else None
