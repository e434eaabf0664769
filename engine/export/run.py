"""A tracked run's folder, read back for exports, plots, videos and reports.

``swarmcap track`` (``swarmcap.runs.whole_take.TrackRun``) writes into its ``--out``:

- ``poses.csv``: ``frame,person,joint,x,y,z`` in mm, person 0 (the user's file; smoothed if
  ``--smooth``; files of the older ``frame,joint,x,y,z`` layout are read as person 0);
- ``checkpoint.npz``: the tracker's raw per-frame results: pose vectors ``(T, 27)``,
  joints ``(T, 15, 3)`` mm, fitness, observation and optimisation ms;
- ``summary.json``: settings (the take's path among them), frame rate, smoothing, timings;
- ``body.toml``: the subject's segment lengths and radii used for tracking.

``load_run`` reads what is there. Only ``poses.csv`` is required; exports that need
pose vectors (BVH, joint angles) say so when ``checkpoint.npz`` is missing.

A run of several people (``swarmcap.runs.run_folder``) holds all of them in the top
``poses.csv`` (with its ``person`` column) and one such folder per person,
``person<k>/``, listed in the top ``summary.json``'s ``people``. ``load_people`` reads
every person of either kind of folder; ``load_run`` reads one (``person=k``).
"""
from __future__ import annotations

import logging
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..world.smoothing import DEFAULT_MAX_GAP, Smoothing, fill_gaps, missing_runs, smooth_poses
from ..world.body import Body, load_body
from ..world.joints_csv import read_joints_csv, read_people_csv
from ..world.kinematics import forward_kinematics
from ..runs.run_folder import (CHECKPOINT, PEOPLE_KEY, POSES, SUMMARY, RunError, person_colour, person_folder,
                               read_summary)
from ..world.pose import JOINT_NAMES, LAYOUT

log = logging.getLogger(__name__)


