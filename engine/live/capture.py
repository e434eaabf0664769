"""One camera's capture thread, keeping only its newest frame and the time it arrived.

A source is a device (``/dev/video0``, or its index ``0``) or a video file, opened by
OpenCV, or a stream (``rtsp://``, ``http://`` MJPEG, ...), opened by PyAV (see
``stream_reader``). A file is played at its own frame rate (for tests and demos) and
ends at its end. A stream that fails is reopened every ``reconnect_s`` until ``stop()``;
a device or file that fails ends.

Each frame is resized in this thread to the tracker's working size (area averaging), so
the tracking thread gets small images (an MJPEG stream is decoded near that size already,
see ``stream_reader``); ``latest()`` gives the newest ``Frame``, and a
frame replaced before anyone took it is a dropped frame (``received - used``).
"""
from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from .stream_reader import StreamReader

log = logging.getLogger(__name__)

#: FFmpeg open and read timeouts (ms): a silent stream wakes the thread up this often
OPEN_TIMEOUT_MS = 5000
READ_TIMEOUT_MS = 3000
#: a frame whose size differs from the calibration's by more than this share of its
#: aspect ratio is refused (a downscaled stream of the same camera is accepted)
ASPECT_TOLERANCE = 0.02
STREAM_PREFIXES = ("rtsp://", "rtsps://", "rtmp://", "http://", "https://", "udp://", "tcp://", "srt://")

#: frame rates (Hz) a rate measured from arrivals is taken as, when within RATE_TOLERANCE
STANDARD_RATES = (10.0, 12.0, 15.0, 20.0, 24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 90.0, 100.0, 120.0)
RATE_TOLERANCE = 0.03

#: states of a capture
OPENING, LIVE, LOST, ENDED = "opening", "live", "lost", "ended"


@dataclass(frozen=True)
class Frame:
    """One captured frame: ``image (H, W, 3)`` uint8 BGR at the working size, ``time`` the
    ``time.monotonic()`` seconds at which it arrived, ``seq`` its number (1, 2, ...)."""

    image: np.ndarray
    time: float
    seq: int


def source_kind(source: str) -> str:
    """"device", "stream" or "file" for a source string (see the module docstring)."""
    s = str(source).strip()
    if s.isdigit() or s.startswith("/dev/video"):
        return "device"
    if s.lower().startswith(STREAM_PREFIXES):
        return "stream"
    return "file"


def open_capture(source: str, work_size: tuple[int, int] | None = None):
    """``source`` opened (not checked for being open): a stream by PyAV (``StreamReader``,
    which opens streams in parallel and decodes MJPEG near ``work_size`` ``(W, H)``), a
    device or file by ``cv2.VideoCapture``."""
    kind = source_kind(source)
    if kind == "device":
        return cv2.VideoCapture(int(source) if source.isdigit() else source)
    if kind == "stream":
        return StreamReader(source, OPEN_TIMEOUT_MS / 1e3, READ_TIMEOUT_MS / 1e3, work_size)
    params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, OPEN_TIMEOUT_MS, cv2.CAP_PROP_READ_TIMEOUT_MSEC, READ_TIMEOUT_MS,
              cv2.CAP_PROP_N_THREADS, 1]
    return cv2.VideoCapture(source, cv2.CAP_FFMPEG, params)


