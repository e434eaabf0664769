"""Milliseconds per frame of the whole tracker, split into observation and optimisation.

RAPSO 300x20 by default, on a lab take rendered at the paper's full 1920x1080, tracked at
scales 1/2 and 1/4. Images are decoded into memory first (disk reads are not timed);
observation = background subtraction, edges, distance transforms and bit packing of
the four views; optimisation = re-diversification, 21 batched fitness launches and
the swarm updates; host CPU = the CPU time of the calling thread per frame (the Python
side: preprocessing glue, optimiser, launches; the kernels run on PoCL's threads).

    python -m swarmcap.bench.frame --json frame.json

``--end-to-end`` instead times whole ``swarmcap track`` processes, as a user runs them, on
the lab take stored as the cameras deliver it (``--formats mp4,jpeg,png``, 1920x1080,
rendered once into ``--cache``), at ``--scales`` (default 4, i.e. 1/4): each setting runs once
over ``--frames`` frames and once over ``--short`` frames, and the difference of the two
wall times divided by the difference of the frame counts is the ms per frame with the
start-up (imports, kernel build, opening the take) subtracted, and decoding, observation,
optimisation and writing the results included. Each format runs streamed (the default)
and ``--serial`` (the baseline, same run), ``--repeats`` times; medians are reported,
beside the medians of the per-frame split in each run's ``summary.json``.

    python -m swarmcap.bench.frame --end-to-end --json frame_e2e.json

``--end-to-end --against REV`` times another commit beside the working tree in the same run:
REV is checked out once into ``--cache``/against/SHA (``git archive`` of the commit) and
installed there into a venv of its own that takes its dependencies from this one (a ``.pth``
file naming this venv's site-packages, then ``pip install --no-deps -e`` of that tree), so
that its ``swarmcap`` script runs REV's code; the two then run in turns (base, working tree,
then working tree, base, ...) ``--repeats`` times, streamed, with ``--evidence``, and the
medians and spreads of ms per frame and the mean joint error of each are reported with both
commits named.

    python -m swarmcap.bench.frame --end-to-end --against 0d63b43 --take cmu49_straight --repeats 5

``--swap-check`` times the optimisation of one frame in this process with the limb-swap check
three ways, frame by frame in turns on the same observations: off (``swaps = []``), the
refining check (each swapped estimate refined by its own 100 x 10 swarm after the frame's
search, as with sub-swarms) and the small swarms in the main swarm's launches (the default).

    python -m swarmcap.bench.frame --swap-check --take cmu_diagonal --frames 30 --json swap_check.json

``--end-to-end --recording DIR --evidence background,keypoints,all`` tracks a real recording
(from its reference start) with each evidence setting in the same run, and reports each
run's median end-to-end wall time per frame (the start excluded).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .common import metadata, print_table, write_json


def _track_process(take: str, out: str, frames: int, scale: float, args, serial: bool,
                   launcher: list[str] | None = None, evidence: str | None = None,
                   init: str | None = None) -> tuple[float, dict]:
    """Wall seconds of one ``swarmcap track`` process and its summary.json."""
    import json
    import os
    import shutil
    import subprocess

    divisor = {1.0: "1", 0.5: "2", 0.25: "4", 0.125: "8"}[scale]
    if launcher is None:
        script = Path(sys.executable).with_name("swarmcap")     # the console script, as a user runs it
        launcher = [str(script)] if script.exists() else [sys.executable, "-m", "swarmcap.app.cli"]
    cmd = [*launcher, "track", take, "--out", out, "--restart", "--quiet",
           "--algorithm", args.algorithm, "--particles", str(args.particles), "--iterations", str(args.iterations),
           "--scale", divisor, "--frames", str(frames), "--seed", "0"]
    if serial:
        cmd.append("--serial")
    if evidence:
        cmd += ["--evidence", evidence]
    if init:
        cmd += ["--init", init]
    if getattr(args, "config", None):
        cmd += ["--config", args.config]
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    with open(os.path.join(out, "summary.json")) as fh:
        return wall, json.load(fh)


def _git(*argv: str, cwd: Path | str | None = None) -> str:
    import subprocess

    done = subprocess.run(["git", *argv], cwd=cwd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"git {' '.join(argv)} failed: {done.stderr.strip()}")
    return done.stdout.strip()


def _site_packages(python: Path | str) -> Path:
    import subprocess

    done = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True)
    return Path(done.stdout.strip())


def base_install(rev: str, cache: str) -> tuple[str, Path]:
    """Commit ``rev`` checked out and installed beside this tree: ``(sha, its swarmcap script)``.

    The checkout is ``cache/against/SHA`` (the commit's files from ``git archive``, made once); its
    ``.venv`` has no packages but REV's editable install and a ``.pth`` file that puts this
    venv's site-packages on its path, so both run the same dependencies and only the code
    differs. Checks that ``swarmcap`` imports from that checkout there."""
    import shutil
    import subprocess
    import venv

    repo = Path(_git("rev-parse", "--show-toplevel"))
    sha = _git("rev-parse", "--verify", f"{rev}^{{commit}}", cwd=repo)
    tree = (Path(cache) / "against" / sha).resolve()
    if not (tree / "pyproject.toml").exists():
        # the commit's files as git holds them (git archive: no worktree entry in the repository)
        part = tree.with_name(sha + ".part")
        shutil.rmtree(part, ignore_errors=True)
        part.mkdir(parents=True)
        archive = subprocess.Popen(["git", "archive", "--format=tar", sha], cwd=repo, stdout=subprocess.PIPE)
        subprocess.run(["tar", "-x", "-C", str(part)], stdin=archive.stdout, check=True)
        if archive.wait() != 0:
            raise SystemExit(f"git archive {sha} failed")
        part.rename(tree)
    env_dir = tree / ".venv"
    python = env_dir / "bin" / "python"
    script = env_dir / "bin" / "swarmcap"
    ready = env_dir / ".swarmcap-against"
    if not ready.exists():
        venv.EnvBuilder(clear=True, with_pip=False).create(env_dir)
        (_site_packages(python) / "_swarmcap_against_deps.pth").write_text(f"{_site_packages(sys.executable)}\n")
        done = subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--quiet",
                               "-e", str(tree)], capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"installing {rev} ({sha[:12]}) into {env_dir} failed:\n{done.stderr[-2000:]}")
        ready.write_text(sha + "\n")
    where = subprocess.run([str(python), "-c", "import swarmcap; print(swarmcap.__file__)"],
                           capture_output=True, text=True, check=True).stdout.strip()
    if not Path(where).resolve().is_relative_to(tree):
        raise SystemExit(f"swarmcap in {env_dir} imports from {where}, not from the checkout of {rev} at {tree}")
    return sha, script


def _working_commit() -> str:
    sha = _git("rev-parse", "HEAD")
    return sha + ("+dirty" if _git("status", "--porcelain", "--untracked-files=no") else "")


def against(args) -> int:
    """``--against REV``: the base commit and the working tree interleaved (module docstring)."""
    import tempfile
    import shutil

    from swarmcap.lab.standard_takes import standard_take
    from swarmcap.track.config import scale_argument
    from swarmcap.world.take import load_take

    sha, base_script = base_install(args.against, args.cache)
    script = Path(sys.executable).with_name("swarmcap")
    new_launcher = [str(script)] if script.exists() else [sys.executable, "-m", "swarmcap.app.cli"]
    sides = {"base": ([str(base_script)], sha), "new": (new_launcher, _working_commit())}
    fmt = args.formats.split(",")[0].strip()
    if args.recording:            # a real recording as it is stored (the Pose2Sim trial: four H.264 videos)
        folder, fmt = Path(args.recording), "recording"
    else:
        folder = standard_take(args.take, args.cache, render_scale=1.0, image_format="mp4" if fmt == "mpeg4" else fmt,
                               codec="mpeg4" if fmt == "mpeg4" else "h264")
    take = load_take(folder)
    frames = take.frame_count if args.frames is None else min(args.frames, take.frame_count)
    full_size = take.cameras[0].size
    take.close()
    if not 0 < args.short < frames:
        raise SystemExit(f"--short must lie in 1..{frames - 1}")
    evidence = args.evidence.split(",")[0].strip()
    evidence = None if evidence == "default" else evidence      # "default": the settings' own (auto)
    work = tempfile.mkdtemp(prefix="swarmcap-against-")
    rows = []
    for scale in [scale_argument(x) for x in args.scales.split(",")]:
        runs = {side: {"ms": [], "error": [], "summary": [], "startup": []} for side in sides}
        for r in range(args.repeats):
            order = ("base", "new") if r % 2 == 0 else ("new", "base")
            for side in order:
                launcher = sides[side][0]
                long_s, summary = _track_process(str(folder), f"{work}/long", frames, scale, args, False, launcher,
                                                 evidence=evidence)
                short_s, _ = _track_process(str(folder), f"{work}/short", args.short, scale, args, False, launcher,
                                            evidence=evidence)
                ms = (long_s - short_s) / (frames - args.short) * 1e3
                err = (summary.get("error") or {}).get("mean_mm")
                runs[side]["ms"].append(ms)
                runs[side]["error"].append(err)
                runs[side]["summary"].append(summary["ms_per_frame"])
                runs[side]["startup"].append(short_s - args.short * ms / 1e3)
                print(f"  {side} ({sides[side][1][:12]}) run {r}: {ms:.1f} ms/frame (whole process), "
                      f"summary wall {summary['ms_per_frame'].get('wall') or float('nan'):.1f}, "
                      f"error {err if err is not None else float('nan'):.1f} mm", flush=True)
        for side, (launcher, commit) in sides.items():
            ms, errs = np.array(runs[side]["ms"]), [e for e in runs[side]["error"] if e is not None]

            def med(key):
                vals = [s_[key] for s_ in runs[side]["summary"] if s_.get(key) is not None]
                return float(np.median(vals)) if vals else None

            rows.append({"side": side, "commit": commit, "command": " ".join(launcher),
                         "take": str(args.recording) if args.recording else args.take,
                         "format": fmt, "scale": scale,
                         "resolution": f"{round(full_size[0] * scale)}x{round(full_size[1] * scale)}",
                         "evidence": evidence or "default", "pipeline": "streamed", "frames": frames,
                         "short": args.short,
                         "repeats": args.repeats, "algorithm": args.algorithm, "particles": args.particles,
                         "iterations": args.iterations, "seed": 0,
                         "process_ms_per_frame": float(np.median(ms)),
                         "process_ms_q1": float(np.percentile(ms, 25)), "process_ms_q3": float(np.percentile(ms, 75)),
                         "process_ms_min": float(ms.min()), "process_ms_max": float(ms.max()),
                         "process_ms_per_frame_runs": [float(v) for v in ms],
                         "startup_s": float(np.median(runs[side]["startup"])),
                         "error_mean_mm": float(np.median(errs)) if errs else None, "error_mean_mm_runs": errs,
                         "summary_wall_ms": med("wall"), "summary_read_ms": med("read"),
                         "summary_observation_ms": med("observation"),
                         "summary_optimisation_ms": med("optimisation")})
        base_ms, new_ms = rows[-2]["process_ms_per_frame"], rows[-1]["process_ms_per_frame"]
        print(f"1/{1 / scale:g}: new {new_ms:.1f} against base {base_ms:.1f} ms/frame ({new_ms / base_ms - 1:+.1%})")
    shutil.rmtree(work, ignore_errors=True)
    print_table(rows, [("side", "side", "s"), ("commit", "commit", "s"), ("resolution", "working", "s"),
                       ("process_ms_per_frame", "process ms/frame", ".1f"), ("process_ms_q1", "q1", ".1f"),
                       ("process_ms_q3", "q3", ".1f"), ("error_mean_mm", "error mm", ".1f"),
                       ("startup_s", "start-up s", ".1f"), ("summary_wall_ms", "wall", ".1f"),
                       ("summary_observation_ms", "observation", ".1f"),
                       ("summary_optimisation_ms", "optimisation", ".1f")])
    if args.json:
        meta = metadata()
        meta.update(base_commit=sha, new_commit=sides["new"][1], against=args.against)
        write_json(args.json, rows, meta, "frame_against")
    return 0


def swap_check(args) -> int:
    """``--swap-check``: optimisation ms per frame with the swap check off, refining, in the launches."""
    from swarmcap.lab.standard_takes import standard_take
    from swarmcap.track.config import TrackerConfig, scale_argument
    from swarmcap.track.recovery import RecoveryConfig
    from swarmcap.runs.whole_take import make_tracker, start_joints
    from swarmcap.world.take import load_take

    take = load_take(standard_take(args.take, args.cache, frames=args.frames))
    rows, device = [], None
    for scale in [scale_argument(s) for s in args.scales.split(",")]:
        config = TrackerConfig().with_(algorithm=args.algorithm, particles=args.particles,
                                       iterations=args.iterations, scale=scale, seed=0)
        modes = {"off": make_tracker(take, config.with_(recovery=RecoveryConfig(swaps=()))),
                 "refining": make_tracker(take, config.with_(recovery=RecoveryConfig(swap_swarm=0))),
                 "in the launches": make_tracker(take, config)}
        device = modes["off"].fitness.device
        observations = [modes["off"].observe(take.images(i)) for i in range(take.frame_count)]
        start = start_joints(take)
        times = {m: [] for m in modes}
        evaluations = {m: [] for m in modes}
        for _ in range(args.repeats):
            for tracker in modes.values():
                tracker.start(joints=start)
            for i, obs in enumerate(observations):
                order = list(modes.items())
                for mode, tracker in (order if i % 2 else order[::-1]):
                    t0 = time.perf_counter()
                    est = tracker.step_observation(obs)
                    times[mode].append((time.perf_counter() - t0) * 1e3)
                    evaluations[mode].append(est.evaluations)
        for mode, ms in times.items():
            rows.append({"mode": mode, "take": args.take, "scale": scale, "algorithm": args.algorithm,
                         "particles": args.particles, "iterations": args.iterations, "frames": len(ms),
                         "optimisation_ms": float(np.median(ms)), "q1_ms": float(np.percentile(ms, 25)),
                         "q3_ms": float(np.percentile(ms, 75)), "evaluations": float(np.mean(evaluations[mode]))})
        for tracker in modes.values():
            tracker.preprocessor.close()
    print_table(rows, [("mode", "swap check", "s"), ("optimisation_ms", "ms/frame", ".1f"), ("q1_ms", "q1", ".1f"),
                       ("q3_ms", "q3", ".1f"), ("evaluations", "evaluations", ",.0f")])
    if args.json:
        write_json(args.json, rows, metadata(device), "frame_swap_check")
    return 0


def end_to_end(args) -> int:
    """Whole processes on stored takes (see the module docstring)."""
    import tempfile

    from swarmcap.lab.standard_takes import standard_take
    from swarmcap.track.config import scale_argument
    from swarmcap.world.take import load_take

    rows = []
    work = tempfile.mkdtemp(prefix="swarmcap-e2e-")
    if args.recording:
        return _recording(args, work)
    for fmt in [f.strip() for f in args.formats.split(",") if f.strip()]:
        # "mp4": H.264 as cameras deliver it; "mpeg4": mp4 of MPEG-4 part 2 (OpenCV's "mp4v")
        folder = standard_take(args.take, args.cache, render_scale=1.0, image_format="mp4" if fmt == "mpeg4" else fmt,
                               codec="mpeg4" if fmt == "mpeg4" else "h264")
        take = load_take(folder)
        frames = take.frame_count if args.frames is None else min(args.frames, take.frame_count)
        take.close()
        if not 0 < args.short < frames:
            raise SystemExit(f"--short must lie in 1..{frames - 1}")
        for scale in [scale_argument(x) for x in args.scales.split(",")]:
            modes = [("serial", True, None), ("streamed", False, None)]
            if args.baseline:
                modes.insert(0, ("baseline", False, args.baseline.split()))
            for mode, serial, launcher in modes:
                per_frame, summaries, startups = [], [], []
                for r in range(args.repeats):
                    long_s, summary = _track_process(str(folder), f"{work}/long", frames, scale, args, serial, launcher)
                    short_s, _ = _track_process(str(folder), f"{work}/short", args.short, scale, args, serial, launcher)
                    per_frame.append((long_s - short_s) / (frames - args.short) * 1e3)
                    startups.append(short_s - args.short * per_frame[-1] / 1e3)
                    summaries.append(summary["ms_per_frame"])
                    wall = summary["ms_per_frame"].get("wall")
                    print(f"  {fmt} 1/{1 / scale:g} {mode} run {r}: {per_frame[-1]:.1f} ms/frame (whole process)"
                          + (f", summary wall {wall:.1f}" if wall is not None else ""), flush=True)

                def med(key):
                    vals = [s_[key] for s_ in summaries if s_.get(key) is not None]
                    return float(np.median(vals)) if vals else None

                w = round(1920 * scale)
                rows.append({"take": args.take, "format": fmt, "scale": scale, "resolution": f"{w}x{round(1080 * scale)}",
                             "pipeline": mode, "command": " ".join(launcher) if launcher else "swarmcap",
                             "frames": frames, "short": args.short,
                             "repeats": args.repeats, "algorithm": args.algorithm, "particles": args.particles,
                             "iterations": args.iterations,
                             "process_ms_per_frame": float(np.median(per_frame)),
                             "process_ms_per_frame_runs": per_frame, "startup_s": float(np.median(startups)),
                             "summary_wall_ms": med("wall"), "summary_read_ms": med("read"),
                             "summary_observation_ms": med("observation"),
                             "summary_optimisation_ms": med("optimisation")})
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    print_table(rows, [("format", "format", "s"), ("resolution", "working", "s"), ("pipeline", "pipeline", "s"),
                       ("process_ms_per_frame", "process ms/frame", ".1f"), ("startup_s", "start-up s", ".1f"),
                       ("summary_wall_ms", "wall", ".1f"), ("summary_read_ms", "read", ".1f"),
                       ("summary_observation_ms", "observation", ".1f"),
                       ("summary_optimisation_ms", "optimisation", ".1f")])
    if args.json:
        write_json(args.json, rows, metadata(), "frame_end_to_end")
    return 0


def _recording(args, work: str) -> int:
    """A recording folder (``--recording``: a Pose2Sim trial) tracked whole, from its
    reference start where it has one, with each ``--evidence`` setting, streamed and
    ``--serial``, ``--repeats`` times: the median over frames of each run's end-to-end wall
    time (``summary.json``: from one frame's estimate to the next, decoding, observation and
    the person models included, the start excluded) and its split."""
    import shutil

    from swarmcap.track.config import scale_argument

    folder = Path(args.recording)
    init = folder / "reference_frames_0-49.trc"
    rows = []
    for scale in [scale_argument(x) for x in args.scales.split(",")]:
        for evidence in [e.strip() for e in args.evidence.split(",") if e.strip()]:
            for mode, serial in (("serial", True), ("streamed", False)):
                walls, summaries = [], []
                for r in range(args.repeats):
                    frames = args.frames or 10 ** 6
                    _, summary = _track_process(str(folder), f"{work}/run", frames, scale, args, serial,
                                                evidence=evidence, init=str(init) if init.exists() else None)
                    summaries.append(summary["ms_per_frame"])
                    walls.append(summary["ms_per_frame"]["wall"])
                    print(f"  {folder.name} 1/{1 / scale:g} {evidence} {mode} run {r}: {walls[-1]:.1f} ms/frame "
                          f"(median wall over {summary['frames']} frames)", flush=True)

                def med(key):
                    vals = [s_[key] for s_ in summaries if s_.get(key) is not None]
                    return float(np.median(vals)) if vals else None

                rows.append({"recording": folder.name, "evidence": evidence, "config": args.config, "scale": scale,
                             "pipeline": mode,
                             "repeats": args.repeats, "algorithm": args.algorithm, "particles": args.particles,
                             "iterations": args.iterations, "summary_wall_ms": float(np.median(walls)),
                             "summary_wall_ms_runs": walls, "summary_read_ms": med("read"),
                             "summary_observation_ms": med("observation"),
                             "summary_optimisation_ms": med("optimisation")})
    shutil.rmtree(work, ignore_errors=True)
    print_table(rows, [("evidence", "evidence", "s"), ("pipeline", "pipeline", "s"),
                       ("summary_wall_ms", "wall ms/frame", ".1f"), ("summary_read_ms", "read", ".1f"),
                       ("summary_observation_ms", "observation + person", ".1f"),
                       ("summary_optimisation_ms", "optimisation", ".1f")])
    if args.json:
        write_json(args.json, rows, metadata(), "frame_recording")
    return 0


def main(argv: list[str] | None = None) -> int:
    from swarmcap.track.config import TrackerConfig
    from swarmcap.lab.standard_takes import standard_take
    from swarmcap.world.take import load_take
    from swarmcap.runs.whole_take import make_tracker, start_joints

    p = argparse.ArgumentParser(prog="python -m swarmcap.bench.frame", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--take", default=None, help="standard take name (default cmu_straight; end to end: cmu_diagonal)")
    p.add_argument("--frames", type=int, default=None, help="frames rendered and timed (default 12; end to end: all)")
    p.add_argument("--end-to-end", action="store_true", help="time whole `swarmcap track` processes on stored takes")
    p.add_argument("--formats", default="mp4", help="end to end: comma-separated take formats: mp4 (H.264), "
                                                     "mpeg4 (mp4 of MPEG-4 part 2), jpeg, png")
    p.add_argument("--short", type=int, default=4, help="end to end: frames of the short run whose time is subtracted")
    p.add_argument("--baseline", help="end to end: also run this command's `track` (e.g. an older checkout's "
                                      "swarmcap script), as a baseline in the same run")
    p.add_argument("--against", metavar="REV", help="end to end: time commit REV (checked out and installed under "
                                                    "--cache) and the working tree in turns, in the same run")
    p.add_argument("--swap-check", action="store_true", help="time the optimisation with the limb-swap check off, "
                                                            "refining and in the launches, in turns")
    p.add_argument("--recording", help="end to end: a recording folder (e.g. the bundled Pose2Sim trial) "
                                        "instead of a lab take")
    p.add_argument("--config", help="end to end: a TOML of tracker settings for every run")
    p.add_argument("--evidence", default="background",
                   help="end to end on --recording: comma-separated --evidence settings (default background)")
    p.add_argument("--repeats", type=int, default=2, help="passes over the frames")
    p.add_argument("--warmup", type=int, default=2, help="untimed frames first")
    p.add_argument("--scales", default=None,
                   help="divisors N of 1920x1080 to work at (1/N of the size), e.g. 2,4 (default 2,4; end to end: 4)")
    p.add_argument("--algorithm", default="rapso")
    p.add_argument("--particles", type=int, default=300)
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--swarms", default="1", help="comma-separated sub-swarm counts")
    p.add_argument("--cache", default="runs/takes")
    p.add_argument("--json")
    args = p.parse_args(argv)
    if args.end_to_end:
        args.take = args.take or "cmu_diagonal"
        args.scales = args.scales or "4"
        args.repeats = max(1, args.repeats)
        return against(args) if args.against else end_to_end(args)
    args.take = args.take or "cmu_straight"
    if args.swap_check:
        args.scales = args.scales or "4"
        return swap_check(args)
    args.scales = args.scales or "2,4"
    args.frames = args.frames or 12

    take = load_take(standard_take(args.take, args.cache, render_scale=1.0, frames=args.frames))
    images = [take.images(i) for i in range(take.frame_count)]
    start = start_joints(take)
    rows, device = [], None
    from swarmcap.track.config import scale_argument

    for scale in [scale_argument(s) for s in args.scales.split(",")]:
        for swarms in [int(s) for s in args.swarms.split(",")]:
            config = TrackerConfig().with_(algorithm=args.algorithm, particles=args.particles,
                                           iterations=args.iterations, scale=scale, swarms=swarms, seed=0)
            tracker = make_tracker(take, config)
            device = tracker.fitness.device
            tracker.start(joints=start)
            for i in range(args.warmup):
                tracker.step(images[i % len(images)])
            obs, opt, tot, host = [], [], [], []
            for _ in range(args.repeats):
                tracker.start(joints=start)
                for frame in images:
                    c0 = time.thread_time()
                    t0 = time.perf_counter()
                    est = tracker.step(frame)
                    tot.append((time.perf_counter() - t0) * 1e3)
                    host.append((time.thread_time() - c0) * 1e3)
                    obs.append(est.observation_ms)
                    opt.append(est.optimisation_ms)
            size = take.cameras[0].scaled(scale).size
            evals = config.swarm_config().evaluations
            rows.append({
                "algorithm": args.algorithm, "particles": args.particles, "iterations": args.iterations,
                "swarms": swarms, "scale": scale, "resolution": f"{size[0]}x{size[1]}", "views": len(take.cameras),
                "frames": len(tot),
                "observation_ms": float(np.median(obs)), "optimisation_ms": float(np.median(opt)),
                "total_ms": float(np.median(tot)),
                "total_q1_ms": float(np.percentile(tot, 25)), "total_q3_ms": float(np.percentile(tot, 75)),
                "host_cpu_ms": float(np.median(host)),
                "hypotheses_per_s": evals / (np.median(opt) / 1e3),
            })
            tracker.preprocessor.close()
    print_table(rows, [("algorithm", "alg", "s"), ("particles", "N", "d"), ("iterations", "K", "d"),
                       ("swarms", "swarms", "d"), ("resolution", "resolution", "s"),
                       ("observation_ms", "observation ms", ".1f"), ("optimisation_ms", "optimisation ms", ".1f"),
                       ("total_ms", "total ms", ".1f"), ("total_q1_ms", "q1", ".1f"), ("total_q3_ms", "q3", ".1f"),
                       ("host_cpu_ms", "host CPU ms", ".1f"),
                       ("hypotheses_per_s", "hyp/s", ",.0f")])
    if args.json:
        write_json(args.json, rows, metadata(device), "frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
