"""``swarmcap batch SESSION --out DIR``: every trial of a session, each as one dask task.

Where it runs: an embedded ``distributed.LocalCluster`` sized to this machine (one
single-threaded worker process per trial slot, each with ``POCL_MAX_PTHREAD_COUNT`` =
cores / workers so that workers and PoCL do not oversubscribe the cores), or the running
cluster of ``--scheduler tcp://HOST:8786`` (workers started with ``dask worker``; the
session and DIR on storage that every worker sees at the same path), or ``--serial`` in
this process.

Each trial: track with its own settings (``swarmcap.app.session``), then the exports,
OpenSim and report asked for, published into ``DIR/<trial>/`` in one rename
(``swarmcap.app.batch_trial``). At the end: ``DIR/session.csv`` and ``DIR/report.html``.
A rerun skips the trials done with the same digest of inputs and settings and redoes the
others, resuming the interrupted ones from their checkpoints.

Exit status: 0 every trial done, 1 some failed (named in session.csv), 2 bad arguments or
session, 3 the scheduler was lost (rerun to resume).
"""
from __future__ import annotations

import argparse
import csv
import io
import logging
import os
import shutil
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..world.atomic import write_text_atomic
from .batch_trial import PARTIAL, TrialOutputs, TrialTask, read_record, run_trial
from .session import SessionError, digest, find_trials, input_files, layered_tables

log = logging.getLogger(__name__)

COLUMNS = ("trial", "status", "run", "frames", "fitness_mean", "warnings", "ms_per_frame", "wall_s", "worker",
           "attempts", "error", "digest", "path")
EXPORT_FORMATS = ("trc", "c3d", "bvh", "json", "csv")


class SchedulerLost(RuntimeError):
    """The dask scheduler went away during the batch."""


@dataclass(frozen=True, kw_only=True)
class BatchOptions(TrialOutputs):
    """The command line of ``swarmcap batch`` (tracker options as TOML tables, over the session's files)."""

    session: Path
    out: Path
    command_line: dict = field(default_factory=dict)
    scheduler: str | None = None
    workers: int | None = None
    threads: int | None = None
    serial: bool = False
    progress: bool = True
    timeout_s: float = 30.0


@dataclass
class BatchOutcome:
    """The rows of ``session.csv``; ``lost``: why the scheduler went away; ``timings``: seconds to
    start or reach the cluster (``cluster_start_s``) and from then to the last trial (``tasks_s``)."""

    rows: list[dict]
    lost: str | None = None
    timings: dict = field(default_factory=dict)

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r["status"] != "done"]


def cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def plan(options: BatchOptions) -> tuple[list[TrialTask], list[dict]]:
    """The tasks to run and the rows already known (trials done with this digest, trials
    that cannot start: no videos, an unreadable settings file)."""
    from ..track.config import TrackerConfig

    trials = find_trials(options.session, options.out)
    tasks, rows = [], []
    for trial in trials:
        row = {"trial": trial.name, "path": str(trial.path), "status": "failed", "run": "ran"}
        if trial.error:
            rows.append({**row, "error": trial.error})
            continue
        try:
            files = trial.settings + ((Path("<command line>"),) if options.command_line else ())
            tables = layered_tables(trial.settings, options.command_line)
            source = " < ".join(str(p) for p in files) or "defaults"
            config = TrackerConfig.from_tables(tables, source)
            settings = {"config": config.to_dict(), **options.outputs()}
            key = digest(input_files(trial, options.session), settings)
        except (ValueError, OSError) as exc:
            rows.append({**row, "error": str(exc)})
            continue
        done = read_record(options.out / trial.name)
        if done is not None and done.get("status") == "done" and done.get("digest") == key:
            rows.append({**done, "run": "kept"})
            continue
        tasks.append(TrialTask(name=trial.name, path=str(trial.path.resolve()), out=str(options.out.resolve()),
                               digest=key, tables=tables, source=source, threads=options.threads,
                               **{f.name: getattr(options, f.name) for f in fields(TrialOutputs)}))
    return tasks, rows


