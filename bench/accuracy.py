"""Accuracy like the paper's Tables 1 and 2, on the lab takes.

PSO / APSO / RAPSO with 100 or 300 particles and 10 or 20 iterations, and the annealed
particle filter at the same number of evaluations, on the straight and diagonal walks
of both bundled recordings. Each run's error is the mean over frames of the mean joint
error (mm); a cell is mean +- std over frames, averaged over seeds (as the paper
averages over ten runs). Runs are appended to a JSON-lines file as they finish, so an
interrupted benchmark resumes where it stopped. A stored run is reused only if it was made
by the same code and data: each row carries the digest of the engine, kernels, this file
and the library versions (:func:`~swarmcap.bench.common.code_digest`) and of the rendered
take, beside the digest of the settings and the commit it was run at. Each run keeps its
per-frame errors (``frame_mm``), fitness and recovery events; each cell its seed spread
(per-seed means, their min, max and std, and the worst frame with its seed); each take
its entry with what was chosen on it (``swarmcap.lab.standard_takes``; empty: held out).

    python -m swarmcap.bench.accuracy --json accuracy.json --markdown accuracy.md
    python -m swarmcap.bench.accuracy --seeds 2 --frames 30 --budgets 300x20 --algorithms rapso,pso
    python -m swarmcap.bench.accuracy --algorithms rapso --budgets 300x20 --swarm smoothing=every
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

import numpy as np

from swarmcap.track.config import scale_argument

from .common import code_digest, folder_digest, metadata, print_table, write_json

log = logging.getLogger(__name__)

ALGORITHMS = ("pso", "apso", "rapso", "apf")
BUDGETS = ((100, 10), (100, 20), (300, 10), (300, 20))


def parse_budgets(text: str) -> list[tuple[int, int]]:
    out = []
    for item in text.split(","):
        try:
            n, k = item.lower().split("x")
            out.append((int(n), int(k)))
        except ValueError:
            raise argparse.ArgumentTypeError(f"budgets are PARTICLESxITERATIONS, comma separated; got {item!r}") from None
    return out


def parse_swarm_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` of the ``[swarm]`` table; VALUE is read as TOML (a bare word as a string)."""
    import tomllib

    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"--swarm takes KEY=VALUE, got {text!r}")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key.strip(), parsed


def _key(row: dict) -> tuple:
    return (row["take"], row["algorithm"], row["particles"], row["iterations"], row["seed"], row["frames"],
            row["settings"], row["code"], row["take_data"])


def settings_digest(config) -> str:
    """Digest of everything but the per-run fields, so results of other settings are not mixed in."""
    import hashlib

    d = config.to_dict()
    for k in ("algorithm", "particles", "iterations", "seed"):
        d.pop(k)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def load_done(path: Path) -> dict[tuple, dict]:
    done: dict[tuple, dict] = {}
    if not path.exists():
        return done
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        try:
            row = json.loads(line)
            if "code" in row:              # rows of older versions of this benchmark are ignored
                done[_key(row)] = row
        except (json.JSONDecodeError, KeyError, TypeError):
            log.warning("%s: line %d is not a complete result (an interrupted write?); it will be rerun", path, lineno)
    return done


