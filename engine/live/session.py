"""A live session: cameras in, poses out, until stopped.

``LiveSession(cameras, sources, config, live, out).run()`` starts one capture thread per
camera (``capture``), learns the start from the first ``plate_seconds`` (``start``), then
tracks group after group (``grouping``): a camera missing from a group is left out of
that frame (``missing_views``), and since only each camera's newest frame is kept, a
tracker slower than the cameras drops frames instead of falling behind. Each estimate
goes to the receivers (OSC, VMC, the page's WebSocket), the live view and the run folder
(``record``).

Figures: *latency* is from the capture time of the group's oldest frame (when it came
out of the camera's reader) to the moment the pose was sent; *fps held* is tracked
frames per second of tracking; *dropped* counts frames the cameras delivered during
tracking that no tracked frame used, per camera, summed (the share: of those delivered).
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..track.config import TrackerConfig
from ..world.body import Body
from ..world.cameras import CameraGroup
from .capture import ENDED, CameraCapture, arrival_rate
from .config import LiveConfig, parse_endpoint
from .grouping import Grouper
from .missing_views import over_present_views, without_views
from .start import catch_up, find_now, hull_centre, learn_start, window_take, work_size

log = logging.getLogger(__name__)

#: frames over which the figures shown live are taken
RECENT = 250
#: longest wait for every camera's first frame at the start (s)
FIRST_FRAME_TIMEOUT_S = 30.0
#: the frame period's rate until it is measured, when no stream declares one
PROVISIONAL_FPS = 25.0
#: fewest views a frame is tracked with
MIN_VIEWS = 2
#: what ``[evidence] kind = "auto"`` means live
LIVE_AUTO_EVIDENCE = "background"
#: times the found pose is moved to where the person's hull is in the newest frames
CATCH_UPS = 2


@dataclass
class LiveFigures:
    """The session's figures (see the module docstring), live and at the end."""

    latency_ms: list = field(default_factory=list)
    step_ms: list = field(default_factory=list)
    spread_ms: list = field(default_factory=list)
    tracked: int = 0
    untracked: int = 0           # groups with fewer than MIN_VIEWS views
    tracking_s: float = 0.0
    delivered: int = 0
    dropped: int = 0
    relearned: int = 0
    events: list = field(default_factory=list)
    missing: dict = field(default_factory=dict)   # per camera: tracked groups it was missing from (not stalled)
    page: Callable | None = None                  # the page server's counters (LiveServer.stats)

    def recent(self) -> dict:
        lat = np.asarray(self.latency_ms[-RECENT:], float)
        step = np.asarray(self.step_ms[-RECENT:], float)
        return {"latency_ms": float(np.median(lat)) if len(lat) else None,
                "latency_p95_ms": float(np.percentile(lat, 95)) if len(lat) else None,
                "ms_per_frame": float(np.median(step)) if len(step) else None,
                "fps_held": self.tracked / self.tracking_s if self.tracking_s > 0 else None,
                "dropped": int(self.dropped),
                "dropped_pct": 100.0 * self.dropped / self.delivered if self.delivered else 0.0}

    def summary(self) -> dict:
        lat = np.asarray(self.latency_ms, float)
        step = np.asarray(self.step_ms, float)

        def stat(x, q):
            return float(np.percentile(x, q)) if len(x) else None

        return {"frames_tracked": self.tracked, "groups_untracked": self.untracked,
                "tracking_s": round(self.tracking_s, 3),
                "fps_held": self.tracked / self.tracking_s if self.tracking_s > 0 else None,
                "latency_ms": {"median": stat(lat, 50), "p95": stat(lat, 95), "max": stat(lat, 100),
                               "meaning": "capture time of the group's oldest frame to the pose sent"},
                "step_ms": {"median": stat(step, 50), "p95": stat(step, 95),
                            "meaning": "observation and optimisation of one frame, wall"},
                "group_spread_ms": {"median": stat(np.asarray(self.spread_ms), 50),
                                    "max": stat(np.asarray(self.spread_ms), 100)},
                "frames_delivered": int(self.delivered), "frames_dropped": int(self.dropped),
                "dropped_pct": 100.0 * self.dropped / self.delivered if self.delivered else 0.0,
                "missing_from_groups": self.missing, "relearned": self.relearned, "events": self.events,
                **({"page": self.page()} if self.page is not None else {})}