def _bar(total: int, progress: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, unit="trial", desc=desc, disable=not progress)


def _serial(tasks: list[TrialTask], progress: bool) -> list[dict]:
    out = []
    with _bar(len(tasks), progress, "batch (serial)") as bar:
        for task in tasks:
            out.append(run_trial(task))
            bar.update(1)
    return out


def _local_cluster(n_tasks: int, options: BatchOptions):
    """A ``LocalCluster``: ``workers`` processes (default: one per core, at most one per
    trial), each of one dask thread and ``threads`` PoCL threads (default cores / workers)."""
    from distributed import LocalCluster

    n = options.workers or max(1, min(cores(), n_tasks))
    threads = options.threads or max(1, cores() // n)
    env = {"POCL_MAX_PTHREAD_COUNT": str(threads), "OMP_NUM_THREADS": "1"}
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=":0", env=env, silence_logs=logging.CRITICAL)
    return cluster, threads


def _on_cluster(tasks: list[TrialTask], options: BatchOptions, timings: dict) -> tuple[list[dict], str | None]:
    """Run ``tasks`` on dask; returns the records and, when the scheduler went away, why."""
    from contextlib import ExitStack

    from distributed import Client, as_completed

    records: list[dict] = []
    t0 = time.perf_counter()
    with ExitStack() as stack:
        if options.scheduler:
            try:
                client = stack.enter_context(Client(options.scheduler, timeout=options.timeout_s))
            except (OSError, TimeoutError) as exc:
                raise SchedulerLost(f"cannot reach the scheduler {options.scheduler}: {exc} (is `dask scheduler` "
                                    f"running there? without --scheduler, a LocalCluster runs here)") from None
            where = f"scheduler {options.scheduler}"
        else:
            cluster, threads = _local_cluster(len(tasks), options)
            stack.enter_context(cluster)
            tasks = [t if t.threads is not None else _with_threads(t, threads) for t in tasks]
            client = stack.enter_context(Client(cluster))
            where = f"a LocalCluster of {len(cluster.workers)} workers x 1 trial, {threads} PoCL thread(s) each"
        info = client.scheduler_info()
        timings["cluster_start_s"] = time.perf_counter() - t0
        print(f"swarmcap batch: {len(tasks)} trials on {where} ({len(info.get('workers', {}))} workers)",
              file=sys.stderr)
        if "dashboard" in info.get("services", {}):
            import importlib.util

            note = "" if importlib.util.find_spec("bokeh") else " (its pages need bokeh: pip install bokeh)"
            print(f"swarmcap batch: dask dashboard {client.dashboard_link}{note}", file=sys.stderr)
        keys = [f"swarmcap-trial-{t.name}-{t.digest}" for t in tasks]
        futures = [client.submit(run_trial, t, key=k, pure=False) for t, k in zip(tasks, keys)]
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        pending = set(by_key)
        with _bar(len(tasks), options.progress, "batch") as bar:
            try:
                for future in as_completed(futures):
                    task = by_key[future.key]
                    records.append(_record_of(future, task))
                    pending.discard(future.key)
                    bar.update(1)
                    if records[-1].get("error", "").startswith("scheduler"):
                        raise SchedulerLost(records[-1]["error"])
            except SchedulerLost as exc:
                records = [r for r in records if not r.get("error", "").startswith("scheduler")]
                return records, str(exc)
            except (OSError, TimeoutError) as exc:
                return records, f"lost the scheduler ({type(exc).__name__}: {exc})"
        timings["tasks_s"] = time.perf_counter() - t0 - timings["cluster_start_s"]
    return records, None


def _with_threads(task: TrialTask, threads: int) -> TrialTask:
    from dataclasses import replace

    return replace(task, threads=threads)