def append_row(path: Path, row: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fh.write(json.dumps(row) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def run_take(name: str, args, base, done: dict, results: Path, code: str, commit: str | None) -> list[dict]:
    """Run the missing (algorithm, budget, seed) jobs of one take with settings ``base`` and
    the code of digest ``code``; returns the take's rows (stored or new) that were asked for."""
    from swarmcap.evaluate.metrics import joint_errors, summarize
    from swarmcap.world.pose import JOINT_NAMES
    from swarmcap.lab.standard_takes import standard_take
    from swarmcap.world.take import load_take
    from swarmcap.runs.whole_take import ground_truth_errors, make_tracker, start_joints

    folder = standard_take(name, args.cache, progress=not args.quiet)
    take = load_take(folder)
    frames = take.frame_count if args.frames is None else min(args.frames, take.frame_count)
    digest = settings_digest(base)
    take_data = folder_digest(folder)
    jobs, wanted = [], []
    for algorithm in args.algorithms:
        for particles, iterations in args.budgets:
            for seed in range(args.seeds):
                row = {"take": name, "algorithm": algorithm, "particles": particles, "iterations": iterations,
                       "seed": seed, "frames": frames, "scale": args.scale, "predict": args.predict,
                       "swarms": base.swarms, "settings": digest, "code": code, "take_data": take_data}
                if _key(row) in done:
                    wanted.append(done[_key(row)])
                else:
                    jobs.append(row)
    if not jobs:
        return wanted
    truth = take.ground_truth.as_model_joints()[:frames]
    tracker = make_tracker(take, base)
    observations = []
    for i in range(frames):
        observations.append(tracker.preprocessor.observe(take.images(i), take.masks(i)))
    start = start_joints(take)
    for row in jobs:
        config = base.with_(algorithm=row["algorithm"], particles=row["particles"], iterations=row["iterations"],
                            seed=row["seed"])
        tracker.configure(config)
        tracker.start(joints=start)
        joints, opt_ms, fitness, recovery = [], [], [], []
        for obs in observations:
            est = tracker.step_observation(obs)
            joints.append(est.joints)
            opt_ms.append(est.optimisation_ms)
            fitness.append(est.fitness)
            recovery.append(est.recovery)
        errors = ground_truth_errors(take, np.arange(frames), np.array(joints))
        stats = summarize(errors)
        per_joint = joint_errors(np.array(joints), truth)
        row.update(mean_mm=stats["mean_mm"], std_mm=stats["std_mm"], max_mm=stats["max_mm"],
                   joint_mm={n: float(np.nanmean(per_joint[:, j])) for j, n in enumerate(JOINT_NAMES)
                             if np.isfinite(per_joint[:, j]).any()},
                   optimisation_ms=float(np.median(opt_ms)), evaluations=config.swarm_config().evaluations,
                   commit=commit, frame_mm=[round(float(e), 1) for e in errors],
                   fitness=[round(float(f), 4) for f in fitness],
                   recovery={str(i): r for i, r in enumerate(recovery) if r})
        append_row(results, row)
        done[_key(row)] = row
        wanted.append(row)
        if not args.quiet:
            print(f"{name:17s} {row['algorithm']:5s} {row['particles']:3d}x{row['iterations']:2d} seed {row['seed']}: "
                  f"{row['mean_mm']:.1f} ± {row['std_mm']:.1f} mm (max {row['max_mm']:.0f}), "
                  f"{row['optimisation_ms']:.0f} ms/frame", flush=True)
    return wanted


def _part_mean(rows: list[dict], part: str) -> float | None:
    """Mean error (mm) of both sides' ``part`` joints (wrist, elbow) over runs that report it."""
    vals = [np.mean([r["joint_mm"][f"{part}_{s}"] for s in "lr"]) for r in rows
            if "joint_mm" in r and all(f"{part}_{s}" in r["joint_mm"] for s in "lr")]
    return float(np.mean(vals)) if vals else None


def seed_spread(rows: list[dict]) -> dict:
    """The spread over seeds of a cell's runs: per-seed means (mm, in seed order), their
    min, max and std, and the worst single frame with the seed it came from."""
    rs = sorted(rows, key=lambda r: r["seed"])
    means = np.array([r["mean_mm"] for r in rs])
    worst = max(rs, key=lambda r: r["max_mm"])
    return {"seed_means_mm": [round(float(m), 2) for m in means], "seed_min_mm": float(means.min()),
            "seed_max_mm": float(means.max()), "seed_std_mm": float(means.std()),
            "max_frame_mm": float(worst["max_mm"]), "worst_seed": int(worst["seed"])}


def aggregate(rows: list[dict]) -> list[dict]:
    """One row per (take, algorithm, particles, iterations): averages over seeds, and their spread."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["take"], r["algorithm"], r["particles"], r["iterations"]), []).append(r)
    out = []
    for (take, alg, n, k), rs in sorted(groups.items()):
        out.append({"take": take, "algorithm": alg, "particles": n, "iterations": k, "seeds": len(rs),
                    "mean_mm": float(np.mean([r["mean_mm"] for r in rs])),
                    "std_mm": float(np.mean([r["std_mm"] for r in rs])),
                    **seed_spread(rs),
                    **{f"{part}s_mm": _part_mean(rs, part) for part in ("wrist", "elbow")},
                    "optimisation_ms": float(np.median([r["optimisation_ms"] for r in rs])),
                    "evaluations": int(rs[0]["evaluations"])})
    return out


def take_labels(takes: list[str]) -> dict[str, dict]:
    """Each take's entry: its recording, path, subject and what was chosen on it (empty: held out)."""
    from swarmcap.lab.standard_takes import STANDARD_TAKES

    out = {}
    for t in takes:
        spec = STANDARD_TAKES[t]
        out[t] = {"motion": spec.motion, "path": spec.path, "subject": spec.subject, "subject_seed": spec.seed,
                  "chosen": list(spec.chosen), "held_out": spec.held_out}
    return out


def markdown(agg: list[dict], takes: list[str]) -> str:
    cell = {(r["take"], r["algorithm"], r["particles"], r["iterations"]): r for r in agg}
    lines = ["Table 1: mean joint error [mm], mean ± std over frames, averaged over seeds", "",
             "| algorithm | particles | it. | " + " | ".join(takes) + " |",
             "| --- | --- | --- | " + " | ".join("---" for _ in takes) + " |"]
    keys = sorted({(r["algorithm"], r["particles"], r["iterations"]) for r in agg},
                  key=lambda k: (ALGORITHMS.index(k[0]), k[1], k[2]))
    for alg, n, k in keys:
        vals = []
        for t in takes:
            r = cell.get((t, alg, n, k))
            vals.append(f"{r['mean_mm']:.1f} ± {r['std_mm']:.1f}" if r else "-")
        lines.append(f"| {alg.upper()} | {n} | {k} | " + " | ".join(vals) + " |")
    lines += ["", "Seed spread: the per-seed means' min-max (std) [mm], and the worst single frame [mm] (its seed)", "",
              "| algorithm | particles | it. | " + " | ".join(takes) + " |",
              "| --- | --- | --- | " + " | ".join("---" for _ in takes) + " |"]
    for alg, n, k in keys:
        vals = []
        for t in takes:
            r = cell.get((t, alg, n, k))
            vals.append(f"{r['seed_min_mm']:.1f}-{r['seed_max_mm']:.1f} ({r['seed_std_mm']:.1f}); "
                        f"{r['max_frame_mm']:.0f} (s{r['worst_seed']})" if r else "-")
        lines.append(f"| {alg.upper()} | {n} | {k} | " + " | ".join(vals) + " |")
    labels = take_labels(takes)
    lines += ["", "Takes, and what was chosen on each (none: held out)", "", "| take | chosen on it |", "| --- | --- |"]
    lines += [f"| {t} | {', '.join(v['chosen']) or 'nothing (held out)'} |" for t, v in labels.items()]
    recordings = sorted({t.rsplit("_", 1)[0] for t in takes})
    lines += ["", "Table 2: 300 particles, 20 iterations [mm]", "",
              "| recording | APSO straight | APSO diagonal | RAPSO straight | RAPSO diagonal |",
              "| --- | --- | --- | --- | --- |"]
    for rec in recordings:
        vals = []
        for alg in ("apso", "rapso"):
            for path in ("straight", "diagonal"):
                r = cell.get((f"{rec}_{path}", alg, 300, 20))
                vals.append(f"{r['mean_mm']:.1f} ± {r['std_mm']:.1f}" if r else "-")
        lines.append(f"| {rec} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def load_settings(path: str | None, swarm: dict):
    """Tracker settings: defaults, ``path``'s tables over them, then the ``[swarm]`` items ``swarm``."""
    import tomllib

    from swarmcap.track.config import TrackerConfig

    data: dict = {}
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise SystemExit(f"{path}: cannot read tracker settings: {exc}") from None
    data.setdefault("swarm", {}).update(swarm)
    try:
        return TrackerConfig.from_tables(data, path or "--swarm")
    except ValueError as exc:
        raise SystemExit(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    from swarmcap.lab.standard_takes import STANDARD_TAKES

    p = argparse.ArgumentParser(prog="python -m swarmcap.bench.accuracy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--takes", default=",".join(STANDARD_TAKES), help="comma-separated standard take names")
    p.add_argument("--algorithms", default=",".join(ALGORITHMS))
    p.add_argument("--budgets", type=parse_budgets, default=list(BUDGETS), help="e.g. 100x10,300x20")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--frames", type=int, help="frames per take (default all)")
    p.add_argument("--scale", type=scale_argument, default=0.5, metavar="N",
                   help="work on 1/N of the takes' size (default 2: the takes are 960x540, so 480x270)")
    p.add_argument("--predict", default="last", choices=("last", "velocity"))
    p.add_argument("--swarms", type=int, default=1, help="sub-swarms sharing their bests (in one process)")
    p.add_argument("--config", help="tracker TOML merged over the defaults")
    p.add_argument("--swarm", type=parse_swarm_option, action="append", default=[], metavar="KEY=VALUE",
                   help="a [swarm] setting over --config's, e.g. smoothing=every or loop=0..K (repeatable)")
    p.add_argument("--cache", default="runs/takes", help="where the lab takes are rendered (once)")
    p.add_argument("--results", default="runs/bench/accuracy.jsonl", help="per-run results; resumes from it")
    p.add_argument("--json")
    p.add_argument("--markdown")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    args.algorithms = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    bad = [a for a in args.algorithms if a not in ALGORITHMS]
    if bad:
        p.error(f"unknown algorithms {bad}; choose from {ALGORITHMS}")
    takes = [t.strip() for t in args.takes.split(",") if t.strip()]
    results = Path(args.results)
    done = load_done(results)
    base = load_settings(args.config, dict(args.swarm)).with_(scale=args.scale, predict=args.predict,
                                                               swarms=args.swarms)
    meta = metadata()
    code = code_digest(__file__)
    wanted = []
    for name in takes:
        wanted += run_take(name, args, base, done, results, code, meta["commit"])
    agg = aggregate(wanted)
    labels = take_labels(takes)
    for r in agg:
        r["chosen"] = labels[r["take"]]["chosen"]
    print_table(agg, [("take", "take", "s"), ("algorithm", "alg", "s"), ("particles", "N", "d"),
                      ("iterations", "K", "d"), ("seeds", "seeds", "d"), ("mean_mm", "mean mm", ".1f"),
                      ("std_mm", "std mm", ".1f"), ("seed_min_mm", "seed min", ".1f"),
                      ("seed_max_mm", "seed max", ".1f"), ("seed_std_mm", "± seeds", ".1f"),
                      ("max_frame_mm", "max frame", ".0f"), ("wrists_mm", "wrists", ".1f"),
                      ("elbows_mm", "elbows", ".1f"), ("optimisation_ms", "opt ms", ".0f")])
    md = markdown(agg, takes)
    print()
    print(md)
    if args.markdown:
        Path(args.markdown).write_text(md)
    if args.json:
        commits = sorted({str(r.get("commit")) for r in wanted})
        write_json(args.json, agg, {**meta, "code": code, "run_commits": commits, "takes": labels,
                                    "runs": wanted,
                                    "scale": args.scale, "predict": args.predict, "swarms": args.swarms,
                                    "swarm": base.swarm_options}, "accuracy")
    return 0


if __name__ == "__main__":
    sys.exit(main())
