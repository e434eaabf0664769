"""A network stream read with PyAV, behind the part of ``cv2.VideoCapture`` a capture uses.

OpenCV's FFmpeg back end opens one stream at a time (it holds a process-wide lock while
FFmpeg probes), and an H.264 stream's probe waits for a key frame, about 1.2 s for a
camera with a 1 s key-frame interval: four cameras opened through OpenCV deliver about
5 s after the start. PyAV releases the lock while it opens and decodes, so four streams
open together (about 1.2 s for all four).

The decoder runs on one thread, so that a frame leaves it as soon as its packets are in
(a threaded decoder holds back a frame per thread). Given the working size, an MJPEG (or
MPEG-4 part 2) stream is decoded at 1/2, 1/4 or 1/8 of its size by FFmpeg itself
(``lowres``, the largest that still covers the working size), a fraction of the cost of a
whole frame; the capture resizes what remains (``swarmcap.world.scaled_decode``). RTSP is read over TCP (interleaved),
which loses no packets and passes firewalls; almost every IP camera offers it.
"""
from __future__ import annotations

import logging

import av
import cv2
import numpy as np

from ..world.scaled_decode import LOWRES, divisor_for, from_reduced, reduced_size

log = logging.getLogger(__name__)


class StreamReader:
    """The stream at ``url``, opened now; ``isOpened()``, ``read()``, ``get(cv2.CAP_PROP_FPS)``
    and ``release()`` as ``cv2.VideoCapture``'s. open_timeout_s / read_timeout_s: seconds
    to wait for the stream's answer and for each packet. work_size: ``(W, H)`` the frames
    will be resized to (None: decoded whole); ``reduced_by``: the divisor the decoder
    decodes at (1: whole frames). ``error``: why it failed, if it did."""

    #: FFmpeg decoders that decode at 1/2, 1/4, 1/8 of the size themselves (``lowres``)
    LOWRES_CODECS = ("mjpeg", "mpeg4", "h263")

    def __init__(self, url: str, open_timeout_s: float, read_timeout_s: float,
                 work_size: tuple[int, int] | None = None):
        self.url, self.error = url, ""
        self.reduced_by, self.size = 1, (0, 0)
        self._container = None
        self._packets = None
        self._frames: list | None = None        # decoded, not yet read
        self._fps = 0.0
        self.corrupt = 0                        # packets the decoder refused (skipped, as OpenCV does)
        options = {"rtsp_transport": "tcp"} if url.lower().startswith(("rtsp://", "rtsps://")) else {}
        try:
            self._container = av.open(url, options=options, timeout=(open_timeout_s, read_timeout_s))
            if not self._container.streams.video:
                raise ValueError("no video in the stream")
            stream = self._container.streams.video[0]
            ctx = stream.codec_context
            ctx.thread_count = 1
            self.size = (int(ctx.width or 0), int(ctx.height or 0))
            if work_size is not None and ctx.name in self.LOWRES_CODECS and min(self.size) > 0:
                self.reduced_by = divisor_for(self.size, work_size)
                if self.reduced_by > 1:
                    ctx.options = {"lowres": str(LOWRES[self.reduced_by])}
            # only a rate the stream declares: for MJPEG over HTTP FFmpeg guesses 25 fps,
            # whatever the camera sends (the session measures the arrivals instead)
            rate = stream.average_rate
            self._fps = float(rate) if rate else 0.0
            self._packets = self._container.demux(stream)
            self._frames = []
        except (av.FFmpegError, OSError, ValueError) as exc:
            self.error = f"cannot open {url}: {exc}"
            self.release()

    def isOpened(self) -> bool:            # noqa: N802 -- cv2.VideoCapture's name
        return self._frames is not None

    def get(self, prop: int) -> float:
        """The frame rate the stream reports (Hz; 0 if none) for ``cv2.CAP_PROP_FPS``, else 0."""
        return self._fps if prop == cv2.CAP_PROP_FPS else 0.0

    def read(self) -> tuple[bool, np.ndarray | None]:
        """``(True, image (H, W, 3) uint8 BGR)``, or ``(False, None)`` once the stream fails or ends."""
        if self._frames is None:
            return False, None
        try:
            while not self._frames:
                packet = next(self._packets)
                try:
                    self._frames = packet.decode()
                except av.InvalidDataError:
                    self.corrupt += 1
            image = self._frames.pop(0).to_ndarray(format="bgr24")
            # the partial last row or column of an odd size dropped (a stream that changed its
            # size comes as it is: the capture checks it)
            if self.reduced_by > 1 and (image.shape[1], image.shape[0]) == reduced_size(self.size, self.reduced_by):
                image = from_reduced(image, self.size, 1.0 / self.reduced_by, self.reduced_by)
            return True, image
        except StopIteration:
            self.error = f"{self.url} ended"
        except (av.FFmpegError, OSError, ValueError) as exc:
            self.error = f"{self.url}: {exc}"
        return False, None

    def release(self) -> None:
        if self._container is not None:
            try:
                self._container.close()
            except (av.FFmpegError, OSError):
                pass
        self._container, self._packets, self._frames = None, None, None
