"""One trial of ``swarmcap batch``, as one task: track, export, OpenSim, report, then publish.

The task runs wherever dask puts it (a worker of the embedded ``LocalCluster`` or a
``dask worker`` on another node), so it takes only plain values (``TrialTask``) and the
paths must mean the same files there (shared storage).

Everything is written into ``OUT/.partial/<trial>-<digest>/`` (a ``TrackRun`` folder, so a
retried or rerun trial resumes from its checkpoint) and moved to ``OUT/<trial>/`` in one
rename once complete, with ``trial.json`` (the record of the row in ``session.csv``).
When a finished folder of the same digest is already there (two attempts of one trial),
the later one is dropped: a trial's outputs are never written twice.
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import time
import traceback
import uuid
from dataclasses import dataclass, fields
from pathlib import Path

from ..world.atomic import write_text_atomic

#: The record of a finished trial, beside its outputs.
RECORD = "trial.json"
#: One line per attempt (worker, time) in the trial's partial folder.
ATTEMPTS = "attempts.txt"
PARTIAL = ".partial"


@dataclass(frozen=True, kw_only=True)
class TrialOutputs:
    """What every trial of a batch makes: the first ``frames`` frames tracked (None: all),
    with ``calibration`` instead of the trial's own, poses smoothed by ``smooth``, the
    ``exports`` of ``swarmcap export``, OpenSim's scaling and IK for ``mass_kg`` when
    ``opensim``, and a report with ``report`` overlay frames (None: no report)."""

    frames: int | None = None
    calibration: str | None = None
    smooth: str = "none"
    exports: tuple[str, ...] = ()
    opensim: bool = False
    mass_kg: float = 70.0
    report: int | None = 2

    def outputs(self) -> dict:
        """These fields alone (of a subclass too), JSON-ready: what a trial's digest covers."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in fields(TrialOutputs)}


@dataclass(frozen=True, kw_only=True)
class TrialTask(TrialOutputs):
    """What a worker needs to run one trial: plain values only (sent by pickle within the cluster).

    tables: the layered tracker settings (session -> trial -> command line), ``source``
    naming their files; frames: the first N frames or None for all; exports: formats of
    ``swarmcap export``; opensim: run OpenSim's scaling and IK; report: write report.html
    with this many overlay frames (None: no report); threads: PoCL threads of the worker
    process (None: leave the worker's own ``POCL_MAX_PTHREAD_COUNT``).
    """

    name: str
    path: str
    out: str
    digest: str
    tables: dict
    source: str
    threads: int | None = None

    @property
    def final(self) -> Path:
        return Path(self.out) / self.name

    @property
    def partial(self) -> Path:
        return Path(self.out) / PARTIAL / f"{self.name.replace('/', '__')}-{self.digest}"


def read_record(folder: Path) -> dict | None:
    """The ``trial.json`` of a published trial folder, or None when absent or unreadable."""
    try:
        return json.loads((folder / RECORD).read_text())
    except (OSError, ValueError):
        return None


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"local:{socket.gethostname()}:{os.getpid()}"


def limit_threads(threads: int | None) -> None:
    """PoCL and OpenCV threads of this process; PoCL reads its variable when it starts, so
    this holds from the first trial a worker process runs."""
    if threads is None:
        return
    os.environ.setdefault("POCL_MAX_PTHREAD_COUNT", str(int(threads)))
    import cv2

    cv2.setNumThreads(int(threads))


def publish(partial: Path, final: Path, digest: str) -> bool:
    """Move ``partial`` to ``final`` in one rename; False when ``final`` already holds this digest's
    finished outputs (the partial copy is then dropped)."""
    existing = read_record(final) if final.exists() else None
    if existing is not None and existing.get("digest") == digest and existing.get("status") == "done":
        shutil.rmtree(partial, ignore_errors=True)
        return False
    final.parent.mkdir(parents=True, exist_ok=True)
    aside = None
    if final.exists():
        aside = partial.parent / f"{partial.name}.old-{uuid.uuid4().hex[:8]}"
        os.rename(final, aside)
    try:
        os.rename(partial, final)
    except OSError:
        if aside is not None and not final.exists():
            os.rename(aside, final)
        raise
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)
    return True


def _steps(task: TrialTask, folder: Path, final: Path, take, record: dict) -> None:
    from ..export.opensim import run_opensim
    from ..export.run import load_run
    from .export_cmd import export

    run = load_run(folder).processed()
    stem = Path(task.name).name
    for fmt in task.exports:
        export(run, fmt, folder / f"{stem}.{fmt}")
    if task.opensim:
        result = run_opensim(run, folder / "opensim", mass_kg=task.mass_kg)
        s = result.summary()
        record["opensim_rms_cm"] = s["rms_cm"]["mean"]
    if task.report is not None:
        from .report import report_html

        run.path = final
        opensim = folder / "opensim" if task.opensim else None
        write_text_atomic(folder / "report.html", report_html(run, take, opensim, overlays=task.report,
                                                               progress=False))


def run_trial(task: TrialTask) -> dict:
    """Run one trial and return its record (``status`` "done" or "failed" with ``error``).
    Errors of the trial are caught and recorded; only the worker's death stops the task."""
    from ..track.config import TrackerConfig
    from ..world.smoothing import Smoothing
    from ..runs.whole_take import TrackRun
    from ..world.take import load_take

    t0 = time.perf_counter()
    worker = _worker_name()
    record = {"trial": task.name, "path": task.path, "digest": task.digest, "worker": worker, "status": "failed",
              "frames": None, "fitness_mean": None, "ms_per_frame": None, "warnings": [],
              "error": "", "outputs": str(task.final)}
    partial = task.partial
    try:
        partial.mkdir(parents=True, exist_ok=True)
        with open(partial / ATTEMPTS, "a") as fh:
            fh.write(f"{worker} {time.strftime('%Y-%m-%dT%H:%M:%S')}\n")
        record["attempts"] = len((partial / ATTEMPTS).read_text().splitlines())
        limit_threads(task.threads)
        config = TrackerConfig.from_tables(task.tables, task.source)
        take = load_take(task.path, calibration=task.calibration)
        record["warnings"] += list(take.warnings)
        extra = {"calibration": str(Path(task.calibration).resolve())} if task.calibration else {}
        run = TrackRun(partial, take, config, frames=task.frames, extra_settings=extra,
                       smoothing=Smoothing.parse(task.smooth))
        result = run.run(progress=False)
        summary = result.summary()
        record.update(frames=summary["frames"], fitness_mean=summary["fitness_mean"],
                      ms_per_frame=summary["ms_per_frame"]["wall"])
        _steps(task, partial, task.final, take, record)
        take.close()
        record["status"] = "done"
        record["wall_s"] = time.perf_counter() - t0
        write_text_atomic(partial / RECORD, json.dumps(record, indent=2) + "\n")
        record["published"] = publish(partial, task.final, task.digest)
    except Exception as exc:          # the trial's own failure: recorded, the batch goes on
        record["status"] = "failed"
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc(limit=-3)
    record["wall_s"] = time.perf_counter() - t0
    return record
