"""The run folder of several people, from ``track_people``'s result.

The layout is ``swarmcap.world.people_run``'s: ``poses.csv`` with a person column, a
``summary.json`` listing the people (id, frames, colour, folder, height, error, start) with
the identity swaps and what the hull scans found, and a single-person run folder
``person<k>/`` for each (``poses.csv``, ``checkpoint.npz``, ``summary.json``, ``body.toml``),
which ``export``, ``report``, ``render`` and ``opensim`` open as they open one person's run.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..world.people_run import PersonResult as PersonFiles, write_people_run as write_layout
from ..world.take import Take
from .config import TrackerConfig
from .people_run import PeopleResult, PersonResult, take_truths
from .whole_take import TrackResult, _optimisation_counts, track_errors


def person_track_result(take: Take, person: PersonResult, identity: dict | None) -> TrackResult:
    """One person's ``TrackResult`` over their frames of the take, with errors against the
    true person they were matched to where the take has ground truth for everyone."""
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
    truths = take_truths(take)
    if matched is not None and matched < len(truths):
        r.errors = track_errors(truths[matched], frames, r.joints)
    return r


def write_people_run(out: str | os.PathLike, take: Take, config: TrackerConfig, result: PeopleResult,
                     frames: int | None = None, extra_settings: dict | None = None) -> Path:
    """Write ``result`` into ``out`` (see the module docstring); returns ``out``."""
    summary = result.summary()
    entries = {e["id"]: e for e in summary.pop("people")}
    files = []
    for p in result.people:
        if not p.frames:
            continue
        r = person_track_result(take, p, result.identity)
        r.assess(config.warnings, take.cameras.names, w3=config.fitness.w3)
        own = r.summary()
        own.pop("frames", None)
        entry = {k: v for k, v in entries[p.id].items() if k in ("height_mm", "fitness_mean", "start", "error")}
        files.append(PersonFiles(id=p.id, frames=r.frames, joints=r.joints, poses=r.poses, body=p.body,
                                 fitness=r.fitness, observation_ms=r.observation_ms, optimisation_ms=r.optimisation_ms,
                                 summary=own, entry=entry))
    tracking = {k: v for k, v in config.to_dict().items() if k != "warnings"}
    base = {"take": str(Path(take.path).resolve()), "config": tracking, **(extra_settings or {}),
            "fps": take.fps, "frames_total": result.frames, "complete": True, **_optimisation_counts(config),
            **{k: v for k, v in summary.items() if k != "identity_swaps"}}
    return write_layout(out, files, _plain(base), identity_swaps=summary["identity_swaps"])


def _plain(value):
    """``value`` with numpy scalars and arrays as JSON's numbers and lists."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value
