"""The run folder of several people, as ``swarmcap track`` writes it.

    OUT/poses.csv            frame,person,joint,x,y,z (mm), every person
    OUT/summary.json         settings, the people (id, frames, colour, folder), identity swaps,
                             ms per frame, what the hull scans found
    OUT/person<k>/           person k's own single-person run folder: poses.csv,
                             checkpoint.npz, summary.json, body.toml

Every command that reads a run (export, report, render, opensim) opens ``person<k>/`` as
it opens a single-person run. Each file is written atomically.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..world.atomic import write_text_atomic
from ..world.pose import JOINT_NAMES, LAYOUT
from ..world.take import Take
from .config import TrackerConfig
from .people_run import PeopleResult, PersonResult
from .whole_take import TrackResult, TrackRun, ground_truth_errors

#: colours of persons 0, 1, 2, ... (Okabe-Ito: told apart with every common colour blindness)
PERSON_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000")


def person_colour(person: int) -> str:
    return PERSON_COLOURS[int(person) % len(PERSON_COLOURS)]


def person_folder(person: int) -> str:
    return f"person{int(person)}"


def people_csv_text(people: list[tuple[int, np.ndarray, np.ndarray]]) -> str:
    """``frame,person,joint,x,y,z`` rows of ``(id, frames (T,), joints (T, 15, 3) mm)``,
    by frame then person; missing joints are left out."""
    rows = []
    for pid, frames, joints in people:
        for f, J in zip(frames, joints):
            for name, p in zip(JOINT_NAMES, J):
                if np.all(np.isfinite(p)):
                    rows.append((int(f), int(pid), name, p))
    rows.sort(key=lambda r: (r[0], r[1]))
    lines = ["frame,person,joint,x,y,z"]
    lines += [f"{f},{pid},{n},{p[0]:.2f},{p[1]:.2f},{p[2]:.2f}" for f, pid, n, p in rows]
    return "\n".join(lines) + "\n"


def person_track_result(take: Take, person: PersonResult, identity: dict | None) -> TrackResult:
    """One person's ``TrackResult`` (their frames of the take; errors against the true
    person they were matched to, where the take has ground truth for everyone)."""
    frames = np.asarray(person.frames, int)
    est = person.estimates
    V = len(take.cameras)

    def per_view(name):
        return np.array([np.full(V, np.nan) if getattr(e, name) is None else np.asarray(getattr(e, name), float)
                         for e in est]).reshape(len(est), V)

    r = TrackResult(frames=frames, poses=person.poses, joints=person.joints, fitness=person.fitness,
                    observation_ms=person.column("observation_ms"), optimisation_ms=person.column("optimisation_ms"),
                    recovery=np.array([e.recovery for e in est], dtype="<U8"), start=person.start,
                    overlap=per_view("overlap"), coverage=per_view("coverage"), agreement=per_view("agreement"))
    matched = None if identity is None else identity["matched"].get(str(person.id))
    if matched is not None and take.people_truth:
        from .metrics import frame_errors

        truth = take.people_truth[matched]
        gt = truth.as_model_joints()
        index = {int(f): i for i, f in enumerate(truth.frames)}
        t = np.full_like(r.joints, np.nan)
        for i, f in enumerate(frames):
            if int(f) in index:
                t[i] = gt[index[int(f)]]
        r.errors = frame_errors(r.joints, t)
    elif matched is not None:
        r.errors = ground_truth_errors(take, frames, r.joints)
    return r


def write_people_run(out: str | os.PathLike, take: Take, config: TrackerConfig, result: PeopleResult,
                     frames: int | None = None, extra_settings: dict | None = None) -> Path:
    """Write ``result`` into ``out`` (see the module docstring); returns ``out``."""
    out = Path(out)
    listed = []
    csv = []
    for p in result.people:
        folder = out / person_folder(p.id)
        run = TrackRun(folder, take, config, frames, extra_settings={**(extra_settings or {}), "person": p.id})
        run.body = p.body
        r = person_track_result(take, p, result.identity)
        run.save(r, final=True)
        csv.append((p.id, r.frames, r.joints))
        listed.append({"id": p.id, "folder": person_folder(p.id), "colour": person_colour(p.id),
                       "first_frame": int(r.frames[0]) if len(r.frames) else None,
                       "last_frame": int(r.frames[-1]) if len(r.frames) else None, "frames": int(len(r.frames))})
    write_text_atomic(out / "poses.csv", people_csv_text(csv))
    summary = result.summary()
    for entry, folder in zip(summary["people"], listed):
        entry.update(folder)
    tracking = {k: v for k, v in config.to_dict().items() if k != "warnings"}
    doc = {"take": str(Path(take.path).resolve()), "config": tracking, **(extra_settings or {}),
           "fps": take.fps, "frames_total": result.frames, "complete": True, **summary}
    write_text_atomic(out / "summary.json", json.dumps(doc, indent=2, default=_plain) + "\n")
    return out


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON: {type(value).__name__}")