class LiveSession:
    """See the module docstring.

    cameras: the calibration (full size); sources: one per camera, in its order;
    config: tracker settings; live: ``LiveConfig``; out: the run folder (None: none);
    body: the subject (None: scaled to the person's visual hull at the start);
    on_estimate(estimate, info): called in the tracking thread after each frame is sent
    (a slow one slows the tracking, as a slow tracker would); record_views: write
    ``take/`` in the run folder.
    """

    def __init__(self, cameras: CameraGroup, sources: Sequence[str], config: TrackerConfig, live: LiveConfig,
                 out: str | Path | None, body: Body | None = None, device: str | None = None,
                 progress: bool = False, on_estimate: Callable | None = None, record_views: bool = True,
                 clock=time.monotonic):
        if len(sources) != len(cameras):
            raise ValueError(f"--cameras gives {len(sources)} sources for the calibration's {len(cameras)} cameras "
                             f"({', '.join(cameras.names)}); give one per camera, in that order")
        self.cameras, self.sources = cameras, [str(s).strip() for s in sources]
        if config.evidence.kind == "auto":
            # live, "auto" is background subtraction: the person models of the learned evidence
            # cost about ten times a frame's budget at 25 fps on two cores (docs/live.md)
            from dataclasses import replace

            config = config.with_(evidence=replace(config.evidence, kind=LIVE_AUTO_EVIDENCE))
        self.config, self.live, self.body, self.device = config, live, body, device
        self.out = Path(out) if out is not None else None
        self.progress, self.on_estimate, self.record_views = progress, on_estimate, record_views
        self.clock = clock
        self.size = work_size(cameras, config.scale)
        self.captures = [CameraCapture(cam.name, src, cam.size, self.size, live.reconnect_s, clock=clock)
                         for cam, src in zip(cameras, self.sources)]
        self.figures = LiveFigures()
        self.state = "starting"
        self._stop = threading.Event()
        self._relearn = threading.Event()
        self.senders: list = []
        self.server = None
        self.view = None
        self.record = None
        self.tracker = None
        self.fps = live.fps
        self._measuring = False          # the rate is measured over the first plates
        self._grid = None

    # ------------------------------------------------------------ control (any thread)
    def stop(self) -> None:
        self._stop.set()

    def relearn(self) -> None:
        """Learn the plates again from the next ``plate_seconds`` and find the person."""
        self._relearn.set()

    # ------------------------------------------------------------ outputs
    def _open_outputs(self) -> None:
        from .osc import OscJoints
        from .vmc import VmcSender

        if self.live.osc:
            self.senders.append(OscJoints(*parse_endpoint(self.live.osc, "--osc")))
        if self.live.vmc:
            self.senders.append(VmcSender(*parse_endpoint(self.live.vmc, "--vmc")))
        if self.live.http_port is not None and self.live.http_port >= 0:
            from importlib import resources

            from .view import EDGES, LiveView
            from .websocket import LiveServer

            page = resources.files("swarmcap").joinpath("data/live_page.html").read_bytes()
            hello = {"joints": list(_joint_names()), "edges": [list(e) for e in EDGES],
                     "cameras": [{"name": c.name, "position": [float(v) for v in c.center]} for c in self.cameras],
                     "centre": [float(v) for v in np.r_[np.mean(self.cameras.centers()[:, :2], axis=0), 900.0]]}
            self.server = LiveServer(self.live.http_host, self.live.http_port, page, hello,
                                     on_command=lambda name: self.relearn(),
                                     allowed_origins=self.live.allowed_origins).start()
            self.figures.page = self.server.stats
            if self.live.view_fps > 0:
                self.view = LiveView(self.cameras.scaled(self.config.scale), self.server.send_binary,
                                     self.live.view_fps)
            if self.server.token:
                log.warning("live page: %s (not on loopback: whoever has this URL, token and all, can watch "
                            "the cameras; docs/live.md tells how to tunnel instead)", self.server.url)
            else:
                log.warning("live page: %s", self.server.url)

    def _status(self, state: str | None = None, message: str = "") -> None:
        if state:
            self.state = state
        if message:
            log.warning("%s", message)
            self.figures.events.append({"t": round(self.clock() - self._t0, 3), "message": message})
        if self.server is not None:
            self.server.send_json({"type": "status", "state": self.state, "message": message})

    # ------------------------------------------------------------ the session
    def run(self, duration_s: float | None = None, frames: int | None = None) -> dict:
        """Capture, start and track until ``stop()``, ``duration_s`` seconds of tracking,
        ``frames`` tracked frames, or every source's end; returns the figures."""
        self._t0 = self.clock()
        for cap in self.captures:
            cap.start()
        try:
            self._open_outputs()
            self._wait_first_frames()
            if self.fps is None:
                self.fps = next((c.fps for c in self.captures if c.fps), None)
            if self.fps is None:
                # no stream declares its rate (MJPEG over HTTP): measured over the plates' seconds
                self.fps, self._measuring = PROVISIONAL_FPS, True
            grouper = Grouper(self.captures, 1.0 / self.fps, self.live.stall_s, clock=self.clock)
            self._loop(grouper, duration_s, frames)
        finally:
            for cap in self.captures:
                cap.stop()
            self._close()
        return self.figures.summary()

    def _wait_first_frames(self) -> None:
        deadline = self.clock() + FIRST_FRAME_TIMEOUT_S
        self._status("connecting", f"waiting for {len(self.captures)} cameras")
        while not self._stop.is_set():
            waiting = [c for c in self.captures if c.latest() is None]
            if not waiting:
                return
            gone = [c for c in waiting if c.state == ENDED]
            if gone or self.clock() > deadline:
                why = "; ".join(c.error or f"camera {c.name}: no frame from {c.source}" for c in (gone or waiting))
                raise OSError(f"no frames at the start: {why}")
            time.sleep(0.02)

    def _collect(self, grouper: Grouper, count: int, until: float | None = None) -> list[list[np.ndarray]]:
        """``count`` complete groups, or those until ``until`` (``clock`` seconds) when given
        (groups missing a camera are skipped)."""
        out = []
        while (len(out) < count if until is None else self.clock() < until) and not self._stop.is_set():
            g = grouper.next(timeout=1.0)
            self._events(grouper)
            if g is None or g.missing:
                if all(c.state == ENDED for c in self.captures):
                    raise OSError("every source ended before the start was learned")
                continue
            out.append([f.image for f in g.frames])
        return out

    def _learn(self, grouper: Grouper) -> None:
        if self._measuring:
            self._status("learning", f"learning the plates from the next {self.live.plate_seconds:g} s")
            first, since = [c.latest() for c in self.captures], self.clock()
            window = self._collect(grouper, 0, until=since + self.live.plate_seconds)
            rate = arrival_rate(self.captures, first)
            if rate is not None:
                self.fps, self._measuring = rate, False
                grouper.period = 1.0 / rate
                self._status("learning", f"the streams declare no frame rate: {rate:g} fps measured from their "
                             "frames (--fps sets it)")
        else:
            n = max(2, int(round(self.live.plate_seconds * self.fps)))
            self._status("learning", f"learning the plates from the next {self.live.plate_seconds:g} s ({n} frames)")
            window = self._collect(grouper, n)
        if self._stop.is_set() or len(window) < 2:
            return
        t = self.clock()
        init = self.config.init
        self._status("learning", f"{len(window)} frames in: learning the plates from them and the person's start "
                     f"(a search of {init.headings} headings x {init.hypotheses} hypotheses where no landmarks "
                     f"place the person)")
        path = self.out if self.out is not None else Path(".")
        take = window_take(self.cameras, window, self.config.scale, self.fps, path, body=self.body)
        ls = learn_start(self.cameras, window, self.config, self.fps, path, body=self.body, device=self.device,
                         progress=self.progress)
        del window
        self._status("learning", f"plates and start learned in {self.clock() - t:.1f} s; finding the person in "
                     "the newest frames")
        pose, how = self._find(grouper, ls)
        if pose is None:
            return
        ls.report["found_now"] = how
        if self.tracker is not None:
            self.tracker.close()
        self.tracker, self.start = ls.tracker, ls
        # a view missing from a frame is given its plate (an empty scene)
        self.plates = list(ls.start.plates)
        self.tracker.start(pose=pose, frame=self.record.frames if self.record is not None else 0)
        self._recovery = self.tracker.monitor.config
        if self.out is not None:
            if self.record is None:
                from .record import LiveRecord

                self.record = LiveRecord(self.out, self.cameras, ls.config, self.fps, self._settings(),
                                         record_views=self.record_views)
            self.record.begin(ls, take)
        self._status("tracking", f"started in {self.clock() - t:.1f} s (person found by {how})")

    def _find(self, grouper: Grouper, ls):
        """The person in the newest complete group, tried again on newer ones until found
        (they may not have entered yet); ``(None, why)`` when stopped first."""
        import copy

        tracker = ls.tracker
        if self._grid is not None:
            # the search's voxel grid depends on the cameras only: the last tracker's, re-used
            tracker._grid = copy.copy(self._grid)
            tracker._grid.cameras = tracker.preprocessor.scaled
        waited = False
        while not self._stop.is_set():
            now = self._collect(grouper, 1)
            if not now:
                break
            pose, body, how = find_now(tracker, now[0], ls.start.body)
            if tracker._grid is not None:
                self._grid = tracker._grid
            if pose is not None:
                found_at = hull_centre(tracker, now[0])
                for _ in range(CATCH_UPS):
                    newest = self._collect(grouper, 1)
                    if not newest:
                        break
                    pose, found_at = catch_up(tracker, pose, found_at, newest[0])
                ls.start.body = body
                ls.start.pose = pose
                return pose, how
            if not waited:
                self._status("waiting", f"no person in view yet ({how}); looking again in the newest frames")
                waited = True
        return None, "stopped"

    def _settings(self) -> dict:
        return {"sources": dict(zip(self.cameras.names, self.sources)), "fps": self.fps,
                "settings": self.live.to_dict(), "grouping": "within half a frame period of the group's time"}

    def _events(self, grouper: Grouper) -> None:
        for e in grouper.drain_events():
            name = self.cameras.names[e.camera]
            self._status(message=f"camera {name} {'stalled: tracking without it' if e.kind == 'stalled' else 'is back'}")

    def _loop(self, grouper: Grouper, duration_s: float | None, frames: int | None) -> None:
        fig = self.figures
        names = self.cameras.names
        while not self._stop.is_set():
            if self.tracker is None or self._relearn.is_set():
                if self.tracker is not None:
                    fig.relearned += 1
                self._relearn.clear()
                # the figures go on across a re-learning: the frames it used are not drops
                done_s, done_delivered, done_dropped = fig.tracking_s, fig.delivered, fig.dropped
                self._learn(grouper)
                base_delivered = [c.received for c in self.captures]
                base_used = [t.used for t in grouper.tally]
                base_missing = [t.missing for t in grouper.tally]
                began = self.clock()
                continue
            g = grouper.next(timeout=1.0)
            self._events(grouper)
            now = self.clock()
            fig.tracking_s = done_s + (now - began)
            fig.delivered = done_delivered + sum(c.received - b for c, b in zip(self.captures, base_delivered))
            fig.dropped = done_dropped + sum(max(0, (c.received - b) - (t.used - u))
                                             for c, b, t, u in zip(self.captures, base_delivered, grouper.tally,
                                                                   base_used))
            fig.missing = {name: t.missing - m for name, t, m in zip(names, grouper.tally, base_missing)}
            if duration_s is not None and fig.tracking_s >= duration_s or frames is not None and fig.tracked >= frames:
                break
            if g is None:
                if all(c.state == ENDED for c in self.captures):
                    self._status("ended", "every source has ended")
                    break
                continue
            present = g.present
            if len(present) < MIN_VIEWS:
                fig.untracked += 1
                continue
            self._track(g, names)

    def _track(self, g, names) -> None:
        from dataclasses import replace

        fig = self.figures
        t0 = time.perf_counter()
        images = [f.image if f is not None else self.plates[k] for k, f in enumerate(g.frames)]
        missing = g.missing
        tr = self.tracker
        tr.monitor.config = replace(self._recovery, enabled=False) if missing else self._recovery
        obs = tr.observe(images)
        obs = without_views(obs, missing)
        est = tr.step_observation(obs, observation_ms=(time.perf_counter() - t0) * 1e3)
        fc = tr.config.fitness
        est = over_present_views(est, missing, len(images), fc.w1, fc.w2)
        step_ms = (time.perf_counter() - t0) * 1e3
        seconds = g.time - self._t0
        views = [names[k] for k in g.present]
        gone = [names[k] for k in missing]
        latency_guess = (self.clock() - g.oldest) * 1e3
        for s in self.senders:
            s.send(fig.tracked, seconds, latency_guess, est.fitness, len(views), est.joints, est.pose, tr.body)
        sent = self.clock()
        latency = (sent - g.oldest) * 1e3
        fig.latency_ms.append(latency)
        fig.step_ms.append(step_ms)
        fig.spread_ms.append(g.spread_ms)
        fig.tracked += 1
        stats = fig.recent()
        if self.server is not None:
            joints = np.where(np.isfinite(est.joints), est.joints, 0.0)
            self.server.send_json({"type": "frame", "frame": fig.tracked - 1, "t": round(seconds, 4),
                                   "joints": np.round(joints, 1).tolist(), "fitness": float(est.fitness),
                                   "views": views, "missing": gone, "stats": stats})
        if self.view is not None:
            lines = [f"{stats['ms_per_frame'] or 0:.0f} ms/frame  latency {stats['latency_ms'] or 0:.0f} ms "
                     f"(p95 {stats['latency_p95_ms'] or 0:.0f})  {stats['fps_held'] or 0:.1f} fps  "
                     f"dropped {stats['dropped']} ({stats['dropped_pct']:.1f} %)"]
            self.view.put(images, est.joints, missing, lines)
        if self.record is not None:
            self.record.add(est, [f.image if f is not None else None for f in g.frames], seconds, latency,
                            g.spread_ms, step_ms, views, gone)
        if self.on_estimate is not None:
            self.on_estimate(est, {"latency_ms": latency, "views": views, "missing": gone, "stats": stats,
                                   "captured": g.oldest, "sent": sent, "step_ms": step_ms})

    def _close(self) -> None:
        summary = self.figures.summary()
        if self.record is not None:
            self.record.close(summary)
        if self.tracker is not None:
            self.tracker.close()
        if self.view is not None:
            self.view.close()
        if self.server is not None:
            self.server.close()
        for s in self.senders:
            s.close()


def _joint_names():
    from ..world.pose import JOINT_NAMES

    return JOINT_NAMES
