"""The live start: plates learned from the first seconds, then the person found now.

``window_take`` wraps groups of working-size frames held in memory as a ``Take``, so
that ``swarmcap.runs.prepare.learn_plates`` learns the plates from them as it does
from a recording's first frames. Since that takes a while and the person moves
meanwhile, ``find_now`` looks for them in the newest group, through the learned plates:
from the landmarks when the settings use the learned evidence, else by the search of
``swarmcap.start.auto_init``, with a body scaled to them unless one is given.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from ..runs.prepare import Start
from ..track.config import TrackerConfig
from ..world.body import Body
from ..world.cameras import CameraGroup
from ..world.take import Take, TakeError

log = logging.getLogger(__name__)

#: the most samples of the plates' window a live start's model passes track (each is a
#: tracking step; a recording's start tracks every frame up to its last sample)
MODEL_STEPS = 16
#: a window in which the hull passes see a person in at least this share of the samples
#: is learned with the model passes
PERSON_SEEN = 0.5


def work_size(cameras: CameraGroup, scale: float) -> tuple[int, int]:
    """The working size ``(W, H)`` px of the views at ``scale`` (as ``Take.images`` checks it)."""
    w, h = cameras[0].size
    return round(w * scale), round(h * scale)


class _MemoryView:
    """Frames of one camera held in memory at the working scale (``Take`` view source)."""

    def __init__(self, images: Sequence[np.ndarray], scale: float, size: tuple[int, int]):
        self.images, self.scale, self.size = list(images), scale, size

    def __len__(self) -> int:
        return len(self.images)

    def reduces(self, scale: float | None) -> bool:
        return scale == self.scale

    def read(self, i: int, scale: float | None = None) -> np.ndarray:
        img = self.images[i]
        if scale == self.scale:
            return img
        return cv2.resize(img, self.size, interpolation=cv2.INTER_LINEAR)   # full size, asked for rarely

    def close(self) -> None:
        pass


def window_take(cameras: CameraGroup, groups: Sequence[Sequence[np.ndarray]], scale: float, fps: float,
                path: Path, body: Body | None = None, plates: Sequence[np.ndarray] | None = None) -> Take:
    """A ``Take`` of ``groups`` (each one working-size image per camera, camera order).

    plates: working-size plates the take brings (then none are learned from it)."""
    if not groups:
        raise ValueError("no frames to start from")
    views = [_MemoryView([g[k] for g in groups], scale, cam.size) for k, cam in enumerate(cameras)]
    take = Take(path=Path(path), cameras=cameras, frame_count=len(groups), fps=float(fps),
                meta={"layout": "live", "fps": float(fps)}, init=None, ground_truth=None, body=body, _views=views,
                _backgrounds=list(plates) if plates is not None else None,
                notes=[f"live: {len(groups)} frames held in memory at scale {scale:g}"])
    return take


@dataclass
class LiveStart:
    """What live tracking starts from: the window's ``Start`` (plates, body, always-foreground
    masks, its report), the concrete settings and the tracker made from them."""

    start: Start
    config: TrackerConfig
    tracker: object
    report: dict


def learn_start(cameras: CameraGroup, window: Sequence[Sequence[np.ndarray]], config: TrackerConfig, fps: float,
                path: Path, body: Body | None = None, device: str | None = None, progress: bool = False) -> LiveStart:
    """Plates from ``window`` (groups of working-size images) and the tracker made from
    them (not yet started: ``find_now`` finds the person, and their body when ``body`` is
    None, in the newest frames).

    The plates are the median and hull passes of ``[background]``. When the hull passes
    see a person in the window (the subject was in view from the start), a recording's
    model passes follow, as its start runs them, on at most ``MODEL_STEPS`` of the samples:
    the person is found in the window, tracked, and their projected model masks them out
    of the plates; the pixels they never left count as foreground, and the body's widths
    are fitted to the silhouettes. A window of an empty scene gives its plates directly.
    """
    from ..runs.prepare import learn_plates, prepare
    from ..track.tracker import Tracker
    from ..world.body import default_body

    take = window_take(cameras, window, config.scale, fps, path, body=body)
    # "auto" evidence is resolved for a recording without plates: the learned evidence
    config = config.for_recording(False)
    learned = learn_plates(take, config, progress, cache=False)
    bg, plates, covered, plate_report, always = learned
    seen = person_seen(covered)
    if seen >= PERSON_SEEN and (config.background.model_passes or learned.people_masked):
        picks = np.unique(np.linspace(0, len(bg.frames) - 1, min(MODEL_STEPS, len(bg.frames))).round().astype(int))
        try:
            start = prepare(take, config, device=device, progress=progress, learned=learned,
                            model_frames=[int(bg.frames[i]) for i in picks])
        except TakeError as exc:          # nobody found there after all: the hull plates serve
            log.warning("the person in the plates' window could not be tracked there (%s); keeping the hull "
                        "passes' plates", exc)
        else:
            start.pose = None              # found again in the newest frames
            start.report["start"] = {"method": "found in the live frames", "window": start.report.get("start")}
            tracker = Tracker(cameras, start.body, config, backgrounds=start.plates, device=device,
                              always_foreground=start.always)
            report = {**start.report, "window_frames": len(window), "person_in_window": seen}
            return LiveStart(start=start, config=config, tracker=tracker, report=report)
    # no start is searched for in the window: the person has moved on by the time it is
    # found, and find_now looks for them (and scales their body) in the newest frames
    start = Start(pose=None, body=body, plates=plates, always=always,
                  report={"background": plate_report, "start": {"method": "found in the live frames"}})
    tracker = Tracker(cameras, start.body or default_body(), config, backgrounds=start.plates, device=device,
                      always_foreground=always)
    report = {**start.report, "window_frames": len(window), "person_in_window": seen}
    return LiveStart(start=start, config=config, tracker=tracker, report=report)


def person_seen(covered: np.ndarray | None) -> float:
    """The share of samples in which the hull passes masked a person in at least two views
    (``covered (K, V, H, W)`` bool; 0 without hull passes)."""
    if covered is None or not len(covered):
        return 0.0
    views = covered.reshape(covered.shape[0], covered.shape[1], -1).any(axis=2).sum(axis=1)
    return float(np.mean(views >= 2))


def hull_centre(tracker, images: Sequence[np.ndarray]) -> np.ndarray | None:
    """The centre ``(3,)`` mm of the person's visual hull in one group, through the
    tracker's plates (its search grid), or None."""
    from ..start.auto_init import find_hull

    if tracker._grid is None:
        return None
    hull = find_hull(tracker._grid, tracker.preprocessor.observe(list(images)), tracker.config.init.min_volume)
    return None if hull is None else hull.centre


