"""``swarmcap render RUN --video out.mp4``: the model over all views, tiled, for every frame.

Each frame of the video shows every camera's image with the cone model of the run's
pose drawn over it, the views tiled in a grid (2 columns for landscape views, 4 for
portrait ones), and a caption with the frame, the time and the fitness; with ground
truth, the true joints are drawn as white dots and the caption gives the mean joint
error of that frame. The video is written with OpenCV (``mp4v``) beside the target and
moved into place when complete.

A run of several people draws every person tracked at a frame, each model in the
person's colour (``swarmcap.runs.run_folder.PERSON_COLOURS``), over the frames of all
of them; the caption gives each person's fitness and joint error in their colour, and
the true joints of the person matched to each are dots in that colour.
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from ..export.run import Run, RunError
from ..evaluate.metrics import frame_errors
from ..world.atomic import publish_permissions
from ..runs.run_folder import colour_bgr
from ..world.take import Take
from .draw import mosaic, overlay, overlay_models

#: The widest video written by default (px); ``--width`` changes it.
DEFAULT_WIDTH = 1920


def frame_picture(take: Take, run: Run, t: int, truth: np.ndarray | None, columns: int) -> np.ndarray:
    """The tiled overlay of the run's ``t``-th frame with its caption (BGR, full take resolution)."""
    f = int(run.frames[t])
    images = take.images(f)
    if run.poses is not None and np.all(np.isfinite(run.poses[t])):
        views = overlay(images, take.cameras, run.body, run.poses[t])
    else:
        views = [im.copy() if im.ndim == 3 else cv2.cvtColor(im, cv2.COLOR_GRAY2BGR) for im in images]
    scale = max(1.0, views[0].shape[1] / 640)
    for cam, view in zip(take.cameras, views):
        cv2.putText(view, cam.name, (int(10 * scale), int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * scale,
                    (255, 255, 255), max(1, int(2 * scale)), cv2.LINE_AA)
        if truth is not None and np.isfinite(truth[t]).any():
            ok = np.all(np.isfinite(truth[t]), axis=1)
            for u, v in cam.project(truth[t][ok]):
                if 0 <= u < view.shape[1] and 0 <= v < view.shape[0]:
                    cv2.circle(view, (int(round(u)), int(round(v))), max(2, int(3 * scale)), (255, 255, 255), -1,
                               cv2.LINE_AA)
    tiled = mosaic(views, columns)
    caption = f"frame {f}   t = {f / run.fps:.2f} s"
    if run.fitness is not None:
        caption += f"   fitness {run.fitness[t]:.3f}"
    if truth is not None:
        e = frame_errors(run.joints[t:t + 1], truth[t:t + 1])[0]
        caption += f"   joint error {e:.1f} mm" if np.isfinite(e) else "   joint error: no truth"
    if run.filled is not None and run.filled[t].any():
        caption += "   (interpolated)"
    bar = np.zeros((int(44 * scale), tiled.shape[1], 3), np.uint8)
    cv2.putText(bar, caption, (int(12 * scale), int(31 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.9 * scale,
                (255, 255, 255), max(1, int(2 * scale)), cv2.LINE_AA)
    return np.vstack([bar, tiled])


def people_frames(people) -> np.ndarray:
    """Take frames ``(N,)`` from the first person's first to the last person's last."""
    return np.arange(min(int(p.run.frames[0]) for p in people), max(int(p.run.frames[-1]) for p in people) + 1)


def people_picture(take: Take, people, frame: int, truths: dict | None, columns: int) -> np.ndarray:
    """The tiled overlay of take frame ``frame`` with every person tracked there drawn in
    their colour, and a caption (BGR, full take resolution). ``people``:
    ``swarmcap.export.run.Person`` list; ``truths``: id -> ``(truth person, (T, 15, 3) mm on
    the person's frames)`` or None (``runview.people_truth_of``)."""
    images = take.images(int(frame))
    models, here = [], []
    for p in people:
        rows = np.flatnonzero(p.run.frames == frame)
        if not len(rows):
            continue
        t = int(rows[0])
        here.append((p, t))
        pose = None if p.run.poses is None else p.run.poses[t]
        if pose is not None and p.run.body is not None and np.all(np.isfinite(pose)):
            models.append((p.run.body, pose, colour_bgr(p.colour)))
    views = overlay_models(images, take.cameras, models) if models else \
        [im.copy() if im.ndim == 3 else cv2.cvtColor(im, cv2.COLOR_GRAY2BGR) for im in images]
    scale = max(1.0, views[0].shape[1] / 640)
    for cam, view in zip(take.cameras, views):
        cv2.putText(view, cam.name, (int(10 * scale), int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * scale,
                    (255, 255, 255), max(1, int(2 * scale)), cv2.LINE_AA)
        for p, t in here:
            truth = (truths or {}).get(p.id)
            if truth is None or not np.isfinite(truth[1][t]).any():
                continue
            ok = np.all(np.isfinite(truth[1][t]), axis=1)
            for u, v in cam.project(truth[1][t][ok]):
                if 0 <= u < view.shape[1] and 0 <= v < view.shape[0]:
                    cv2.circle(view, (int(round(u)), int(round(v))), max(2, int(3 * scale)), colour_bgr(p.colour),
                               -1, cv2.LINE_AA)
    tiled = mosaic(views, columns)
    bar = np.zeros((int(44 * scale), tiled.shape[1], 3), np.uint8)
    font, size, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.9 * scale, max(1, int(2 * scale))
    pieces = [(f"frame {int(frame)}   t = {int(frame) / people[0].run.fps:.2f} s", (255, 255, 255))]
    for p, t in here:
        text = f"P{p.id}"
        if p.run.fitness is not None and np.isfinite(p.run.fitness[t]):
            text += f" fitness {p.run.fitness[t]:.3f}"
        truth = (truths or {}).get(p.id)
        if truth is not None:
            e = frame_errors(p.run.joints[t:t + 1], truth[1][t:t + 1])[0]
            if np.isfinite(e):
                text += f" error {e:.1f} mm"
        if p.run.filled is not None and p.run.filled[t].any():
            text += " (interpolated)"
        pieces.append((text, colour_bgr(p.colour)))
    wide = sum(cv2.getTextSize(text + "   ", font, size, thick)[0][0] for text, _ in pieces) + int(24 * scale)
    if wide > bar.shape[1]:          # many people: a smaller font keeps every caption in the bar
        size *= bar.shape[1] / wide
    x = int(12 * scale)
    for text, colour in pieces:
        cv2.putText(bar, text, (x, int(31 * scale)), font, size, colour, thick, cv2.LINE_AA)
        x += cv2.getTextSize(text + "   ", font, size, thick)[0][0]
    return np.vstack([bar, tiled])


def columns_for(take: Take) -> int:
    w, h = take.cameras[0].size
    return min(len(take.cameras), 4 if h > w else 2)


def _check_suffix(out: Path) -> None:
    if out.suffix.lower() not in (".mp4", ".avi", ".mov", ".mkv"):
        raise ValueError(f"--video {out}: expected a .mp4, .avi, .mov or .mkv file name")


def _write_video(out: Path, fps: float, count: int, picture, width: int, progress: bool) -> tuple[int, int]:
    """Write ``picture(i)`` for i in 0..count-1 as a video at ``out`` (moved into place
    when complete, nothing left on failure); returns the frame size."""
    from tqdm import tqdm

    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix, dir=out.parent)
    os.close(fd)
    writer = None
    try:
        size = None
        for i in tqdm(range(count), unit="frame", desc=f"render {out.name}", disable=not progress):
            pic = picture(i)
            if size is None:
                s = min(1.0, width / pic.shape[1])
                size = (int(round(pic.shape[1] * s / 2)) * 2, int(round(pic.shape[0] * s / 2)) * 2)
                writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
                if not writer.isOpened():
                    raise OSError(f"{out}: OpenCV cannot write this video (no encoder for mp4v here)")
            writer.write(cv2.resize(pic, size, interpolation=cv2.INTER_AREA))
        writer.release()
        writer = None
        publish_permissions(tmp)
        os.replace(tmp, out)
        return size
    except BaseException:
        if writer is not None:
            writer.release()
        Path(tmp).unlink(missing_ok=True)
        raise


def _check_video(runs, width: int, out: Path) -> None:
    """A video needs each run's pose vectors and body, a width of 64 px or more, an .mp4."""
    for run in runs:
        if run.poses is None or run.body is None:
            raise RunError(f"{run.path}: a video of the model needs the run's pose vectors (checkpoint.npz) and body")
    if width < 64:
        raise ValueError(f"--width must be at least 64 px, got {width}")
    _check_suffix(out)


def render_video(run: Run, take: Take, out: Path, width: int = DEFAULT_WIDTH, progress: bool = True,
                 truth_path: str | None = None) -> tuple[int, tuple[int, int]]:
    """Write the video; returns (frames, (width, height)). Nothing is left at ``out`` on failure."""
    from .runview import truth_of

    _check_video([run], width, out)
    truth = truth_of(run, take, truth_path)
    columns = columns_for(take)
    size = _write_video(out, run.fps, len(run.frames), lambda t: frame_picture(take, run, t, truth, columns),
                        width, progress)
    return len(run.frames), size


def render_people_video(people, take: Take, out: Path, width: int = DEFAULT_WIDTH, progress: bool = True,
                        truth_path: str | None = None) -> tuple[int, tuple[int, int]]:
    """The video of several people (``swarmcap.export.run.Person``), each in their colour,
    over every frame from the first person's first to the last one's last; returns
    (frames, (width, height)). Nothing is left at ``out`` on failure."""
    from .runview import people_truth_of

    _check_video([p.run for p in people], width, out)
    truths = people_truth_of(people, take, truth_path)
    columns = columns_for(take)
    frames = people_frames(people)
    size = _write_video(out, people[0].run.fps, len(frames),
                        lambda i: people_picture(take, people, int(frames[i]), truths, columns), width, progress)
    return len(frames), size


def main(argv: list[str]) -> int:
    from .export_cmd import add_processing_options, is_several, prepared_people
    from .runview import take_of

    p = argparse.ArgumentParser(prog="swarmcap render", description=__doc__)
    p.add_argument("run", help="run folder written by swarmcap track --out")
    p.add_argument("--video", required=True, help="video file to write (.mp4)")
    p.add_argument("--take", help="the take the run was tracked on (default: the one in summary.json)")
    p.add_argument("--width", type=int, default=DEFAULT_WIDTH, help=f"largest video width in px (default {DEFAULT_WIDTH})")
    p.add_argument("--truth", help="joints to compare with instead of the take's ground_truth.csv: a joints CSV "
                                   "or a keypoint TRC (e.g. Pose2Sim's)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_processing_options(p)
    args = p.parse_args(argv)
    _check_suffix(Path(args.video))
    people = prepared_people(args)
    run = people[0].run
    take = take_of(run, args.take)
    if is_several(people):
        n, size = render_people_video(people, take, Path(args.video), width=args.width, progress=not args.quiet,
                                      truth_path=args.truth)
        who = ", ".join(f"person {p.id} ({p.colour})" for p in people)
        print(f"wrote {args.video}: {n} frames, {size[0]}x{size[1]} at {run.fps:g} fps, {who}; "
              f"smoothing: {run.smoothing.describe(run.fps)}")
        return 0
    n, size = render_video(run, take, Path(args.video), width=args.width, progress=not args.quiet,
                           truth_path=args.truth)
    print(f"wrote {args.video}: {n} frames, {size[0]}x{size[1]} at {run.fps:g} fps; "
          f"smoothing: {run.smoothing.describe(run.fps)}")
    return 0