@dataclass
class Run:
    """A run's per-frame results.

    frames: ``(T,)`` frame indices of the take, ascending and consecutive.
    fps: the recording's frame rate (Hz).
    joints: ``(T, 15, 3)`` mm, ``JOINT_NAMES`` order, NaN where a joint is missing.
    poses: ``(T, 27)`` pose vectors (mm, radians), NaN rows for untracked frames; None
    when the run has no ``checkpoint.npz``.
    fitness, observation_ms, optimisation_ms: ``(T,)`` or None.
    filled: ``(T, 15)`` True where gap filling interpolated the joint.
    smoothing: what was applied (``Smoothing``).
    """

    path: Path
    frames: np.ndarray
    fps: float
    joints: np.ndarray
    body: Body | None
    summary: dict
    poses: np.ndarray | None = None
    fitness: np.ndarray | None = None
    observation_ms: np.ndarray | None = None
    optimisation_ms: np.ndarray | None = None
    filled: np.ndarray | None = None
    smoothing: Smoothing = field(default_factory=Smoothing)
    max_gap: int = DEFAULT_MAX_GAP

    @property
    def times(self) -> np.ndarray:
        """Seconds since frame 0 of the take, ``(T,)``."""
        return self.frames / self.fps

    @property
    def take_path(self) -> Path | None:
        t = self.summary.get("take")
        return Path(t) if t else None

    def missing(self) -> np.ndarray:
        """``(T, 15)`` True where a joint is still missing (a gap too long to fill)."""
        return ~np.all(np.isfinite(self.joints), axis=2)

    def gaps_text(self) -> str:
        """Human-readable list of filled and unfilled gaps, or '' when there are none."""
        parts = []
        for what, mask in (("filled by interpolation", self.filled), ("missing", self.missing())):
            if mask is None or not mask.any():
                continue
            runs = missing_runs(mask.any(axis=1), self.frames)
            text = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs)
            parts.append(f"{int(mask.any(axis=1).sum())} frames {what} (frames {text})")
        return "; ".join(parts)

    def sliced(self, first: int | None, last: int | None) -> "Run":
        """The frames ``first..last`` (take frame indices, inclusive) of this run."""
        lo = int(self.frames[0]) if first is None else int(first)
        hi = int(self.frames[-1]) if last is None else int(last)
        keep = (self.frames >= lo) & (self.frames <= hi)
        if not keep.any():
            raise RunError(f"--frames {lo}:{hi}: no frames of {self.path} in that range "
                           f"(it has {self.frames[0]}..{self.frames[-1]})")

        def cut(a):
            return None if a is None else a[keep]

        return Run(path=self.path, frames=self.frames[keep], fps=self.fps, joints=self.joints[keep], body=self.body,
                   summary=self.summary, poses=cut(self.poses), fitness=cut(self.fitness),
                   observation_ms=cut(self.observation_ms), optimisation_ms=cut(self.optimisation_ms),
                   filled=cut(self.filled), smoothing=self.smoothing, max_gap=self.max_gap)

    def processed(self, smoothing: Smoothing | None = None, max_gap: int | None = None) -> "Run":
        """A copy with gaps of at most ``max_gap`` frames filled and then ``smoothing`` applied.

        With pose vectors, both work on the pose vectors and joints come from forward
        kinematics (segment lengths stay the subject's); without, on the joints.
        ``smoothing`` None keeps the run's own (what ``track --smooth`` used).
        """
        smoothing = self.smoothing if smoothing is None else smoothing
        max_gap = self.max_gap if max_gap is None else int(max_gap)
        smoothing.check(self.fps)
        if self.poses is not None and self.body is not None:
            poses, filled_frames = smooth_poses(self.poses, self.fps, smoothing, max_gap)
            joints = np.full_like(self.joints, np.nan)
            ok = np.all(np.isfinite(poses), axis=1)
            if ok.any():
                joints[ok] = forward_kinematics(poses[ok], self.body).joints
            filled = np.repeat(filled_frames[:, None], len(JOINT_NAMES), axis=1)
        else:
            poses = None
            flat, mask = fill_gaps(self.joints.reshape(len(self.frames), -1), max_gap)
            joints = smoothing.apply(flat, self.fps).reshape(self.joints.shape)
            filled = mask.reshape(self.joints.shape).any(axis=2)
        return Run(path=self.path, frames=self.frames, fps=self.fps, joints=joints, body=self.body,
                   summary=self.summary, poses=poses, fitness=self.fitness, observation_ms=self.observation_ms,
                   optimisation_ms=self.optimisation_ms, filled=filled, smoothing=smoothing, max_gap=max_gap)


def _fps(summary: dict, run_dir: Path, fps: float | None) -> float:
    if fps is not None:
        if not (np.isfinite(fps) and fps > 0):
            raise RunError(f"--fps must be a positive number, got {fps}")
        return float(fps)
    if isinstance(summary.get("fps"), (int, float)) and summary["fps"] > 0:
        return float(summary["fps"])
    take = summary.get("take")
    if take and Path(take).exists():
        from ..world.take import load_take

        return float(load_take(take).fps)
    raise RunError(f"{run_dir}: the frame rate is unknown (summary.json has no fps and the take "
                   f"{take or '(none named)'} is not there); pass --fps")


def _body(run_dir: Path, summary: dict) -> Body | None:
    if (run_dir / "body.toml").exists():
        return load_body(run_dir / "body.toml")
    take = summary.get("take")
    if take and Path(take).exists():
        from ..runs.whole_take import take_body
        from ..world.take import load_take

        try:
            return take_body(load_take(take))
        except ValueError as exc:
            log.warning("%s: no body.toml and the take's body is unavailable (%s)", run_dir, exc)
    return None


def _checkpoint(path: Path, frames: int) -> dict | None:
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            data = {k: np.array(z[k], dtype=np.float64) for k in
                    ("poses", "joints", "fitness", "observation_ms", "optimisation_ms")}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise RunError(f"{path}: unreadable checkpoint ({exc})") from None
    n = len(data["poses"])
    if data["poses"].ndim != 2 or data["poses"].shape[1] != LAYOUT.size:
        raise RunError(f"{path}: pose vectors have shape {data['poses'].shape}, expected (T, {LAYOUT.size})")
    if any(len(v) != n for v in data.values()):
        raise RunError(f"{path}: arrays of different lengths")
    if n < frames:
        raise RunError(f"{path}: holds {n} frames but poses.csv has {frames}; the run was interrupted "
                       f"after writing poses.csv — rerun the same track command to finish it")
    return {k: v[:frames] for k, v in data.items()}


