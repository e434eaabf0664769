"""The demo's real-recording step: track the bundled Pose2Sim balancing trial (four real
videos, no plate, no start pose) from nothing, score it against Pose2Sim's markerless
reference, and draw the model over all four views for a few frames."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from ..mocap.keypoints import read_keypoints
from ..track.config import TrackerConfig
from ..evaluate.metrics import limb_errors
from ..runs.whole_take import TrackRun
from ..world.recordings import bundled_recording
from ..world.take import load_take
from .draw import mosaic, overlay
from .parsec_pictures import _caption

#: Working scale: 1/4 of the 1088x1920 portrait views, 272x480.
REAL_SCALE = 0.25


def real_pictures(out: Path, pictures: Path, write_png: Callable[[Path, np.ndarray], None], seed: int = 0,
                  frames: int | None = None, picks=(0, 25, 50, 75, 99)) -> dict:
    """Track the trial with the default settings (RAPSO 300x20) at 1/4 scale into ``out``,
    write ``pictures/real_overlay_NNNN.png`` for ``picks``; returns the figures printed by
    the demo: limb-joint error against the reference (frames 0-49), ms per frame, start."""
    folder = bundled_recording("pose2sim_balancing")
    take = load_take(folder)
    config = TrackerConfig().with_(scale=REAL_SCALE, seed=seed)
    run = TrackRun(out, take, config, frames=frames)
    result = run.run(progress=True)
    reference = read_keypoints(folder / "reference_frames_0-49.trc", take.cameras).as_model_joints()
    per_frame = limb_errors(result.joints, reference).mean(axis=1)
    n = len(per_frame)
    s = result.summary()
    small = take.cameras.scaled(0.5)
    for i in (p for p in picks if p < len(result.frames)):
        images = [cv2.resize(im, c.size, interpolation=cv2.INTER_AREA) for im, c in zip(take.images(i), small)]
        picture = mosaic(overlay(images, small, run.body, result.poses[i]), columns=4)
        write_png(pictures / f"real_overlay_{i:04d}.png",
                  _caption(picture, f"Pose2Sim balancing trial frame {i}, tracked from nothing (RAPSO 300x20 at "
                                    f"272x480), f(x) = {result.fitness[i]:.3f}"))
    return {"mean_mm": float(per_frame.mean()), "worst_mm": float(per_frame.max()), "frames": int(len(result.frames)),
            "scored": int(n), "ms": s["ms_per_frame"], "reinit": s.get("recoveries", {}).get("reinitialisations", 0),
            "start": s.get("start", {}).get("start", {}).get("method")}
