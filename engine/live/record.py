"""A live session's run folder, written as ``swarmcap track`` writes one, so that
``export``, ``report``, ``render`` and ``opensim`` work on it afterwards.

``--out`` holds ``poses.csv``, ``checkpoint.npz``, ``summary.json`` (its ``live`` object:
sources, settings and the figures), ``body.toml`` and ``start/`` (the learned plates)
through ``swarmcap.runs.whole_take.TrackRun``; ``live.csv`` with one row per tracked
frame (capture times, latency, views); and ``take/``, the tracked frames as a take at
the working size (``calibration.toml`` scaled to it, ``views/<camera>/NNNNNN.jpg``,
``background/`` the learned plates, ``meta.toml``), so that the session can be tracked
again from files. A view missing from a frame is recorded as its plate (an empty scene).
"""
from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from ..track.config import TrackerConfig
from ..track.tracker import FrameEstimate
from ..runs.whole_take import TrackResult, TrackRun
from ..runs.run_folder import BODY, CHECKPOINT, LIVE, POSES, REPORT, START, SUMMARY, update_summary
from ..world.atomic import write_bytes_atomic, write_text_atomic
from ..world.calibration import save_calibration
from ..world.cameras import CameraGroup
from ..world.pose import JOINT_NAMES, LAYOUT

#: seconds between checkpoints of a long session (each rewrites the files whole)
SAVE_EVERY_S = 10.0
LIVE_CSV_HEADER = "frame,time_s,latency_ms,spread_ms,step_ms,views,missing\n"
#: tracked frames queued for the view recorder before the tracking waits for it
RECORD_QUEUE = 250
JPEG_QUALITY = 92


class ViewRecorder:
    """``take/``: each tracked frame's working-size views written as ``views/<camera>/NNNNNN.jpg``
    in a thread; nothing is dropped (a full queue makes the caller wait)."""

    def __init__(self, folder: Path, cameras: CameraGroup, scale: float, fps: float, plates):
        self.folder = Path(folder)
        (self.folder / "views").mkdir(parents=True, exist_ok=True)
        (self.folder / "background").mkdir(exist_ok=True)
        self.scaled = cameras.scaled(scale)
        save_calibration(self.scaled, self.folder / "calibration.toml")
        write_text_atomic(self.folder / "meta.toml", f"fps = {float(fps)!r}\nlayout = \"swarmcap live\"\n")
        self.plates = [np.asarray(p) for p in plates]
        for cam, plate in zip(self.scaled, self.plates):
            ok, png = cv2.imencode(".png", plate)
            if ok:
                write_bytes_atomic(self.folder / "background" / f"{cam.name}.png", png.tobytes())
        self.dirs = [self.folder / "views" / cam.name for cam in self.scaled]
        for d in self.dirs:
            d.mkdir(exist_ok=True)
        self.frames = 0
        self._queue: queue.Queue = queue.Queue(maxsize=RECORD_QUEUE)
        self._thread = threading.Thread(target=self._run, name="live-record", daemon=True)
        self._thread.start()

    def add(self, images) -> None:
        """One frame's views (None where missing: its plate is written)."""
        self._queue.put([self.plates[k] if img is None else img for k, img in enumerate(images)])

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            for d, img in zip(self.dirs, item):
                path = d / f"{self.frames:06d}.jpg"
                if not cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]):
                    raise OSError(f"{path}: cannot write")
            self.frames += 1

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()


#: what a live session writes into its run folder
WRITTEN = (POSES, CHECKPOINT, SUMMARY, BODY, LIVE, REPORT, START, "take")


def clear_run_folder(out: Path, overwrite: bool) -> None:
    """Refuse a run folder that holds a run, or with ``overwrite`` remove what a session writes."""
    import shutil

    out = Path(out)
    held = [name for name in WRITTEN if (out / name).exists()]
    if not held:
        return
    if not overwrite:
        raise ValueError(f"{out}: holds a run already ({', '.join(held)}); use another --out, or --overwrite")
    for name in held:
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()


