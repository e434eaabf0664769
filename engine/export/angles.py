"""A run's joint angles (degrees): the body model's, OpenSim's where ``swarmcap opensim`` ran, and a reference's.

``run_angles(run)``: ``(T, len(ANGLE_NAMES))`` the model's ISB angles
(``swarmcap.world.joint_angles``) from the run's pose vectors. ``opensim_angles(run)``:
the coordinates of OpenSim's inverse kinematics (``ik.mot``, degrees) on the run's frames,
``ankle_angle`` among them (the body model has no feet). ``reference_errors(run, truth)``:
RMSE and bias per angle against a reference that is only joint positions (ground truth,
Pose2Sim's keypoints), both sides through ``position_angles``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..world.joint_angles import ANGLE_NAMES, POSITION_ANGLE_NAMES, angle_error, model_angles, position_angles
from .run import Run

#: OpenSim coordinates read from ``ik.mot``: the model's angles and the ankles.
OPENSIM_NAMES: tuple[str, ...] = ANGLE_NAMES + ("ankle_angle_r", "ankle_angle_l")


def run_angles(run: Run) -> np.ndarray:
    """The model's angles ``(T, len(ANGLE_NAMES))`` degrees; NaN rows where the run has no pose (all
    NaN when it has no ``checkpoint.npz``)."""
    if run.poses is None:
        return np.full((len(run.frames), len(ANGLE_NAMES)), np.nan)
    return model_angles(run.poses, run.body)


def opensim_folder(run: Run) -> Path | None:
    """Where ``swarmcap opensim`` wrote this run's ``ik.mot``: ``RUN/opensim`` (one person) or
    ``RUN/opensim/person<k>`` (a person's folder ``RUN/person<k>``); None if absent."""
    for folder in (run.path / "opensim", run.path.parent / "opensim" / run.path.name):
        if (folder / "ik.mot").exists():
            return folder
    return None


def opensim_angles(run: Run, folder: Path | None = None) -> dict[str, np.ndarray]:
    """OpenSim's coordinates of ``OPENSIM_NAMES`` found in ``folder/ik.mot`` (default
    ``opensim_folder``), each ``(T,)`` degrees on the run's frames (matched by time, NaN where
    the ``.mot`` has no row); empty when there is no ``ik.mot``."""
    from .opensim import read_sto

    folder = folder or opensim_folder(run)
    if folder is None:
        return {}
    path = Path(folder) / "ik.mot"
    try:
        names, values = read_sto(path)
    except (OSError, StopIteration, ValueError) as exc:
        raise ValueError(f"{path}: not an OpenSim motion table ({exc})") from None
    if "time" not in names:
        raise ValueError(f"{path}: no 'time' column")
    frames = np.rint(values[:, names.index("time")] * run.fps).astype(int)
    at = {int(f): i for i, f in enumerate(frames)}
    rows = np.array([at.get(int(f), -1) for f in run.frames])
    out = {}
    for name in OPENSIM_NAMES:
        if name in names:
            col = np.where(rows >= 0, values[np.maximum(rows, 0), names.index(name)], np.nan)
            out[name] = col.astype(float)
    return out


def reference_errors(joints: np.ndarray, reference: np.ndarray) -> dict[str, dict]:
    """RMSE and bias (degrees) per ``POSITION_ANGLE_NAMES`` angle of joints ``(T, 15, 3)`` against
    reference joints ``(T, 15, 3)`` mm (NaN where absent), both through ``position_angles``."""
    est, ref = position_angles(joints), position_angles(reference)
    return {n: angle_error(est[:, k], ref[:, k]).as_dict() for k, n in enumerate(POSITION_ANGLE_NAMES)}