def catch_up(tracker, pose: np.ndarray, found_at: np.ndarray | None, images: Sequence[np.ndarray]):
    """``(pose, hull centre)``: ``pose`` moved on the floor by as much as the person's hull
    moved since it was found (at ``found_at``, mm) to the newest group ``images``: the
    person walks on while the search runs, and tracking starts where they are now."""
    now = hull_centre(tracker, images) if found_at is not None else None
    if now is None:
        return pose, found_at
    moved = pose.copy()
    moved[:2] += now[:2] - found_at[:2]
    return moved, now


def find_now(tracker, images: Sequence[np.ndarray], body: Body | None):
    """``(pose (D,), body, how)``: the person in one group of working-size ``images`` with
    the tracker's plates and evidence (body None: scaled to them, as at a recording's
    start); ``(None, None, why)`` when nobody is found."""
    from ..start.landmark_start import landmark_start

    obs = tracker.preprocessor.observe(list(images))
    if tracker.person is not None:
        found = landmark_start(tracker, list(images), obs, body)
        if not isinstance(found, str):
            tracker.set_body(found.body)
            return np.asarray(found.pose, float), found.body, "landmarks"
        log.info("no start from the landmarks (%s); searching", found)
    found = tracker.search(obs, body=body)
    if found is None:
        return None, None, "no person-sized blob in the visual hull"
    body = body if body is not None else found.body.rounded()
    tracker.set_body(body)
    return np.asarray(found.best.pose, float), body, "search"
