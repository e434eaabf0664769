"""The run folder: the one contract of what a run writes, for every writer and reader.

A run folder of one person holds

- ``poses.csv`` (``POSES``): the joints, ``frame,person,joint,x,y,z`` (mm, person 0,
  ``swarmcap.world.joints_csv``);
- ``summary.json`` (``SUMMARY``): settings, timings, warnings, errors;
- ``checkpoint.npz`` (``CHECKPOINT``): per-frame poses, joints, fitness and timings, what
  resuming and the exports need (rows are frames 0.., NaN where nothing was tracked);
- ``body.toml`` (``BODY``): the body that was tracked;
- ``start/`` (``START``): the start's plates and report, kept for resuming; ``live.csv``
  (``LIVE``): a live session's per-group timings; ``report.html`` (``REPORT``).

A run folder of several people holds

- ``poses.csv``: every person's joints, ``frame,person,joint,x,y,z``;
- ``person<k>/`` for each person id ``k``: a complete single-person run folder as above;
- ``summary.json``: the run's settings and ``"people": [{"id", "folder", "first_frame",
  "last_frame", "frames", "colour"}, ...]`` and ``"identity_swaps"`` (an int, or null
  when unknown).

A single-person run folder has no ``people`` key (or a list of one entry with folder
``"."``). Every file is written atomically (``swarmcap.world.atomic``): a reader sees the
old file or the new one. Writers: ``write_summary``, ``write_poses``,
``write_people_poses``, ``write_checkpoint``, ``write_people_layout``; readers:
``read_summary``, ``read_checkpoint`` (``swarmcap.export.run`` builds on them); bad files
raise ``RunError`` naming the file.
"""
from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..world.atomic import write_bytes_atomic, write_text_atomic
from ..world.body import Body
from ..world.joints_csv import joints_csv_text, people_csv_text
from ..world.pose import JOINT_NAMES, LAYOUT

POSES = "poses.csv"
SUMMARY = "summary.json"
CHECKPOINT = "checkpoint.npz"
BODY = "body.toml"
START = "start"
LIVE = "live.csv"
REPORT = "report.html"

#: The summary key listing the people of a multi-person run folder.
PEOPLE_KEY = "people"
#: The summary key counting the frames where two tracked people's identities swapped.
SWAPS_KEY = "identity_swaps"
#: Person colours, "#rrggbb": the Okabe-Ito palette (distinct under the common colour-vision
#: deficiencies) without its black; person k wears entry k modulo its length.
PERSON_COLOURS: tuple[str, ...] = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442")


class RunError(ValueError):
    """A run folder is missing a file or holds an inconsistent one; the message names it."""


def write_summary(folder: str | os.PathLike, summary: Mapping, default=None) -> Path:
    """``summary.json`` of ``folder`` (a JSON object, indented), atomically; returns its path.
    ``default``: as ``json.dumps``'s, for values JSON does not know (none by default: such a
    value is an error, not a string)."""
    path = Path(folder) / SUMMARY
    write_text_atomic(path, json.dumps(dict(summary), indent=2, default=default) + "\n")
    return path


def read_summary(folder: str | os.PathLike, required: bool = False) -> dict:
    """``summary.json`` of ``folder`` as a dict; ``{}`` when there is none (``RunError`` when
    ``required``), ``RunError`` naming the file when it is unreadable or not an object."""
    path = Path(folder) / SUMMARY
    if not path.exists():
        if required:
            raise RunError(f"{path}: no summary.json (is this a run folder of swarmcap track?)")
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunError(f"{path}: unreadable summary ({exc})") from None
    if not isinstance(data, dict):
        raise RunError(f"{path}: expected a JSON object")
    return data


def update_summary(folder: str | os.PathLike, sections: Mapping, default=None) -> Path:
    """``summary.json`` of ``folder`` with ``sections`` (key -> JSON value) added or replaced,
    atomically (``RunError`` when there is no readable summary to update)."""
    return write_summary(folder, {**read_summary(folder, required=True), **dict(sections)}, default=default)


def write_poses(folder: str | os.PathLike, joints: np.ndarray, frames, person: int = 0) -> Path:
    """``poses.csv`` of one person: joints ``(T, 15, 3)`` mm at ``frames`` ``(T,)``, their id
    ``person`` in its person column."""
    path = Path(folder) / POSES
    write_text_atomic(path, joints_csv_text(joints, JOINT_NAMES, frames, person=person))
    return path


