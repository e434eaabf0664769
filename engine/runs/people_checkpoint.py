"""What a run of several people needs to go on after an interruption.

``PeopleState`` is everything ``track_people`` holds between two frames: every person's
estimates so far (those whose track ended too), the people still tracked with their last
two poses, the census's counts (``Census.state``), the hull scans and the frames' wall
times. ``save_state`` / ``load_state`` keep it in one ``.npz`` (arrays per person, the rest
as JSON text; nothing pickled), under the key of the run's settings. Since each frame's
random numbers come from ``(seed, person, frame)``, tracking resumed from a state gives the
poses of the uninterrupted run.
"""
from __future__ import annotations

import io
import json
import os
import tomllib
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..world.atomic import write_bytes_atomic
from ..world.body import _from_tables, default_body
from ..world.pose import JOINT_NAMES, LAYOUT
from ..track.tracker import FrameEstimate
from .person_track import PersonResult

#: marks a checkpoint as one of several people (a one-person checkpoint has no such entry)
KIND = "people"
_PER_VIEW = ("overlap", "coverage", "agreement")


@dataclass
class PeopleState:
    """done: frames tracked (0..done-1); people: id -> ``PersonResult`` (``people_run``);
    active: id -> ``Tracker.resume_state()`` of those still tracked; census:
    ``Census.state()``; scans, wall_ms: as in ``PeopleResult``."""

    done: int
    people: dict
    active: dict
    census: dict = field(default_factory=dict)
    scans: list = field(default_factory=list)
    wall_ms: list = field(default_factory=list)


def save_state(path: str | os.PathLike, state: PeopleState, key: str, views: int) -> None:
    """Write ``state`` to ``path`` atomically (views: V, the per-view columns' width)."""
    arrays: dict[str, np.ndarray] = {}
    people = []
    for pid, p in sorted(state.people.items()):
        est = p.estimates
        n = len(est)
        arrays[f"p{pid}_frames"] = np.array([e.frame for e in est], np.int64)
        arrays[f"p{pid}_poses"] = np.array([e.pose for e in est], float).reshape(n, LAYOUT.size)
        arrays[f"p{pid}_joints"] = np.array([e.joints for e in est], float).reshape(n, len(JOINT_NAMES), 3)
        for name in ("fitness", "observation_ms", "optimisation_ms"):
            arrays[f"p{pid}_{name}"] = np.array([getattr(e, name) for e in est], float)
        arrays[f"p{pid}_evaluations"] = np.array([e.evaluations for e in est], np.int64)
        arrays[f"p{pid}_recovery"] = np.array([e.recovery for e in est], dtype="<U8")
        for name in _PER_VIEW:
            arrays[f"p{pid}_{name}"] = np.array([np.full(views, np.nan) if getattr(e, name) is None
                                                 else np.asarray(getattr(e, name), float) for e in est]).reshape(n, views)
        people.append({"id": int(pid), "body": p.body.to_toml(), "start": p.start})
    active = {str(pid): a for pid, a in sorted(state.active.items())}
    doc = {"kind": KIND, "done": int(state.done), "people": people, "active": active, "census": state.census,
           "scans": state.scans, "wall_ms": [float(w) for w in state.wall_ms]}
    buf = io.BytesIO()
    np.savez(buf, key=np.array(key), people_state=np.array(json.dumps(doc)), **arrays)
    write_bytes_atomic(path, buf.getvalue())


def load_state(path: str | os.PathLike, key: str) -> PeopleState | None:
    """The state saved at ``path``, None when there is none; ``ValueError`` naming the file
    when it is unreadable, of one person, or of other settings."""

    path = Path(path)
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            one = "people_state" not in z.files
            if not one:
                saved_key = str(z["key"])
                doc = json.loads(str(z["people_state"]))
                arrays = {k: z[k] for k in z.files if k not in ("key", "people_state")}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: unreadable checkpoint ({exc}); delete it or use --restart to start over") from None
    if one:
        raise ValueError(f"{path}: the checkpoint of a one-person run; use --people 1, another --out, "
                         f"or --restart to start over")
    if saved_key != key:
        raise ValueError(f"{path}: made with other settings or another take; use another --out or --restart "
                         f"to start over")
    try:
        people = {}
        for entry in doc["people"]:
            pid = int(entry["id"])
            body = _from_tables(tomllib.loads(entry["body"]), default_body(), f"{path} (person {pid})")
            person = PersonResult(pid, body, entry["start"])
            for i, frame in enumerate(arrays[f"p{pid}_frames"]):
                per_view = {n: arrays[f"p{pid}_{n}"][i] for n in _PER_VIEW}
                person.add(FrameEstimate(
                    frame=int(frame), pose=arrays[f"p{pid}_poses"][i], joints=arrays[f"p{pid}_joints"][i],
                    fitness=float(arrays[f"p{pid}_fitness"][i]),
                    observation_ms=float(arrays[f"p{pid}_observation_ms"][i]),
                    optimisation_ms=float(arrays[f"p{pid}_optimisation_ms"][i]),
                    evaluations=int(arrays[f"p{pid}_evaluations"][i]), recovery=str(arrays[f"p{pid}_recovery"][i]),
                    **{n: (None if np.all(np.isnan(v)) else v) for n, v in per_view.items()}))
            people[pid] = person
        active = {}
        for pid, a in doc["active"].items():
            LAYOUT.check(np.asarray(a["last"], float), f"person {pid}'s last pose")
            if not {"frame", "previous", "monitor"} <= set(a):
                raise KeyError(f"active.{pid}: frame, last, previous and monitor")
            active[int(pid)] = a
        if set(active) - set(people):
            raise ValueError(f"tracked people {sorted(set(active) - set(people))} have no results")
        return PeopleState(done=int(doc["done"]), people=people, active=active, census=doc.get("census") or {},
                           scans=list(doc.get("scans") or []), wall_ms=list(doc.get("wall_ms") or []))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"{path}: unreadable checkpoint ({exc}); delete it or use --restart to start over") from None