@dataclass(frozen=True)
class Person:
    """One person of a run: ``id`` (0, 1, ...), their ``run``, ``colour`` ``#rrggbb`` and
    ``folder`` (``person<k>``, or ``.`` for a single-person run folder)."""

    id: int
    run: Run
    colour: str
    folder: str = "."

    def with_run(self, run: Run) -> "Person":
        return Person(self.id, run, self.colour, self.folder)


def people_entries(run_dir: Path, summary: dict) -> list[dict] | None:
    """The checked ``people`` entries of a multi-person run's summary, or None for a
    single-person run (no ``people`` key, or one entry with folder ``.``)."""
    people = summary.get(PEOPLE_KEY)
    where = run_dir / SUMMARY
    if people is None:
        return None
    if not isinstance(people, list) or not people:
        raise RunError(f"{where}: {PEOPLE_KEY!r} must be a non-empty list of people, got {people!r}")
    out, seen = [], set()
    for i, entry in enumerate(people):
        if not isinstance(entry, dict):
            raise RunError(f"{where}: {PEOPLE_KEY}[{i}] must be an object, got {entry!r}")
        pid = entry.get("id", 0 if len(people) == 1 else None)
        if isinstance(pid, bool) or not isinstance(pid, int) or pid < 0:
            raise RunError(f"{where}: {PEOPLE_KEY}[{i}].id must be a non-negative integer, got {pid!r}")
        if pid in seen:
            raise RunError(f"{where}: {PEOPLE_KEY}[{i}].id {pid} appears twice")
        seen.add(pid)
        folder = entry.get("folder", person_folder(pid))
        if not isinstance(folder, str) or not folder or Path(folder).is_absolute() or ".." in Path(folder).parts:
            raise RunError(f"{where}: {PEOPLE_KEY}[{i}].folder must name a folder inside the run, got {folder!r}")
        colour = entry.get("colour", person_colour(pid))
        if not (isinstance(colour, str) and len(colour) == 7 and colour[0] == "#"):
            raise RunError(f"{where}: {PEOPLE_KEY}[{i}].colour must be #rrggbb, got {colour!r}")
        out.append({**entry, "id": pid, "folder": folder, "colour": colour})
    if len(out) == 1 and out[0]["folder"] == ".":
        return None
    if any(e["folder"] == "." for e in out):
        raise RunError(f"{where}: folder '.' is only for a run of one person")
    return out


def _single_person(summary: dict) -> tuple[int, str]:
    """Id and colour of a single-person run: its one ``people`` entry's, else its
    ``person`` key (a ``person<k>/`` folder of a multi-person run), else 0."""
    listed = summary.get(PEOPLE_KEY)
    if listed:
        return listed[0]["id"] if "id" in listed[0] else 0, listed[0].get("colour", person_colour(listed[0].get("id", 0)))
    pid = summary.get("person", 0)
    pid = pid if isinstance(pid, int) and not isinstance(pid, bool) and pid >= 0 else 0
    colour = summary.get("colour")
    return pid, colour if isinstance(colour, str) and len(colour) == 7 and colour[0] == "#" else person_colour(pid)


def _run_dir(path: str | os.PathLike) -> Path:
    run_dir = Path(path)
    if not run_dir.is_dir():
        raise RunError(f"{run_dir}: not a run folder (made by swarmcap track --out)")
    return run_dir