def write_people_poses(folder: str | os.PathLike, people: Mapping[int, tuple[np.ndarray, Sequence[int]]]) -> Path:
    """``poses.csv`` of several people: person id -> (joints ``(T, 15, 3)`` mm, frames ``(T,)``)."""
    path = Path(folder) / POSES
    write_text_atomic(path, people_csv_text(dict(people)))
    return path


def write_checkpoint(folder: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> Path:
    """``checkpoint.npz`` of ``folder`` from named arrays (a ``key`` array names the settings
    it belongs to), atomically."""
    path = Path(folder) / CHECKPOINT
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    write_bytes_atomic(path, buf.getvalue())
    return path


def read_checkpoint(folder: str | os.PathLike) -> dict[str, np.ndarray] | None:
    """The arrays of ``checkpoint.npz`` of ``folder``, None when there is none; ``RunError``
    naming the file when it is unreadable."""
    path = Path(folder) / CHECKPOINT
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise RunError(f"{path}: unreadable checkpoint ({exc})") from None


def person_folder(person: int) -> str:
    """The folder name of person ``person``'s run inside a multi-person run: ``person<k>``."""
    return f"person{int(person)}"


def person_colour(person: int) -> str:
    """Person ``person``'s colour as ``#rrggbb`` (``PERSON_COLOURS``)."""
    return PERSON_COLOURS[int(person) % len(PERSON_COLOURS)]


def colour_bgr(colour: str) -> tuple[int, int, int]:
    """``#rrggbb`` as an OpenCV (B, G, R) tuple of 0..255; ``ValueError`` naming a malformed one."""
    text = str(colour)
    if len(text) != 7 or text[0] != "#":
        raise ValueError(f"colour must be #rrggbb, got {colour!r}")
    try:
        r, g, b = (int(text[i:i + 2], 16) for i in (1, 3, 5))
    except ValueError:
        raise ValueError(f"colour must be #rrggbb, got {colour!r}") from None
    return b, g, r


@dataclass(frozen=True)
class PersonFiles:
    """One person's results for ``write_people_layout``.

    id: the person id (0, 1, ...). frames: ``(T,)`` take frame indices, ascending, >= 0.
    joints: ``(T, 15, 3)`` mm, NaN where untracked. poses: ``(T, 27)`` pose vectors (mm,
    radians) or None (then no ``checkpoint.npz`` is written). body: the person's body or
    None. fitness, observation_ms, optimisation_ms: ``(T,)`` or None (NaN in the
    checkpoint). summary: extra keys for the person's ``summary.json``; entry: extra keys
    of their entry in the top one.
    """

    id: int
    frames: np.ndarray
    joints: np.ndarray
    poses: np.ndarray | None = None
    body: Body | None = None
    fitness: np.ndarray | None = None
    observation_ms: np.ndarray | None = None
    optimisation_ms: np.ndarray | None = None
    summary: Mapping = field(default_factory=dict)
    #: extra keys of the person's entry in the top ``summary.json`` (height, error, start, ...)
    entry: Mapping = field(default_factory=dict)
    #: ``(T, 15, 3)`` mm: the raw estimates' joints for ``checkpoint.npz`` when ``joints``
    #: (``poses.csv``) are smoothed; None: ``joints``
    raw_joints: np.ndarray | None = None

    def checked(self) -> "PersonFiles":
        if isinstance(self.id, bool) or not isinstance(self.id, (int, np.integer)) or self.id < 0:
            raise ValueError(f"person id must be a non-negative integer, got {self.id!r}")
        frames = np.asarray(self.frames)
        T = len(frames)
        if frames.ndim != 1 or T == 0 or not np.issubdtype(frames.dtype, np.integer):
            raise ValueError(f"person {self.id}: frames must be (T,) integers, T >= 1, got {frames.shape} "
                             f"{frames.dtype}")
        if frames[0] < 0 or np.any(np.diff(frames) <= 0):
            raise ValueError(f"person {self.id}: frames must be ascending take frame indices >= 0")
        if np.shape(self.joints) != (T, len(JOINT_NAMES), 3):
            raise ValueError(f"person {self.id}: joints must have shape ({T}, {len(JOINT_NAMES)}, 3), "
                             f"got {np.shape(self.joints)}")
        if self.raw_joints is not None and np.shape(self.raw_joints) != (T, len(JOINT_NAMES), 3):
            raise ValueError(f"person {self.id}: raw_joints must have shape ({T}, {len(JOINT_NAMES)}, 3), "
                             f"got {np.shape(self.raw_joints)}")
        if self.poses is not None and np.shape(self.poses) != (T, LAYOUT.size):
            raise ValueError(f"person {self.id}: poses must have shape ({T}, {LAYOUT.size}), got {np.shape(self.poses)}")
        for name in ("fitness", "observation_ms", "optimisation_ms"):
            v = getattr(self, name)
            if v is not None and np.shape(v) != (T,):
                raise ValueError(f"person {self.id}: {name} must have shape ({T},), got {np.shape(v)}")
        return self


def _checkpoint_arrays(p: PersonFiles) -> dict[str, np.ndarray]:
    """The single-person checkpoint: rows are frames 0..last, NaN where ``p`` has none."""
    n = int(p.frames[-1]) + 1
    rows = np.asarray(p.frames)

    def column(values, width=None):
        shape = (n,) if width is None else (n, *width)
        out = np.full(shape, np.nan)
        if values is not None:
            out[rows] = values
        return out

    return {"key": np.array(f"people-run person {p.id}"), "poses": column(p.poses, (LAYOUT.size,)),
            "joints": column(p.joints if p.raw_joints is None else p.raw_joints, (len(JOINT_NAMES), 3)),
            "fitness": column(p.fitness), "observation_ms": column(p.observation_ms),
            "optimisation_ms": column(p.optimisation_ms)}


def people_entry(p: PersonFiles) -> dict:
    """The person's entry in the top ``summary.json``'s ``people`` list."""
    tracked = np.all(np.isfinite(np.asarray(p.joints, float)), axis=(1, 2))
    return {"id": int(p.id), "folder": person_folder(p.id), "first_frame": int(p.frames[0]),
            "last_frame": int(p.frames[-1]), "frames": int(tracked.sum()), "colour": person_colour(p.id)}


def write_people_layout(out: str | os.PathLike, people: Sequence[PersonFiles], summary: Mapping | None = None,
                     identity_swaps: int | None = None) -> Path:
    """Write a multi-person run folder (see the module docstring) into ``out``; returns it.

    summary: the run's keys (settings, ``take``, ``fps``, ``smoothing``, ...), copied into
    the top and every person's ``summary.json``. Every file is written atomically, the
    top ``summary.json`` last, so a reader never sees people whose folders are unwritten.
    """
    people = [p.checked() for p in people]
    if not people:
        raise ValueError("write_people_layout needs at least one person")
    ids = [int(p.id) for p in people]
    if len(set(ids)) != len(ids):
        raise ValueError(f"person ids must be distinct, got {ids}")
    if identity_swaps is not None and (isinstance(identity_swaps, bool) or int(identity_swaps) != identity_swaps
                                       or identity_swaps < 0):
        raise ValueError(f"identity_swaps must be a non-negative integer or None, got {identity_swaps!r}")
    base = dict(summary or {})
    base.pop(PEOPLE_KEY, None)
    out = Path(out)
    people = sorted(people, key=lambda p: p.id)
    for p in people:
        folder = out / person_folder(p.id)
        folder.mkdir(parents=True, exist_ok=True)
        if p.poses is not None:
            write_checkpoint(folder, _checkpoint_arrays(p))
        write_poses(folder, p.joints, p.frames, person=p.id)
        if p.body is not None:
            p.body.save(folder / "body.toml")
        entry = people_entry(p)
        own = {**base, **dict(p.summary), "person": entry["id"], "first_frame": entry["first_frame"],
               "last_frame": entry["last_frame"], "frames": entry["frames"], "colour": entry["colour"]}
        write_summary(folder, own)
    write_people_poses(out, {p.id: (p.joints, p.frames) for p in people})
    top = {**base, PEOPLE_KEY: [{**dict(p.entry), **people_entry(p)} for p in people],
           SWAPS_KEY: None if identity_swaps is None else int(identity_swaps)}
    write_summary(out, top)
    return out