class LiveRecord:
    """The run folder of a live session (see the module docstring)."""

    def __init__(self, out: Path, cameras: CameraGroup, config: TrackerConfig, fps: float, settings: dict,
                 record_views: bool = True):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.cameras, self.config, self.fps = cameras, config, float(fps)
        self.settings = settings
        self.record_views = record_views
        self.recorder: ViewRecorder | None = None
        self.run: TrackRun | None = None
        self.cols: dict[str, list] = {k: [] for k in ("poses", "joints", "fitness", "observation_ms",
                                                       "optimisation_ms", "wall_ms", "recovery", "overlap",
                                                       "coverage", "agreement")}
        self.rows: list[str] = []
        self.start_report: dict | None = None
        self._last_save = time.monotonic()

    @property
    def frames(self) -> int:
        return len(self.cols["poses"])

    def begin(self, live_start, window_take) -> None:
        """A (re)learned start: its plates and body saved in ``start/`` and ``take/background``."""
        start = live_start.start
        self.start_report = live_start.report
        if self.run is None:
            window_take.path = self.out / "take"
            self.run = TrackRun(self.out, window_take, live_start.config, frames=None,
                                extra_settings={"live": self.settings}, save_every_s=SAVE_EVERY_S)
        self.config = live_start.config
        self.run.body = start.body
        self.run.save_start(start)
        if self.record_views and self.recorder is None and start.plates is not None:
            self.recorder = ViewRecorder(self.out / "take", self.cameras, self.config.scale, self.fps, start.plates)

    def add(self, est: FrameEstimate, images, t_group: float, latency_ms: float, spread_ms: float,
            step_ms: float, names: list[str], missing: list[str]) -> None:
        """One tracked frame: ``images`` the working-size views (None where missing)."""
        c, V = self.cols, len(self.cameras)
        c["poses"].append(est.pose)
        c["joints"].append(est.joints)
        c["fitness"].append(est.fitness)
        c["observation_ms"].append(est.observation_ms)
        c["optimisation_ms"].append(est.optimisation_ms)
        c["wall_ms"].append(step_ms)
        c["recovery"].append(est.recovery)
        for k in ("overlap", "coverage", "agreement"):
            v = getattr(est, k)
            c[k].append(np.full(V, np.nan) if v is None else np.asarray(v, float))
        self.rows.append(f"{self.frames - 1},{t_group:.4f},{latency_ms:.2f},{spread_ms:.2f},{step_ms:.2f},"
                         f"{';'.join(names)},{';'.join(missing)}\n")
        if self.recorder is not None:
            self.recorder.add(images)
        if time.monotonic() - self._last_save >= SAVE_EVERY_S:
            self.save()

    def result(self) -> TrackResult:
        c, n, V = self.cols, self.frames, len(self.cameras)
        return TrackResult(frames=np.arange(n), poses=np.array(c["poses"], float).reshape(n, LAYOUT.size),
                           joints=np.array(c["joints"], float).reshape(n, len(JOINT_NAMES), 3),
                           fitness=np.array(c["fitness"], float), observation_ms=np.array(c["observation_ms"], float),
                           optimisation_ms=np.array(c["optimisation_ms"], float),
                           read_ms=np.zeros(n), wall_ms=np.array(c["wall_ms"], float),
                           recovery=np.array(c["recovery"], dtype="<U8"), start=self.start_report,
                           **{k: np.array(c[k], float).reshape(n, V) for k in ("overlap", "coverage", "agreement")})

    def save(self, live_summary: dict | None = None, final: bool = False) -> None:
        """Write the run folder (atomically, file by file)."""
        self._last_save = time.monotonic()
        write_text_atomic(self.out / LIVE, LIVE_CSV_HEADER + "".join(self.rows))
        if self.run is None or self.frames == 0:
            return
        n = self.frames
        self.run.frames = n
        self.run.settings = {**self.run.settings, "frames": n,
                             "take": str((self.out / "take").resolve()) if self.recorder is not None else None}
        result = self.result()
        if final:
            result.assess(self.config.warnings, self.cameras.names, w3=self.config.fitness.w3)
        self.run.save(result, final=final)
        if live_summary is not None:
            update_summary(self.out, {"live": {**self.settings, **live_summary}})

    def close(self, live_summary: dict | None = None) -> None:
        if self.recorder is not None:
            self.recorder.close()
        self.save(live_summary, final=True)
