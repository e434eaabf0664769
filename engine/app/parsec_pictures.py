"""The demo's PARSEC step: track the bundled real sequenceB (4 cameras, 2 frames) from its FG
masks, started from bodytrack's ``InitialPose.txt``, and draw the model over all four views."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from ..track.config import TrackerConfig
from ..evaluate.metrics import limb_points_inside
from ..runs.whole_take import TrackRun, start_joints, take_body
from ..world.ik import inverse_kinematics
from ..world.take import bundled_parsec, load_take
from .draw import mosaic, overlay

#: Working scale of the PARSEC step: 1/2 of its 640x480 views.
PARSEC_SCALE = 0.5


def _caption(img: np.ndarray, text: str) -> np.ndarray:
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)
    cv2.rectangle(img, (0, 0), (w + 20, h + base + 16), (0, 0, 0), cv2.FILLED)
    cv2.putText(img, text, (10, h + 8), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def parsec_pictures(out: Path, pictures: Path, write_png: Callable[[Path, np.ndarray], None], seed: int = 0) -> dict:
    """Track sequenceB with RAPSO 300x20 at 1/2 scale into ``out`` and write
    ``pictures/parsec_overlay_NNNN.png`` per frame; returns figures for the demo's printout:
    start and tracked f(x) per frame and the tracked limbs' share inside the masks."""
    take = load_take(bundled_parsec())
    body = take_body(take)
    config = TrackerConfig().with_(algorithm="rapso", particles=300, iterations=20, scale=PARSEC_SCALE, seed=seed)
    run = TrackRun(out, take, config, frames=None)
    result = run.run(progress=False)
    from ..fitness.host import Fitness
    from ..vision.preprocess import Preprocessor

    start = inverse_kinematics(start_joints(take), body)
    fitness = Fitness(take.cameras, body, config=config.fitness)
    figures = {"f_start": [], "f_tracked": [], "inside": []}
    with Preprocessor(take.cameras, scale=PARSEC_SCALE) as pre:
        for i in range(len(result.frames)):
            images, masks = take.images(i), take.masks(i)
            figures["f_start"].append(float(fitness.evaluate(pre.observe(images, masks), start[None])[0]))
            figures["f_tracked"].append(float(result.fitness[i]))
            figures["inside"].append(float(limb_points_inside(take.cameras, masks, result.joints[i]).mean()))
            picture = mosaic(overlay(images, take.cameras, body, result.poses[i]))
            write_png(pictures / f"parsec_overlay_{i:04d}.png",
                      _caption(picture, f"PARSEC sequenceB frame {i}, RAPSO 300x20 at 320x240 "
                                        f"from the FG masks, f(x) = {result.fitness[i]:.3f}"))
    return figures