def _record_of(future, task: TrialTask) -> dict:
    """The record a task returned, or a failed record from what dask says went wrong."""
    from concurrent.futures import CancelledError

    from distributed import KilledWorker

    base = {"trial": task.name, "path": task.path, "digest": task.digest, "status": "failed", "run": "ran"}
    try:
        return {**future.result(), "run": "ran"}
    except KilledWorker as exc:
        return {**base, "error": f"the trial's worker died on every try ({exc})"}
    except CancelledError as exc:
        return {**base, "error": f"scheduler: the task was cancelled, the scheduler is gone ({exc})"}
    except (OSError, TimeoutError) as exc:
        return {**base, "error": f"scheduler: lost the scheduler ({type(exc).__name__}: {exc})"}
    except Exception as exc:            # what the task itself could not catch (unpickling, a dying interpreter)
        return {**base, "error": f"{type(exc).__name__}: {exc}"}


def _cell(row: dict, key: str) -> str:
    v = row.get(key)
    if v is None:
        return ""
    if key == "warnings":
        return " | ".join(v) if isinstance(v, list) else str(v)
    if isinstance(v, float):
        return f"{v:.4f}" if key == "fitness_mean" else f"{v:.2f}"
    return str(v).replace("\n", " ")


def session_csv(rows: list[dict]) -> str:
    """``session.csv``: one row per trial (``COLUMNS``), in trial order."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for row in sorted(rows, key=lambda r: r["trial"]):
        w.writerow([_cell(row, c) for c in COLUMNS])
    return buf.getvalue()


def clean_partials(out: Path, rows: list[dict]) -> None:
    """Drop the partial folders of trials now done (a crashed attempt's leftovers)."""
    folder = out / PARTIAL
    if not folder.is_dir():
        return
    done = {r["trial"].replace("/", "__") for r in rows if r["status"] == "done"}
    for p in folder.iterdir():
        name = p.name.split(".old-")[0].rsplit("-", 1)[0]
        if name in done or ".old-" in p.name:
            shutil.rmtree(p, ignore_errors=True)


def run_batch(options: BatchOptions) -> BatchOutcome:
    """Plan, run what is left, write ``session.csv`` and the session page; see the module doc."""
    from .session_page import session_html

    tasks, rows = plan(options)
    options.out.mkdir(parents=True, exist_ok=True)
    lost, timings = None, {}
    if tasks:
        if options.serial:
            records = [{**r, "run": "ran"} for r in _serial(tasks, options.progress)]
        else:
            records, lost = _on_cluster(tasks, options, timings)
        rows += records
        seen = {r["trial"] for r in rows}
        rows += [{"trial": t.name, "path": t.path, "digest": t.digest, "status": "not run", "run": "",
                  "error": "the batch stopped before this trial ran"} for t in tasks if t.name not in seen]
    for r in rows:
        r.pop("traceback", None)
    write_text_atomic(options.out / "session.csv", session_csv(rows))
    write_text_atomic(options.out / "report.html", session_html(rows, options.out, options.session))
    clean_partials(options.out, rows)
    return BatchOutcome(rows, lost, timings)


# ---------------------------------------------------------------- command line

def parse_exports(text: str | None) -> tuple[str, ...]:
    if not text:
        return ()
    formats = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    bad = [f for f in formats if f not in EXPORT_FORMATS]
    if bad:
        raise ValueError(f"--export {text!r}: unknown format(s) {', '.join(bad)}; choose from {', '.join(EXPORT_FORMATS)}")
    return formats


def command_line_tables(args: argparse.Namespace) -> dict:
    """The tracker options given on the command line, as TOML tables (over ``--config`` and the session's files)."""
    from .session import read_settings_file

    tables = read_settings_file(Path(args.config), whole=True) if args.config else {}
    tracker = {k: v for k, v in {"algorithm": args.algorithm, "particles": args.particles,
                                 "iterations": args.iterations, "seed": args.seed}.items() if v is not None}
    if args.scale is not None:
        tracker["scale"] = args.scale
    if tracker:
        tables = {**tables, "tracker": {**tables.get("tracker", {}), **tracker}}
    return tables


def main(argv: list[str]) -> int:
    from ..track.config import scale_argument

    logging.getLogger("distributed").setLevel(logging.ERROR)

    p = argparse.ArgumentParser(prog="swarmcap batch", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("session", help="session folder: Pose2Sim (calibration/ + Trial_*/videos/), an Anipose project, "
                                   "or a folder of swarmcap takes")
    p.add_argument("--out", required=True, help="output folder: DIR/<trial>/, DIR/session.csv, DIR/report.html")
    p.add_argument("--export", help="formats to write for each trial: trc,c3d,bvh,json,csv")
    p.add_argument("--opensim", action="store_true", help="OpenSim scaling and inverse kinematics for each trial")
    p.add_argument("--mass", type=float, default=70.0, help="subject mass for OpenSim, kg (default 70)")
    p.add_argument("--no-report", action="store_true", help="no report.html per trial")
    p.add_argument("--overlays", type=int, default=2, help="overlay frames in each trial's report (default 2)")
    p.add_argument("--frames", type=int, help="track only the first N frames of each trial")
    p.add_argument("--calibration", help="one calibration file for every trial instead of the session's")
    p.add_argument("--smooth", default="none", help="smoothing of poses.csv: none or butterworth:CUTOFF_HZ")
    p.add_argument("--config", help="TOML of tracker settings over the session's and the trials' own")
    p.add_argument("--algorithm", choices=("pso", "apso", "rapso", "apf"))
    p.add_argument("--particles", type=int)
    p.add_argument("--iterations", type=int)
    p.add_argument("--scale", type=scale_argument, metavar="N", help="work on 1/N of the image size: 1, 2, 4 or 8")
    p.add_argument("--seed", type=int)
    p.add_argument("--scheduler", help="address of a running dask scheduler, e.g. tcp://host:8786 "
                                       "(default: a LocalCluster on this machine)")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (default: cores, at most the trials)")
    p.add_argument("--threads", type=int, help="PoCL threads per worker process (default: cores / workers on the "
                                               "LocalCluster; the worker's POCL_MAX_PTHREAD_COUNT on a scheduler)")
    p.add_argument("--serial", action="store_true", help="run the trials one after another in this process")
    p.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for --scheduler (default 30)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    try:
        options = BatchOptions(session=Path(args.session), out=Path(args.out), command_line=command_line_tables(args),
                               frames=args.frames, calibration=args.calibration, smooth=args.smooth,
                               exports=parse_exports(args.export), opensim=args.opensim, mass_kg=args.mass,
                               report=None if args.no_report else max(0, args.overlays), scheduler=args.scheduler,
                               workers=args.workers, threads=args.threads, serial=args.serial,
                               progress=not args.quiet, timeout_s=args.timeout)
        from ..world.smoothing import Smoothing

        Smoothing.parse(options.smooth)
        t0 = time.perf_counter()
        outcome = run_batch(options)
    except SchedulerLost as exc:
        print(f"swarmcap batch: error: {exc}", file=sys.stderr)
        return 3
    except (SessionError, ValueError, OSError) as exc:
        print(f"swarmcap batch: error: {exc}", file=sys.stderr)
        return 2
    rows = outcome.rows
    done = [r for r in rows if r["status"] == "done"]
    kept = [r for r in done if r.get("run") == "kept"]
    print(f"{len(done)} of {len(rows)} trials done ({len(kept)} kept from an earlier run) in "
          f"{time.perf_counter() - t0:.1f} s; wrote {options.out / 'session.csv'} and {options.out / 'report.html'}")
    for r in outcome.failed:
        print(f"  {r['trial']}: {r['status']}: {r.get('error', '')}", file=sys.stderr)
    if outcome.lost:
        print(f"swarmcap batch: error: {outcome.lost}; rerun the same command to resume", file=sys.stderr)
        return 3
    return 1 if outcome.failed else 0
