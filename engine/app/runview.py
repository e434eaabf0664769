"""A run beside its take: the take it was tracked on, and the ground truth on the run's frames."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..export.run import Run, RunError
from ..world.take import Take
from ..runs.run_folder import SUMMARY


def take_of(run: Run, take: str | None = None) -> Take:
    """The take named by ``--take`` or, by default, in the run's ``summary.json``."""
    from ..world.take import load_take

    path = take or run.take_path
    if path is None:
        raise RunError(f"{run.path / SUMMARY}: names no take; pass --take")
    if not Path(path).exists():
        raise RunError(f"{path}: the run's take is not there (moved?); pass --take")
    return load_take(path, calibration=run.summary.get("calibration"))


def truth_of(run: Run, take: Take | None, path: str | None = None) -> np.ndarray | None:
    """Ground-truth joints ``(T, 15, 3)`` mm on the run's frames (NaN where absent), or None.

    ``path``: a joints CSV or a keypoint TRC (OpenPose/Pose2Sim names, as ``track --init``
    reads them) to compare with instead of the take's ``ground_truth.csv``.
    """
    track = take.ground_truth if take is not None else None
    if path is not None:
        from ..mocap.keypoints import read_keypoints

        track = read_keypoints(path, take.cameras if take is not None else None)
    if track is None:
        return None
    gt = track.as_model_joints()
    index = {int(f): i for i, f in enumerate(track.frames)}
    out = np.full(run.joints.shape, np.nan)
    for t, f in enumerate(run.frames):
        if int(f) in index:
            out[t] = gt[index[int(f)]]
    return out


def _on_frames(track, frames: np.ndarray) -> np.ndarray:
    gt = track.as_model_joints()
    index = {int(f): i for i, f in enumerate(track.frames)}
    out = np.full((len(frames), gt.shape[1], 3), np.nan)
    for t, f in enumerate(frames):
        if int(f) in index:
            out[t] = gt[index[int(f)]]
    return out


def people_truth_of(people, take: Take | None, path: str | None = None) -> dict[int, tuple[int, np.ndarray] | None]:
    """Each tracked person's ground truth, by person id: ``(truth person, joints (T, 15, 3)
    mm on that person's frames)`` or None.

    The truth people are the take's (``people/person<k>/``, or its one ``ground_truth.csv``),
    or those of ``path`` (a joints CSV, ``person`` column and all, or a keypoint TRC of one
    person). Tracked and true people are paired by the smallest mean joint distance over
    the frames they share (``scipy.optimize.linear_sum_assignment``): a tracker's ids need
    not be the recording's.
    """
    from scipy.optimize import linear_sum_assignment

    tracks = []
    if path is not None:
        if str(path).lower().endswith(".csv"):
            from ..world.joints_csv import read_people_csv

            tracks = list(read_people_csv(path).values())
        else:
            from ..mocap.keypoints import read_keypoints

            tracks = [read_keypoints(path, take.cameras if take is not None else None)]
    elif take is not None:
        tracks = list(take.people_truth) or ([take.ground_truth] if take.ground_truth is not None else [])
    out: dict[int, tuple[int, np.ndarray] | None] = {p.id: None for p in people}
    if not tracks:
        return out
    on = [[_on_frames(tr, p.run.frames) for tr in tracks] for p in people]
    cost = np.full((len(people), len(tracks)), 1e12)
    for i, p in enumerate(people):
        for j in range(len(tracks)):
            d = np.linalg.norm(p.run.joints - on[i][j], axis=2)
            if np.isfinite(d).any():
                cost[i, j] = float(np.nanmean(d))
    for i, j in zip(*linear_sum_assignment(cost)):
        if cost[i, j] < 1e12:
            out[people[i].id] = (int(j), on[i][j])
    return out
