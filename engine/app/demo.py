"""``swarmcap demo``: make (once) a small lab take from the bundled CMU walk, track it with
RAPSO 300x20, print the mean joint error and ms per frame, and write pictures; then track the
bundled real PARSEC frames (``parsec_pictures``) and draw them too."""
from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from ..world.atomic import write_bytes_atomic
from ..track.config import TrackerConfig
from .draw import mosaic, overlay
from ..world.take import load_take
from ..runs.whole_take import TrackRun, take_body
from ..runs.run_folder import POSES

log = logging.getLogger(__name__)

#: The demo take: the bundled CMU 02_01 walk on the diagonal path, rendered at 960x540
#: and tracked at take scale 1/2 (480x270, i.e. 1/4 of the paper's 1920x1080).
DEMO_TAKE = "cmu_diagonal"
DEMO_SCALE = 0.5


def _png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"{path}: could not encode image")
    write_bytes_atomic(path, buf.tobytes())


def run_demo(out: Path, frames: int | None = None, seed: int = 0, take_frames: int | None = None,
             real_frames: int | None = None) -> int:
    from ..lab.standard_takes import standard_take

    take = load_take(standard_take(DEMO_TAKE, out / "takes", seed=seed, frames=take_frames))
    config = TrackerConfig().with_(algorithm="rapso", particles=300, iterations=20, scale=DEMO_SCALE, seed=seed)
    run = TrackRun(out / "track", take, config, frames=frames)
    result = run.run(progress=True)
    s = result.summary()
    ms = s["ms_per_frame"]
    print(f"RAPSO 300x20 on {take.path.name}: {len(result.frames)} frames at "
          f"{take.cameras[0].scaled(DEMO_SCALE).size[0]}x{take.cameras[0].scaled(DEMO_SCALE).size[1]}")
    if "error" in s:
        e = s["error"]
        print(f"  mean joint error {e['mean_mm']:.1f} ± {e['std_mm']:.1f} mm (max frame {e['max_mm']:.1f} mm)")
    print(f"  {ms['wall']:.1f} ms per frame end to end (read {ms['read']:.1f}, observation {ms['observation']:.1f}, "
          f"optimisation {ms['optimisation']:.1f})")

    pictures = out / "pictures"
    body = take_body(take)
    picks = sorted({0, len(result.frames) // 3, 2 * len(result.frames) // 3, len(result.frames) - 1})
    for i in picks:
        _png(pictures / f"overlay_{i:04d}.png", mosaic(overlay(take.images(i), take.cameras, body, result.poses[i])))
    from ..export.run import load_run
    from .plots import run_plots
    from .runview import truth_of

    saved = load_run(run.out)
    for name, png in run_plots(saved, truth_of(saved, take)).items():
        write_bytes_atomic(pictures / f"{name}.png", png)
    print(f"  pictures in {pictures}, poses in {run.out / POSES}")
    from .parsec_pictures import parsec_pictures

    p = parsec_pictures(out / "parsec", pictures, _png, seed=seed)
    print("PARSEC sequenceB (real, 4 views), RAPSO 300x20 at 320x240 from its FG masks and bodytrack's InitialPose.txt")
    for i, (a, b, c) in enumerate(zip(p["f_start"], p["f_tracked"], p["inside"])):
        print(f"  frame {i}: f(x) {a:.3f} at the start pose, {b:.3f} tracked; {c:.1%} of limb points on the masks")
    from .real_pictures import real_pictures

    print("Pose2Sim balancing trial (real, 4 videos at 60 fps, no plate, no start pose; the default evidence, the "
          "person's masks and landmarks): learning the background, finding the person, tracking with RAPSO 300x20 "
          "at 272x480", flush=True)
    r = real_pictures(out / "real", pictures, _png, seed=seed, frames=real_frames)
    ms = r["ms"]
    print(f"  {r['frames']} frames, started by {r['start']}; 12 limb joints against Pose2Sim's markerless reference "
          f"(frames 0-{r['scored'] - 1}): {r['mean_mm']:.1f} mm mean, worst frame {r['worst_mm']:.1f} mm; "
          f"{r['reinit']} re-initialisations")
    wall = ms.get("wall")
    # reading, observation and optimisation overlap: the rate is the end-to-end time
    lead = f"{wall:.1f} ms per frame end to end" if wall is not None else f"{ms['total']:.1f} ms per frame"
    print(f"  {lead} (read {ms.get('read', float('nan')):.1f}, observation {ms['observation']:.1f}, optimisation "
          f"{ms['optimisation']:.1f}, overlapped)")
    return 0
