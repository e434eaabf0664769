"""A session of trials on disk: which folders are trials, their settings, their inputs' digest.

A session is a folder of trials in one of these layouts:

- **Pose2Sim** (its ``Demo_Batch``): ``calibration/`` at the top, ``Trial_1/videos/``,
  ``Trial_2/videos/``, ...; a trial may hold its own ``calibration/``;
- **Anipose project**: session folders (nested up to ``MAX_DEPTH`` levels) each with
  ``videos-raw/`` and ``calibration/`` (here or one level up);
- **swarmcap takes**: folders with ``calibration.toml`` and ``views/`` (``swarmcap synth``).

Every subfolder is a trial except ``calibration/``, names starting with ``.`` or ``_`` and
the batch's output folder; a folder that holds no recording but whose subfolders do is
searched further; any other folder is a trial that fails with "no videos".

Settings are layered from the session down to the trial, then the command line: in each
folder on the way, ``swarmcap.toml`` (the tracker's TOML, as ``swarmcap track --config``)
and the ``[swarmcap]`` table of ``Config.toml`` / ``config.toml`` (Pose2Sim's and Anipose's
own files; their other tables are theirs and ignored) are merged over what came before.
"""
from __future__ import annotations

import hashlib
import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from ..net.settings import Settings
from ..world.trials import find_trial_layout

#: Folders searched below the session for trials (Anipose nests sessions).
MAX_DEPTH = 3
#: Settings files read in each folder from the session down to the trial, in this order.
SETTINGS_FILES = ("Config.toml", "config.toml", "swarmcap.toml")
#: Names in a trial folder that a take is read from (its inputs, digested to skip done trials).
INPUT_NAMES = ("calibration.toml", "views", "background", "masks", "meta.toml", "init.csv", "body.toml",
               "ground_truth.csv", "videos", "videos-raw", "images", "intri.yml", "extri.yml", "calibration",
               "CALIB")


class SessionError(ValueError):
    """The session folder itself cannot be read (not a folder, no trials, a bad settings file at its top)."""


@dataclass(frozen=True)
class Trial:
    """One trial of a session: ``name`` (its path below the session, ``/``-separated),
    its folder, the settings files on the way down to it and, when it cannot be a
    recording at all, ``error``."""

    name: str
    path: Path
    settings: tuple[Path, ...] = ()
    error: str | None = None


def is_recording(folder: Path) -> bool:
    """Whether ``folder`` is laid out as one recording (``load_take`` would try to open it)."""
    if (folder / "calibration.toml").is_file() and (folder / "views").is_dir():
        return True
    if (folder / "CALIB").is_dir() and any(folder.glob("CAM*")):
        return True
    return find_trial_layout(folder) is not None


def _skipped(folder: Path, out: Path | None) -> bool:
    if folder.name.startswith((".", "_")) or folder.name == "calibration":
        return True
    if out is not None:
        try:
            resolved = folder.resolve()
            return resolved == out or out in resolved.parents
        except OSError:
            return True
    return False


def _subfolders(folder: Path, out: Path | None) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_dir() and not _skipped(p, out))


def _holds_recordings(folder: Path, out: Path | None, depth: int) -> bool:
    if depth >= MAX_DEPTH:
        return False
    return any(is_recording(p) or _holds_recordings(p, out, depth + 1) for p in _subfolders(folder, out))


def settings_chain(session: Path, folder: Path) -> tuple[Path, ...]:
    """The settings files in every folder from ``session`` down to ``folder``, top first."""
    parts = folder.relative_to(session).parts
    chain: list[Path] = []
    for k in range(len(parts) + 1):
        base = session.joinpath(*parts[:k])
        names = {p.name for p in base.iterdir() if p.is_file()}
        chain += [base / n for n in SETTINGS_FILES if n in names]
    return tuple(chain)


def find_trials(session: str | os.PathLike, out: str | os.PathLike | None = None) -> list[Trial]:
    """The trials of ``session`` in name order (see the module's rules); ``out``: the
    batch's output folder, never taken for a trial."""
    root = Path(session)
    if not root.is_dir():
        raise SessionError(f"{root}: not a session folder")
    out_resolved = Path(out).resolve() if out is not None else None
    if is_recording(root):
        return [Trial(root.name, root, settings_chain(root, root))]
    trials: list[Trial] = []

    def walk(folder: Path, depth: int) -> None:
        for sub in _subfolders(folder, out_resolved):
            name = sub.relative_to(root).as_posix()
            if is_recording(sub):
                trials.append(Trial(name, sub, settings_chain(root, sub)))
            elif _holds_recordings(sub, out_resolved, depth + 1):
                walk(sub, depth + 1)
            else:
                trials.append(Trial(name, sub, settings_chain(root, sub),
                                    error=f"{sub}: no videos (a trial needs videos/ with calibration/ here or in "
                                          f"the session above, videos-raw/ for Anipose, or calibration.toml and "
                                          f"views/ for a swarmcap take)"))

    walk(root, 0)
    if not trials:
        raise SessionError(f"{root}: no trials (subfolders with videos/, videos-raw/ or views/)")
    return trials


# ---------------------------------------------------------------- settings

def read_settings_file(path: Path, whole: bool = False) -> dict:
    """The tracker tables of one settings file: all of ``swarmcap.toml`` (or of any file when
    ``whole``), the ``[swarmcap]`` table of a Pose2Sim/Anipose ``Config.toml``. The error names the file."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: cannot read settings: {exc}") from None
    if not whole and path.name != "swarmcap.toml":
        data = data.get("swarmcap", {})
        if not isinstance(data, dict):
            raise ValueError(f"{path}: [swarmcap] must be a table of tracker settings")
    Settings.from_tables(data, str(path))       # each file checked alone (every table), so the error names it
    return data


def merge_tables(base: Mapping, over: Mapping) -> dict:
    """``over``'s tables merged key by key over ``base``'s (one level of tables, as the tracker's TOML)."""
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in base.items()}
    for k, v in over.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def layered_tables(files: tuple[Path, ...], command_line: Mapping | None = None) -> dict:
    """Tables of ``files`` (top first) merged in order, then ``command_line``'s over them."""
    tables: dict = {}
    for path in files:
        tables = merge_tables(tables, read_settings_file(path))
    return merge_tables(tables, command_line or {})


# ---------------------------------------------------------------- digest of the inputs

def _files_below(path: Path):
    if path.is_file():
        yield path
    elif path.is_dir():
        for dirpath, dirnames, filenames in os.walk(path):
            dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
            for f in sorted(filenames):
                if not f.startswith("."):
                    yield Path(dirpath) / f


def input_files(trial: Trial, session: Path) -> list[Path]:
    """The files a trial is read from: its recording's inputs (``INPUT_NAMES``), the session's
    ``calibration/`` when the trial has none, and its settings files."""
    paths = [trial.path / n for n in INPUT_NAMES]
    paths += sorted(trial.path.glob("CAM*")) + sorted(trial.path.glob("FG*"))
    if not (trial.path / "calibration").exists() and (trial.path.parent / "calibration").is_dir():
        paths.append(trial.path.parent / "calibration")
    files = [f for p in paths for f in _files_below(p)]
    return files + list(trial.settings)


def digest(files: list[Path], settings: Mapping) -> str:
    """SHA-256 (hex, 20 digits) of the files' paths, sizes and modification times and of ``settings``
    (JSON): what decides whether a finished trial is still up to date."""
    h = hashlib.sha256()
    for f in files:
        st = f.stat()
        h.update(f"{f.resolve()}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    h.update(json.dumps(settings, sort_keys=True, default=str).encode())
    return h.hexdigest()[:20]
