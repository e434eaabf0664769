"""Frames read and observed ahead of the optimiser, in threads, through a bounded queue.

``FrameFeed(take, preprocessor, start, stop)`` starts a thread that, for each frame in
``start..stop-1``, reads the views (one thread per camera, at the preprocessor's
working scale where the format allows it: JPEG through libjpeg's scaled IDCT, videos
through FFmpeg), turns them into an ``Observation`` (``observe``: by default
``Preprocessor.observe``, whose views run in its own threads; ``Tracker.observe`` adds
the person's learned evidence) and puts it on a queue of at most ``depth`` frames.
Iterating the feed yields ``FedFrame`` in frame order. Decoders, OpenCV and the OpenCL
queue release the GIL, so on a machine with spare cores this work overlaps the
optimisation of the frame before; when the optimiser is faster than reading, it waits
on the queue.

An error in the thread (an unreadable frame, say) is raised in the consumer when it
reaches that frame. ``close()`` (or leaving a ``with`` block) stops the thread.
"""
from __future__ import annotations

import queue
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from ..vision.observation import Observation


@dataclass(frozen=True)
class FedFrame:
    """One frame ready for the optimiser: its index, ``Observation`` and the wall
    milliseconds its reading (all views, in parallel) and observation took."""

    index: int
    observation: Observation
    read_ms: float
    observation_ms: float


class _Failed:
    def __init__(self, exc: BaseException):
        self.exc = exc


_END = object()


def read_frame(take, i: int, scale: float | None, pool: ThreadPoolExecutor | None = None):
    """``(images, masks)`` of frame ``i``, the views read in ``pool`` (one task per camera)."""
    n = len(take.cameras)
    if pool is None:
        images = take.images(i, scale=scale)
    else:
        futures = [pool.submit(take.image, k, i, scale) for k in range(n)]
        images = [f.result() for f in futures]
    return images, take.masks(i)


class FrameFeed:
    """Observations of frames ``start..stop-1`` of ``take``, prepared ahead (see the module docstring).

    depth: frames kept ready (at least 1); read_threads: threads reading views
    (default one per camera; 1 reads them in turn).
    """

    def __init__(self, take, preprocessor, start: int, stop: int, depth: int = 2, read_threads: int | None = None,
                 observe=None):
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self.take = take
        self.preprocessor = preprocessor
        self.observe = observe if observe is not None else _plain(preprocessor)
        self.start, self.stop = int(start), int(stop)
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._halt = threading.Event()
        threads = len(take.cameras) if read_threads is None else int(read_threads)
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="read") if threads > 1 else None
        self._thread = threading.Thread(target=self._run, name="frame-feed", daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._halt.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        scale = self.preprocessor.scale
        try:
            for i in range(self.start, self.stop):
                if self._halt.is_set():
                    return
                t0 = time.perf_counter()
                images, masks = read_frame(self.take, i, scale, self._pool)
                t1 = time.perf_counter()
                obs = self.observe(images, masks, frame=i, halt=self._halt)
                if obs is None:
                    return
                t2 = time.perf_counter()
                if not self._put(FedFrame(i, obs, (t1 - t0) * 1e3, (t2 - t1) * 1e3)):
                    return
            self._put(_END)
        except BaseException as exc:  # handed to the consumer, raised there
            self._put(_Failed(exc))

    def __iter__(self):
        try:
            while True:
                item = self._queue.get()
                if item is _END:
                    return
                if isinstance(item, _Failed):
                    raise item.exc
                yield item
        finally:
            self.close()

    def close(self) -> None:
        """Stop the thread (frames not yet taken are dropped) and release the readers."""
        self._halt.set()
        while self._thread.is_alive():
            try:
                self._queue.get(timeout=0.05)
            except queue.Empty:
                pass
        self._thread.join()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self) -> "FrameFeed":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _plain(preprocessor):
    """``observe(images, masks, frame, halt)`` of a bare preprocessor (no learned evidence)."""
    return lambda images, masks, frame=None, halt=None: preprocessor.observe(images, masks)


def serial_frames(take, preprocessor, start: int, stop: int, observe=None):
    """The same ``FedFrame`` sequence as ``FrameFeed``, read and observed in the caller's
    thread between frames (no overlap with the optimiser): the baseline."""
    scale = preprocessor.scale
    for i in range(start, stop):
        t0 = time.perf_counter()
        images, masks = read_frame(take, i, scale)
        t1 = time.perf_counter()
        obs = (observe or _plain(preprocessor))(images, masks, frame=i)
        t2 = time.perf_counter()
        yield FedFrame(i, obs, (t1 - t0) * 1e3, (t2 - t1) * 1e3)
