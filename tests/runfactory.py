"""Run folders made without tracking, for the export, plot and report tests.

A smooth synthetic motion (walking-like sinusoids around the rest pose, within the joint
limits) is written by the run folder's own writers (``swarmcap.runs.run_folder``), as ``swarmcap
track`` writes a run: ``poses.csv``, ``checkpoint.npz``, ``summary.json`` and ``body.toml``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmcap import LAYOUT, default_body, forward_kinematics
from swarmcap.runs.run_folder import BODY, write_checkpoint, write_poses, write_summary


def synthetic_poses(frames: int = 40, fps: float = 25.0, seed: int = 0) -> np.ndarray:
    """Pose vectors ``(frames, 27)``: a walk along +x turning slowly, limbs swinging at 1 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    P = np.tile(LAYOUT.rest, (frames, 1))
    P[:, 0] = 1200.0 * t - 500.0
    P[:, 1] = 100.0 * np.sin(0.5 * t)
    P[:, 2] = 950.0 + 15.0 * np.cos(4 * np.pi * t)
    P[:, 3] = 0.3 + 0.2 * t
    for k in range(6, LAYOUT.size):
        lo, hi = LAYOUT.lower[k], LAYOUT.upper[k]
        mid, amp = (lo + hi) / 2, 0.3 * (hi - lo) / 2
        P[:, k] = mid + amp * np.sin(2 * np.pi * 1.0 * t + rng.uniform(0, 2 * np.pi))
    return LAYOUT.clip(P)


def write_run(path: Path, poses: np.ndarray | None = None, body=None, fps: float = 25.0, drop=(),
              take: str | None = None, with_checkpoint: bool = True) -> Path:
    """A run folder at ``path``; frames in ``drop`` are untracked (NaN, absent from poses.csv)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    body = body or default_body()
    poses = synthetic_poses(fps=fps) if poses is None else np.array(poses, float)
    T = len(poses)
    joints = forward_kinematics(poses, body).joints
    rng = np.random.default_rng(1)
    fitness = 0.15 + 0.05 * rng.random(T)
    obs, opt = 12 + rng.random(T), 40 + 5 * rng.random(T)
    drop = list(drop)
    poses, joints = poses.copy(), joints.copy()
    poses[drop] = np.nan
    joints[drop] = np.nan
    if with_checkpoint:
        write_checkpoint(path, {"key": np.array("test"), "poses": poses, "joints": joints, "fitness": fitness,
                                "observation_ms": obs, "optimisation_ms": opt})
    write_poses(path, joints, np.arange(T))
    summary = {"take": take, "config": {"algorithm": "rapso", "particles": 300, "iterations": 20, "scale": 0.5},
               "frames": T, "fps": fps, "smoothing": "none", "max_gap": 10, "complete": True, "frames_total": T,
               "ms_per_frame": {"observation": float(np.median(obs)), "optimisation": float(np.median(opt)),
                                "total": float(np.median(obs + opt)), "statistic": "median over frames"},
               "fitness_mean": float(fitness.mean())}
    write_summary(path, summary)
    body.save(path / BODY)
    return path
