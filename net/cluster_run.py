"""A whole take on worker daemons: ``swarmcap track TAKE --workers ...`` / ``--local-workers N``.

Writes what ``TrackRun`` writes (``poses.csv``, ``summary.json``, the checkpoint), plus
the coordinator's counters under ``"cluster"`` in ``summary.json`` and one row per frame
in ``cluster.csv``: ``frame, answered, missing, best_worker, wait_ms, deadline_hit,
resent, bytes_out, bytes_in`` (workers as ``;``-separated endpoints).

Before anything is prepared or written, every worker is asked for its status
(``coordinator.probe``): with none usable the run ends with ``ClusterError`` naming each
worker and why (refused our key, wrong protocol, no answer within ``connect_timeout_s``),
and the output folder is left as it was; with some, the run goes on with those, logs the
others and lists them under ``cluster.unusable`` in ``summary.json``.
"""
from __future__ import annotations

import csv
import io
import logging
from contextlib import ExitStack
from typing import Sequence

from ..track.tracker import Tracker
from ..runs.whole_take import TrackResult, TrackRun
from ..runs.run_folder import update_summary
from ..world.atomic import write_text_atomic
from .cluster_config import ClusterConfig
from .coordinator import ClusterError, on_workers, probe

log = logging.getLogger(__name__)

CLUSTER_COLUMNS = ("frame", "answered", "missing", "best_worker", "wait_ms", "deadline_hit", "resent",
                   "bytes_out", "bytes_in")


def _row(report) -> dict:
    return {"frame": report.frame, "answered": ";".join(report.answered), "missing": ";".join(report.missing),
            "best_worker": report.best_worker, "wait_ms": f"{report.wait_ms:.3f}",
            "deadline_hit": int(report.deadline_hit), "resent": int(report.resent),
            "bytes_out": report.bytes_out, "bytes_in": report.bytes_in}


def _earlier_rows(path, before: int) -> list[dict]:
    """Rows of ``cluster.csv`` from an interrupted run, for the frames before ``before``."""
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return [r for r in csv.DictReader(fh) if r.get("frame", "").isdigit() and int(r["frame"]) < before]


def track_on_workers(run: TrackRun, workers: Sequence[str] = (), local_workers: int = 0,
                     worker_threads: int | None = None, keys=None, insecure: bool = False,
                     progress: bool = True, pipeline: bool = True,
                     cluster: ClusterConfig | None = None) -> tuple[TrackResult, dict]:
    """Run (or resume) ``run`` on ``workers`` plus ``local_workers`` daemons started here
    (each with ``worker_threads`` PoCL threads), coordinated with the settings ``cluster``
    (None: the defaults); returns the result and the cluster counters. A whole take always
    sends observations (computed ahead on this machine, see ``swarmcap.runs.stream``);
    ``send = "images"`` is for ``Tracker.step(images)``."""
    from .local import LocalWorkers

    cluster = cluster if cluster is not None else ClusterConfig()
    if cluster.send != "observation":
        raise ValueError("a whole take on workers sends observations, computed here ahead of the frames; "
                         "[cluster] send = \"images\" is for Tracker.step(images)")

    endpoints = list(workers)
    with ExitStack() as stack:
        if local_workers:
            import os

            threads = worker_threads or max(1, (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                                                else (os.cpu_count() or 1)) // local_workers)
            local = stack.enter_context(LocalWorkers(local_workers, threads=threads))
            endpoints += local.endpoints
        if not endpoints:
            raise ValueError("give --workers or --local-workers")
        found = probe(endpoints, keys, cluster.connect_timeout_s)
        unusable = {e: why for e, why in found.items() if why is not None}
        endpoints = [e for e in endpoints if found[e] is None]
        if not endpoints:
            raise ClusterError("no usable worker: " + "; ".join(f"{e}: {why}" for e, why in unusable.items()))
        if unusable:
            log.warning("going on with %d of %d workers; not usable: %s", len(endpoints),
                        len(endpoints) + len(unusable), "; ".join(f"{e}: {why}" for e, why in unusable.items()))
        done = len(run.load().frames) if run.checkpoint.exists() else 0
        made: list[Tracker] = []
        remote = on_workers(endpoints, keys=keys, insecure=insecure, cluster=cluster)

        def tracker_for(start) -> Tracker:
            made.append(start.tracker(run.take, run.config, remote=remote))
            return made[-1]

        rows = _earlier_rows(run.out / "cluster.csv", done)
        result = run.run(progress=progress, pipeline=pipeline, tracker_for=tracker_for,
                         on_frame=lambda est: rows.append(_row(est.cluster)))
        counters = made[0].remote.summary()
        counters["unusable"] = {**unusable, **counters["unusable"]}
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CLUSTER_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(run.out / "cluster.csv", buf.getvalue())
    update_summary(run.out, {"cluster": counters}, default=str)
    return result, counters
