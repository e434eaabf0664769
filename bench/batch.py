"""``swarmcap batch`` on one machine: a session of trials serial in one process against dask's LocalCluster.

In the same run, interleaved over ``--rounds``: the session's trials one after another in
this process (PoCL on every core, ``POCL_MAX_PTHREAD_COUNT`` unset) and on the embedded
``LocalCluster`` (one single-threaded worker process per core, each with one PoCL thread),
each into a fresh output folder. Reported: wall time, speed-up, CPU use (CPU seconds of
this process and its children over wall time x cores), the per-trial cost, the
LocalCluster's start-up and the scheduler's overhead per task (no-op tasks), and the cost
model of ``docs/batch.md`` evaluated for 8 and 64 nodes like this one.

The lab trials are rendered once into ``--cache`` (CMU 02_01 walk, seeds 1..N, 480x270);
they are tracked with the default settings (RAPSO 300 x 20 at 1/4 of the image size).
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from .common import metadata, print_table, write_json


def _cpu_seconds() -> float:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def make_session(folder: Path, trials: int, frames: int, scale: float) -> Path:
    from swarmcap.lab import make_take
    from swarmcap.mocap import bundled

    for k in range(trials):
        out = folder / f"Trial_{k + 1}"
        if not (out / "calibration.toml").exists():
            make_take(bundled("cmu_02_01/02_01.amc"), out, frames=frames, path="straight" if k % 2 == 0 else "diagonal",
                      scale=scale, seed=k + 1, progress=False, overwrite=True)
    return folder


def scheduler_overhead(tasks: int = 200) -> dict:
    """LocalCluster start-up and ms per no-op task round trip (submitted together, as the batch does)."""
    from distributed import Client, LocalCluster, wait

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as c, \
            Client(c) as client:
        start = time.perf_counter() - t0
        client.submit(int, 0, pure=False).result()
        t1 = time.perf_counter()
        wait([client.submit(int, i, pure=False) for i in range(tasks)])
        per_task = (time.perf_counter() - t1) / tasks
    return {"cluster_start_s": start, "task_overhead_ms": per_task * 1e3, "tasks": tasks}


def predict(trials: int, nodes: int, slots: int, trial_s: float, overhead_ms: float, connect_s: float) -> float:
    """The cost model: connect + waves x per-trial wall + trials x scheduler overhead (seconds)."""
    return connect_s + math.ceil(trials / (nodes * slots)) * trial_s + trials * overhead_ms / 1e3


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m swarmcap.bench.batch", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--frames", type=int, default=30, help="frames per trial")
    p.add_argument("--scale", type=float, default=0.25, help="image size of the lab trials against 1920x1080")
    p.add_argument("--rounds", type=int, default=2, help="serial and LocalCluster runs, interleaved")
    p.add_argument("--model-trials", type=int, default=256, help="session size of the 8- and 64-node predictions")
    p.add_argument("--cache", default="runs/batch_session")
    p.add_argument("--json", help="write results here")
    args = p.parse_args(argv)
    os.environ.pop("POCL_MAX_PTHREAD_COUNT", None)
    from swarmcap.app.batch import BatchOptions, cores, run_batch

    session = make_session(Path(args.cache), args.trials, args.frames, args.scale)
    ncores = cores()
    work = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    rows, per_trial, serial_trial = [], [], []
    try:
        # warm-up: PoCL's kernel cache and the imports, untimed
        warm = work / "warm"
        shutil.copytree(session / "Trial_1", warm / "Trial_1")
        run_batch(BatchOptions(session=warm, out=work / "warm_out", frames=2, report=None, serial=True, progress=False))
        for r in range(args.rounds):
            for mode in ("serial", "cluster"):
                out = work / f"{mode}_{r}"
                options = BatchOptions(session=session, out=out, report=None, serial=mode == "serial", progress=False,
                                       workers=None if mode == "serial" else ncores,
                                       threads=None if mode == "serial" else 1)
                c0, t0 = _cpu_seconds(), time.perf_counter()
                outcome = run_batch(options)
                wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
                bad = outcome.failed
                if bad:
                    print(f"bench.batch: {len(bad)} trials failed: {bad[0].get('error')}", file=sys.stderr)
                    return 1
                walls = [row["wall_s"] for row in outcome.rows]
                (per_trial if mode == "cluster" else serial_trial).extend(walls)
                rows.append({"round": r, "mode": mode, "trials": len(outcome.rows), "wall_s": wall, "cpu_s": cpu,
                             "cluster_start_s": outcome.timings.get("cluster_start_s"),
                             "tasks_s": outcome.timings.get("tasks_s"),
                             "cpu_use": cpu / (wall * ncores),
                             "workers": 1 if mode == "serial" else ncores,
                             "pocl_threads_per_process": ncores if mode == "serial" else 1,
                             "trial_wall_s_median": statistics.median(walls),
                             "ms_per_frame_median": statistics.median(row["ms_per_frame"] for row in outcome.rows)})
                shutil.rmtree(out, ignore_errors=True)
        sched = scheduler_overhead()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    serial = statistics.median(r["wall_s"] for r in rows if r["mode"] == "serial")
    cluster = statistics.median(r["wall_s"] for r in rows if r["mode"] == "cluster")
    trial_s = statistics.median(per_trial)
    tasks_only = statistics.median(r["tasks_s"] for r in rows if r["mode"] == "cluster")
    summary = {"serial_wall_s": serial, "cluster_wall_s": cluster, "speedup": serial / cluster,
               "cluster_tasks_s": tasks_only, "speedup_after_start": serial / tasks_only,
               "speedup_bound": float(min(ncores, args.trials)), "efficiency": serial / cluster / min(ncores, args.trials),
               "trial_s_on_one_core": trial_s, "trial_s_serial_all_cores": statistics.median(serial_trial), **sched}
    predictions = []
    for nodes in (1, 8, 64):
        t = predict(args.model_trials, nodes, ncores, trial_s, sched["task_overhead_ms"], sched["cluster_start_s"])
        predictions.append({"nodes": nodes, "cores_per_node": ncores, "trials": args.model_trials,
                            "predicted_wall_s": t,
                            "predicted_speedup_vs_one_node": None})
    for pr in predictions:
        pr["predicted_speedup_vs_one_node"] = predictions[0]["predicted_wall_s"] / pr["predicted_wall_s"]
    print_table(rows, [("round", "round", "d"), ("mode", "mode", "s"), ("workers", "workers", "d"),
                       ("pocl_threads_per_process", "PoCL threads", "d"), ("wall_s", "wall s", ".1f"),
                       ("cluster_start_s", "start s", ".1f"), ("cpu_use", "CPU use", ".2f"), ("trial_wall_s_median", "s/trial", ".1f"),
                       ("ms_per_frame_median", "ms/frame", ".1f")])
    print(f"speed-up {summary['speedup']:.2f} of at most {summary['speedup_bound']:g} "
          f"({100 * summary['efficiency']:.0f}%), {summary['speedup_after_start']:.2f} after the cluster's start; "
          f"LocalCluster start {sched['cluster_start_s']:.1f} s, "
          f"{sched['task_overhead_ms']:.2f} ms per task")
    print_table(predictions, [("nodes", "nodes", "d"), ("trials", "trials", "d"), ("predicted_wall_s", "predicted s", ".0f"),
                              ("predicted_speedup_vs_one_node", "speed-up", ".1f")])
    if args.json:
        meta = metadata()
        meta.update({"trials": args.trials, "frames": args.frames, "image_scale": args.scale, "rounds": args.rounds,
                     "tracker": "defaults (RAPSO 300 x 20, 1/4 of the image size)",
                     "load_average": os.getloadavg()})
        write_json(args.json, rows + [{"summary": summary}, {"predictions": predictions}], meta, "batch")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