def load_people(path: str | os.PathLike, fps: float | None = None) -> list[Person]:
    """Every person of a run folder, by id: the persons of a multi-person run (their
    ``person<k>/`` folders), or the one person (id 0, or the single entry's) of a
    single-person run. ``fps`` overrides the recorded rate."""
    run_dir = _run_dir(path)
    summary = read_summary(run_dir)
    entries = people_entries(run_dir, summary)
    if entries is None:
        pid, colour = _single_person(summary)
        return [Person(pid, _one_run(run_dir, fps), colour, ".")]
    people = []
    for e in sorted(entries, key=lambda e: e["id"]):
        folder = run_dir / e["folder"]
        if not folder.is_dir():
            raise RunError(f"{run_dir / SUMMARY}: person {e['id']}'s folder {folder} is missing")
        people.append(Person(e["id"], _one_run(folder, fps), e["colour"], e["folder"]))
    top = run_dir / POSES
    if top.exists():
        try:
            ids = sorted(read_people_csv(top))
        except ValueError as exc:
            raise RunError(str(exc)) from None
        listed = sorted(e["id"] for e in entries)
        if not set(ids) <= set(listed):
            raise RunError(f"{top}: person ids {', '.join(map(str, ids))} but {run_dir / SUMMARY} lists "
                           f"{', '.join(map(str, listed))}")
    return people


def load_run(path: str | os.PathLike, fps: float | None = None, person: int | None = None) -> Run:
    """Read a run folder of one person (see the module's docstring); ``fps`` overrides the
    recorded rate. A multi-person run folder needs ``person=k`` (or its ``person<k>/``
    folder as ``path``); without, ``RunError`` names the person folders."""
    run_dir = _run_dir(path)
    summary = read_summary(run_dir)
    entries = people_entries(run_dir, summary)
    if entries is None:
        if person is not None:
            pid, _ = _single_person(summary)
            if int(person) != pid:
                raise RunError(f"{run_dir}: a run of one person (id {pid}); there is no person {person}")
        return _one_run(run_dir, fps)
    folders = {e["id"]: e["folder"] for e in entries}
    if person is None:
        listing = ", ".join(str(run_dir / f) for f in folders.values())
        raise RunError(f"{run_dir}: a run of {len(folders)} people; read one of {listing} "
                       f"(or pass --person with one of ids {', '.join(map(str, sorted(folders)))})")
    if int(person) not in folders:
        raise RunError(f"{run_dir}: no person {person}; its people are ids {', '.join(map(str, sorted(folders)))}")
    return _one_run(run_dir / folders[int(person)], fps)


def _one_run(run_dir: Path, fps: float | None) -> Run:
    csv = run_dir / POSES
    if not csv.exists():
        raise RunError(f"{csv}: missing (a run folder holds the poses.csv that swarmcap track writes)")
    try:
        track = read_joints_csv(csv)
    except ValueError as exc:
        raise RunError(str(exc)) from None
    unknown = [n for n in track.names if n not in JOINT_NAMES]
    if unknown:
        raise RunError(f"{csv}: unknown joint names {', '.join(unknown)}; expected {', '.join(JOINT_NAMES)}")
    if track.frames[0] < 0:
        raise RunError(f"{csv}: negative frame index {track.frames[0]}")
    summary = read_summary(run_dir)
    first, last = int(track.frames[0]), int(track.frames[-1])
    frames = np.arange(first, last + 1)
    joints = np.full((len(frames), len(JOINT_NAMES), 3), np.nan)
    joints[track.frames - first] = track.as_model_joints()
    body = _body(run_dir, summary)
    run = Run(path=run_dir, frames=frames, fps=_fps(summary, run_dir, fps), joints=joints, body=body,
              summary=summary, smoothing=Smoothing.parse(summary.get("smoothing", "none")),
              max_gap=int(summary.get("max_gap", DEFAULT_MAX_GAP)))
    ck = _checkpoint(run_dir / CHECKPOINT, last + 1)
    if ck is not None:
        # the checkpoint's rows are frames 0..; poses.csv starts where the person was first tracked
        ck = {k: v[first:] for k, v in ck.items()}
        poses = ck["poses"]
        run.poses = np.where(np.all(np.isfinite(poses), axis=1, keepdims=True), poses, np.nan)
        run.fitness, run.observation_ms, run.optimisation_ms = ck["fitness"], ck["observation_ms"], ck["optimisation_ms"]
        # the checkpoint holds the raw estimates; poses.csv may be smoothed
        run.joints = np.where(np.isfinite(run.poses[:, :1, None]), ck["joints"], np.nan)
    run.filled = np.zeros(run.joints.shape[:2], dtype=bool)
    return run
