"""A take's views played at the take's frame rate by one clock: the base of the loopback
servers (``mjpeg_server``, ``rtsp_server``) that tests, ``bench.live`` and demos point
``swarmcap live`` at.

One clock drives all cameras, as genlocked lab cameras are: tick k shows frame
``k mod frame_count`` in every stream (the take loops, or with ``bounce`` plays forwards
then backwards, so that the motion has no jump); with ``lead_in_s``, the take's
empty-scene plates are shown first for that long, as when the cameras start before the
subject walks in. ``stall(camera, seconds)`` stops one stream's frames for a while (its
connection stays open), as a camera that hangs does.
"""
from __future__ import annotations

import threading
import time

import cv2

JPEG_QUALITY = 90


def frame_shown(k: int, count: int, bounce: bool = False) -> int:
    """The take's frame at the k-th tick after the lead-in: looped, or forwards then backwards."""
    if not bounce or count < 2:
        return k % count
    i = k % (2 * count - 2)
    return i if i < count else 2 * count - 2 - i


class PlayedTake:
    """See the module docstring. images: ``images[k][i]`` the JPEG bytes of camera k's frame
    i (``from_take`` encodes a take's views); names: the camera names; fps: frames per
    second. Subclasses serve the frames (``url``, ``_serve_threads``, ``_shutdown``)."""

    def __init__(self, images: list[list[bytes]], names: list[str], fps: float,
                 lead_in: list[bytes] | None = None, lead_in_s: float = 0.0, bounce: bool = False):
        self.images, self.names, self.fps = images, list(names), float(fps)
        self.lead_in = lead_in
        self.bounce = bool(bounce)
        self.lead_ticks = int(round(lead_in_s * self.fps)) if lead_in is not None else 0
        self.count = len(images[0])
        self.tick = -1
        self.t0: float | None = None         # time.monotonic() of tick 0
        self.sent = [0] * len(names)
        self._stall_until = [0.0] * len(names)
        self._cond = threading.Condition()
        self._halt = threading.Event()
        self.port = 0

    @classmethod
    def from_take(cls, take, frames: int | None = None, scale: float | None = None, lead_in_s: float = 0.0,
                  **kw):
        """A server of ``take``'s first ``frames`` frames (all by default), at ``scale`` of its
        size; ``lead_in_s``: its ``background/`` plates first for that long."""
        def jpeg(img):
            if scale is not None and scale != 1.0:
                img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            ok, data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            return data.tobytes()

        n = take.frame_count if frames is None else min(frames, take.frame_count)
        images = [[] for _ in take.cameras]
        for i in range(n):
            for k, img in enumerate(take.images(i)):
                images[k].append(jpeg(img))
        lead = None
        if lead_in_s > 0:
            if take.backgrounds() is None:
                raise ValueError(f"{take.path}: no background/ plates for a lead-in")
            lead = [jpeg(b) for b in take.backgrounds()]
        return cls(images, take.cameras.names, take.fps, lead_in=lead, lead_in_s=lead_in_s, **kw)

    def frame_at(self, tick: int) -> int:
        """The take's frame shown at ``tick`` (-1 during the lead-in)."""
        if tick < self.lead_ticks:
            return -1
        return frame_shown(tick - self.lead_ticks, self.count, self.bounce)

    def jpeg_at(self, cam: int, tick: int) -> bytes:
        """Camera ``cam``'s JPEG bytes at ``tick``."""
        i = self.frame_at(tick)
        return self.lead_in[cam] if i < 0 else self.images[cam][i]

    def url(self, name: str) -> str:
        raise NotImplementedError

    @property
    def urls(self) -> list[str]:
        return [self.url(n) for n in self.names]

    def start(self):
        self._threads = [*self._serve_threads(), threading.Thread(target=self._clock, name="take-clock", daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def stall(self, name: str, seconds: float) -> None:
        """Camera ``name`` sends nothing for ``seconds``."""
        self._stall_until[self.names.index(name)] = time.monotonic() + seconds

    def stalled(self, cam: int) -> bool:
        return time.monotonic() < self._stall_until[cam]

    def next_tick(self, last: int) -> int:
        """Wait for the tick after ``last``; returns it (or ``last`` once closed)."""
        with self._cond:
            while self.tick == last and not self._halt.is_set():
                self._cond.wait(0.5)
            return self.tick

    @property
    def closed(self) -> bool:
        return self._halt.is_set()

    def close(self) -> None:
        self._halt.set()
        with self._cond:
            self._cond.notify_all()
        self._shutdown()

    def _serve_threads(self) -> list[threading.Thread]:
        return []

    def _shutdown(self) -> None:
        pass

    def _clock(self) -> None:
        self.t0 = t0 = time.monotonic()
        k = 0
        while not self._halt.is_set():
            due = t0 + k / self.fps
            left = due - time.monotonic()
            if left > 0:
                self._halt.wait(left)
            with self._cond:
                self.tick = k
                self._cond.notify_all()
            k += 1
