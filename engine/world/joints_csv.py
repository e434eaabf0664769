"""Named 3D joints per frame in CSV: header ``frame,person,joint,x,y,z`` (mm, world frame).

``person`` is an integer id (0, 1, ...) of the person the joint belongs to; a file of one
person holds 0 there. Files of the older layout ``frame,joint,x,y,z`` (no person column)
are read as person 0, and ``person=None`` writes that layout.
"""
from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .atomic import write_text_atomic
from .pose import JOINT_NAMES

HEADER = ("frame", "person", "joint", "x", "y", "z")
#: the layout without a person column (one person, id 0)
HEADER_ONE = ("frame", "joint", "x", "y", "z")


@dataclass(frozen=True)
class JointTrack:
    """Joints of several frames.

    frames: ``(T,)`` frame indices, ascending. names: joint names. joints: ``(T, J, 3)``
    mm, NaN where a joint is absent in a frame.
    """

    frames: np.ndarray
    names: tuple[str, ...]
    joints: np.ndarray

    def as_model_joints(self) -> np.ndarray:
        """``(T, 15, 3)`` in ``JOINT_NAMES`` order, NaN for joints this track lacks."""
        out = np.full((len(self.frames), len(JOINT_NAMES), 3), np.nan)
        for j, name in enumerate(JOINT_NAMES):
            if name in self.names:
                out[:, j] = self.joints[:, self.names.index(name)]
        return out

    def frame(self, index: int) -> dict[str, np.ndarray]:
        """Joints present at frame ``index`` as ``name -> (3,)``."""
        rows = np.flatnonzero(self.frames == index)
        if len(rows) == 0:
            raise KeyError(f"frame {index} is not in this joint track (frames {self.frames[0]}..{self.frames[-1]})")
        j = self.joints[rows[0]]
        return {n: j[k] for k, n in enumerate(self.names) if np.all(np.isfinite(j[k]))}


