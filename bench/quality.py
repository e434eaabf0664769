"""The figures behind the ``[warnings]`` thresholds: per-frame f(x), overlap and coverage.

``python -m swarmcap.bench.quality [--json FILE] [--frames N] [--takes a,b,...]`` tracks

- lab takes at 480x270 (rendered once into ``runs/takes``), from their ``init.csv`` with
  the default settings at image scale 1 (the working size of the standard takes tracked at
  1/2): one person (``cmu_straight``, ``opensim_straight``, ``cmu49_straight``) and two
  people (``pair_straight``, ``pair_diagonal``: ``swarmcap synth --people 2``; person 0
  tracked alone, as today's tracking does);
- the bundled Pose2Sim balancing trial from nothing, at ``--scale 4``, as ``swarmcap track``
  does (``TrackRun``);

and writes, per take, the distribution of f(x), of c_v and o_v per view, the longest runs
of frames over candidate thresholds, and the warnings the defaults give. Tuning takes:
``cmu_straight`` and ``pair_straight``; the others are held out.
"""
from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from .common import metadata, write_json

LAB = {
    "cmu_straight": ("cmu_02_01/02_01.amc", "straight", 1, 0),
    "pair_straight": ("cmu_02_01/02_01.amc", "straight", 2, 0),
    "opensim_straight": ("opensim_rajagopal_walk/motion_capture_walk.trc", "straight", 1, 0),
    "cmu49_straight": ("cmu_49_19/49_19.amc", "straight", 1, 0),
    "pair_diagonal": ("cmu_02_01/02_01.amc", "diagonal", 2, 1),
}
TUNING = ("cmu_straight", "pair_straight")


def lab_take(name: str, root: Path, frames: int | None) -> Path:
    from ..lab import make_take
    from ..mocap import bundled

    motion, path, people, seed = LAB[name]
    folder = root / (f"{name}_x0.25_s{seed}" + (f"_{frames}f" if frames else ""))
    if not (folder / "calibration.toml").exists():
        make_take(bundled(motion), folder, frames=frames, path=path, scale=0.25, seed=seed, progress=False,
                  people=people)
    return folder


def longest_run(flags: np.ndarray) -> int:
    from ..evaluate.quality import runs

    r = runs(flags, 1)
    return max((b - a + 1 for a, b in r), default=0)


def figures(result, cameras: list[str]) -> dict:
    f, o, c = result.fitness, result.overlap, result.coverage
    out = {
        "frames": int(len(f)),
        "fitness": {"median": float(np.median(f)), "p90": float(np.percentile(f, 90)), "max": float(f.max()),
                    "min": float(f.min())},
        "longest_run_above": {f"{t:.2f}": longest_run(f > t) for t in (0.35, 0.40, 0.45, 0.50)},
        "coverage": {cam: {"median": float(np.nanmedian(c[:, v])), "min": float(np.nanmin(c[:, v])),
                           "max": float(np.nanmax(c[:, v]))} for v, cam in enumerate(cameras)},
        # per frame, the second-lowest c_v over the views: what the two-view rule tests
        "second_lowest_coverage": {"min": float(np.nanmin(np.sort(c, axis=1)[:, 1])),
                                   "median": float(np.nanmedian(np.sort(c, axis=1)[:, 1])),
                                   "max": float(np.nanmax(np.sort(c, axis=1)[:, 1]))},
        "overlap": {cam: {"median": float(np.nanmedian(o[:, v])), "min": float(np.nanmin(o[:, v]))}
                    for v, cam in enumerate(cameras)},
    }
    grid = {}
    for ov in (0.6, 0.7):
        for cv in (0.35, 0.40, 0.45, 0.55):
            flagged = ((o >= ov) & (c <= cv)).sum(axis=1) >= 2
            grid[f"o>={ov:g},c<={cv:g}"] = {"frames": int(flagged.sum()), "longest_run": longest_run(flagged)}
    out["two_views_flagged"] = grid
    if result.errors is not None:
        out["error_mm_mean"] = float(np.nanmean(result.errors))
    out["warnings"] = [{k: w[k] for k in ("kind", "first_frame", "last_frame", "message")}
                       for w in (result.warnings or [])]
    if isinstance(result.start, dict) and result.start.get("start", {}).get("method") == "search":
        search = result.start["start"].get("searched_again") or result.start["start"]
        out["start_hypotheses"] = search.get("hypotheses")
        out["start_chosen"] = search.get("chosen")
    return out


def run_lab(name: str, root: Path, frames: int | None) -> dict:
    from ..track.config import TrackerConfig
    from ..runs.whole_take import track_take
    from ..world.take import load_take

    take = load_take(lab_take(name, root, frames))
    config = TrackerConfig().with_(scale=1.0)
    t0 = time.perf_counter()
    result = track_take(take, config)
    result.assess(config.warnings, take.cameras.names)
    return {"take": take.path.name, "people": LAB[name][2], "tuning": name in TUNING, "scale": 1.0,
            "seconds": time.perf_counter() - t0, **figures(result, take.cameras.names)}


def run_real(out: Path, frames: int | None) -> dict:
    from ..track.config import TrackerConfig
    from ..runs.whole_take import TrackRun
    from ..world.recordings import bundled_recording
    from ..world.take import load_take

    take = load_take(bundled_recording("pose2sim_balancing"))
    config = TrackerConfig().with_(scale=0.25)
    run = TrackRun(out, take, config, frames)
    run.checkpoint.unlink(missing_ok=True)      # a start saved by an earlier run of these settings is reused
    t0 = time.perf_counter()
    result = run.run(progress=False)
    return {"take": "pose2sim_balancing (from nothing)", "people": 1, "tuning": False, "scale": 0.25,
            "seconds": time.perf_counter() - t0, **figures(result, take.cameras.names)}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m swarmcap.bench.quality", description=__doc__.splitlines()[0])
    p.add_argument("--json", default="bench/results/quality.json")
    p.add_argument("--frames", type=int, default=50, help="frames per take (default 50)")
    p.add_argument("--takes", default=",".join(["real", *LAB]), help="comma-separated: real and lab take names")
    p.add_argument("--root", default="runs/takes")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    results = {}
    for name in args.takes.split(","):
        t0 = time.perf_counter()
        results[name] = run_real(Path("runs/quality_real"), args.frames) if name == "real" \
            else run_lab(name, Path(args.root), args.frames)
        print(f"{name}: {time.perf_counter() - t0:.0f} s  f median {results[name]['fitness']['median']:.3f} "
              f"max {results[name]['fitness']['max']:.3f}  warnings {[w['kind'] for w in results[name]['warnings']]}",
              flush=True)
        rows = [{"name": k, **v} for k, v in results.items()]
        write_json(args.json, rows, {**metadata(), "tuning_takes": list(TUNING), "frames": args.frames},
                   "quality")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