class CameraCapture:
    """The capture thread of one camera.

    name: the calibration's camera name; source: see the module docstring; size: the
    camera's full size ``(W, H)`` px (calibration); work_size: ``(W, H)`` the frames are
    resized to; reconnect_s: wait before reopening a failed stream.
    """

    def __init__(self, name: str, source: str, size: tuple[int, int], work_size: tuple[int, int],
                 reconnect_s: float = 1.0, clock=time.monotonic):
        self.name, self.source, self.kind = name, str(source), source_kind(source)
        if self.kind == "file" and not os.path.exists(self.source):
            raise ValueError(f"camera {name}: {self.source} is neither a device, a stream URL nor an existing file")
        self.size, self.work_size = tuple(size), tuple(work_size)
        self.reconnect_s = float(reconnect_s)
        self.clock = clock
        self.fps: float | None = None        # as the source reports it
        self.state = OPENING
        self.error = ""
        self.received = 0
        self.opens = 0
        self._latest: Frame | None = None
        self.listeners: list[threading.Event] = []      # set at every new frame
        self._cond = threading.Condition()
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"capture-{name}", daemon=True)

    # ------------------------------------------------------------ consumer side
    def start(self) -> "CameraCapture":
        self._thread.start()
        return self

    def latest(self) -> Frame | None:
        """The newest frame, or None before the first."""
        with self._cond:
            return self._latest

    def wait_newer(self, seq: int, deadline: float) -> Frame | None:
        """The newest frame once its ``seq`` exceeds ``seq``, waiting until ``deadline``
        (``clock`` seconds) at most; None if none came."""
        with self._cond:
            while (self._latest is None or self._latest.seq <= seq) and not self._halt.is_set():
                left = deadline - self.clock()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.05))
            return self._latest if self._latest is not None and self._latest.seq > seq else None

    def stop(self, timeout: float = 2.0) -> None:
        self._halt.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)

    # ------------------------------------------------------------ capture thread
    def _publish(self, image: np.ndarray, t: float) -> None:
        with self._cond:
            self.received += 1
            self._latest = Frame(image, t, self.received)
            self._cond.notify_all()
        for event in self.listeners:
            event.set()

    def _resized(self, img: np.ndarray) -> np.ndarray | None:
        h, w = img.shape[:2]
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        W, H = self.size
        if abs((w / h) / (W / H) - 1.0) > ASPECT_TOLERANCE:
            self.error = (f"camera {self.name}: {self.source} gives {w}x{h} frames, the calibration says {W}x{H} "
                          f"(not the same camera, or cropped)")
            return None
        if (w, h) == self.work_size:
            return np.ascontiguousarray(img)
        return cv2.resize(img, self.work_size, interpolation=cv2.INTER_AREA)

    def _run(self) -> None:
        while not self._halt.is_set():
            cap = open_capture(self.source, self.work_size)
            if not cap.isOpened():
                cap.release()
                why = getattr(cap, "error", "") or f"cannot open {self.source}"
                self.state, self.error = LOST, f"camera {self.name}: {why}"
                if self.kind != "stream":      # a device or file that will not open: ended
                    self.state = ENDED
                    log.warning("%s", self.error)
                    return
                self._halt.wait(self.reconnect_s)
                continue
            self.opens += 1
            fps = cap.get(cv2.CAP_PROP_FPS)
            self.fps = float(fps) if fps and np.isfinite(fps) and 0 < fps < 1000 else None
            ended = self._read_all(cap)
            cap.release()
            if ended or self.kind != "stream":
                self.state = ENDED
                return
            self.state = LOST
            log.warning("camera %s: %s stopped delivering; reopening", self.name, self.source)
            self._halt.wait(self.reconnect_s)

    def _read_all(self, cap: cv2.VideoCapture) -> bool:
        """Read until the source fails (False) or a file ends or a bad size (True)."""
        paced = self.kind == "file"
        period = 1.0 / (self.fps or 25.0)
        t0, k = None, 0
        while not self._halt.is_set():
            ok, img = cap.read()
            if not ok or img is None:
                return paced
            if paced:
                # a file is played at its own rate: frame k is shown at t0 + k / fps
                now = self.clock()
                t0 = now if t0 is None else t0
                due = t0 + k * period
                if due > now:
                    self._halt.wait(due - now)
                k += 1
            t = self.clock()
            small = self._resized(img)
            if small is None:
                log.warning("%s", self.error)
                return True
            self.state = LIVE
            self._publish(small, t)
        return True


def arrival_rate(captures, first: Sequence["Frame | None"]) -> float | None:
    """The cameras' frame rate (Hz) from their frames since ``first`` (each camera's newest
    frame then): frames between the two newest over the time between their arrivals, the
    median over the cameras, taken as the nearest of ``STANDARD_RATES`` when within
    ``RATE_TOLERANCE`` of it; None when no camera had two frames."""
    rates = []
    for c, f0 in zip(captures, first):
        f1 = c.latest()
        if f0 is not None and f1 is not None and f1.seq - f0.seq >= 2 and f1.time > f0.time:
            rates.append((f1.seq - f0.seq) / (f1.time - f0.time))
    if not rates:
        return None
    rate = float(np.median(rates))
    near = min(STANDARD_RATES, key=lambda r: abs(r - rate))
    return near if abs(near - rate) <= RATE_TOLERANCE * near else round(rate, 2)