def _checked(joints: np.ndarray, names: Sequence[str], frames: Sequence[int] | None) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(joints, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (len(names), 3):
        raise ValueError(f"joints must have shape (T, {len(names)}, 3), got {np.shape(joints)}")
    frames = np.arange(len(arr)) if frames is None else np.asarray(frames)
    if len(frames) != len(arr):
        raise ValueError(f"{len(frames)} frame indices for {len(arr)} frames of joints")
    return arr, frames


def _check_person(person) -> int:
    if isinstance(person, bool) or not isinstance(person, (int, np.integer)) or person < 0:
        raise ValueError(f"person must be a non-negative integer id, got {person!r}")
    return int(person)


def joints_csv_text(joints: np.ndarray, names: Sequence[str] = JOINT_NAMES, frames: Sequence[int] | None = None,
                    person: int | None = 0) -> str:
    """The CSV text of one person's joints ``(T, J, 3)`` mm (or ``(J, 3)``), NaN entries skipped.

    frames: ``(T,)`` frame indices (default 0..T-1). person: the id in the ``person``
    column; None writes the older ``frame,joint,x,y,z`` layout.
    """
    if person is None:
        arr, frames = _checked(joints, names, frames)
        buf = io.StringIO()
        buf.write(",".join(HEADER_ONE) + "\n")
        for f, row in zip(frames, arr):
            for name, p in zip(names, row):
                if np.all(np.isfinite(p)):
                    buf.write(f"{int(f)},{name},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f}\n")
        return buf.getvalue()
    return people_csv_text({person: (joints, frames)}, names)


def people_csv_text(people: Mapping[int, tuple[np.ndarray, Sequence[int] | None]],
                    names: Sequence[str] = JOINT_NAMES) -> str:
    """The CSV text of several people: ``{id: (joints (T, J, 3) mm, frames (T,) or None)}``.

    Rows are ordered by frame, then person id, then joint; NaN entries are skipped.
    """
    checked = {}
    for pid, (joints, frames) in people.items():
        pid = _check_person(pid)
        checked[pid] = _checked(joints, names, frames)
    buf = io.StringIO()
    buf.write(",".join(HEADER) + "\n")
    order = sorted((int(f), pid, t) for pid, (_, frames) in checked.items() for t, f in enumerate(frames))
    for f, pid, t in order:
        for name, p in zip(names, checked[pid][0][t]):
            if np.all(np.isfinite(p)):
                buf.write(f"{f},{pid},{name},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f}\n")
    return buf.getvalue()


def write_joints_csv(path: str | os.PathLike, joints: np.ndarray, names: Sequence[str] = JOINT_NAMES,
                     frames: Sequence[int] | None = None, person: int | None = 0) -> None:
    """Write one person's joints ``(T, J, 3)`` mm atomically, skipping NaN entries."""
    write_text_atomic(path, joints_csv_text(joints, names, frames, person=person))


def write_people_csv(path: str | os.PathLike, people: Mapping[int, tuple[np.ndarray, Sequence[int] | None]],
                     names: Sequence[str] = JOINT_NAMES) -> None:
    """Write several people's joints atomically (``people_csv_text``)."""
    write_text_atomic(path, people_csv_text(people, names))


def read_people_csv(path: str | os.PathLike) -> dict[int, JointTrack]:
    """Every person's joints in a ``frame,person,joint,x,y,z`` (or ``frame,joint,x,y,z``,
    all person 0) file, by person id in ascending order; errors name the file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read joints: {exc}") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    got = tuple(h.strip() for h in header or [])
    if got not in (HEADER, HEADER_ONE):
        raise ValueError(f"{path}: line 1: header must be {','.join(HEADER)} (or {','.join(HEADER_ONE)}), "
                         f"got {','.join(header or [])!r}")
    with_person = got == HEADER
    width = len(got)
    records: dict[int, dict[int, dict[str, tuple[float, float, float]]]] = {}
    names: dict[int, list[str]] = {}
    for lineno, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != width:
            raise ValueError(f"{path}: line {lineno}: expected {width} fields ({','.join(got)}), got {len(row)}")
        if with_person:
            try:
                person = int(row[1])
            except ValueError:
                raise ValueError(f"{path}: line {lineno}: person must be a non-negative integer id, "
                                 f"got {row[1]!r}") from None
            if person < 0:
                raise ValueError(f"{path}: line {lineno}: person must be a non-negative integer id, got {row[1]!r}")
            row = [row[0], *row[2:]]
        else:
            person = 0
        try:
            frame = int(row[0])
            xyz = tuple(float(v) for v in row[2:5])
        except ValueError:
            raise ValueError(f"{path}: line {lineno}: frame must be an integer and x,y,z numbers, got {row}") from None
        if not all(math.isfinite(v) for v in xyz):
            raise ValueError(f"{path}: line {lineno}: non-finite coordinate {row[2:5]}")
        name = row[1].strip()
        if not name:
            raise ValueError(f"{path}: line {lineno}: empty joint name")
        known = names.setdefault(person, [])
        if name not in known:
            known.append(name)
        records.setdefault(person, {}).setdefault(frame, {})[name] = xyz
    if not records:
        raise ValueError(f"{path}: no joints")
    out = {}
    for person in sorted(records):
        recs, order = records[person], names[person]
        frames = np.array(sorted(recs))
        joints = np.full((len(frames), len(order), 3), np.nan)
        for t, f in enumerate(frames):
            for name, xyz in recs[f].items():
                joints[t, order.index(name)] = xyz
        out[person] = JointTrack(frames=frames, names=tuple(order), joints=joints)
    return out


def read_joints_csv(path: str | os.PathLike, person: int | None = None) -> JointTrack:
    """One person's joints from a joints CSV (see ``read_people_csv``); errors name the file and line.

    person: the id to read; None reads a file of one person (whatever its id) and refuses
    one of several, naming them.
    """
    people = read_people_csv(path)
    if person is None:
        if len(people) > 1:
            raise ValueError(f"{path}: holds {len(people)} people (ids {', '.join(map(str, people))}); "
                             f"read one with person=ID or all with read_people_csv")
        return next(iter(people.values()))
    if person not in people:
        raise ValueError(f"{path}: no person {person} (ids {', '.join(map(str, people))})")
    return people[person]
