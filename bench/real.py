"""The real recording: the bundled Pose2Sim balancing trial, tracked as a user would.

``python -m swarmcap.bench.real [--json FILE] [--markdown FILE] [--out DIR] [--scale 4]``
runs, as whole processes on the folder exactly as shipped:

- ``swarmcap track DIR --scale 4 --out OUT/reference-start --init reference_frames_0-49.trc``
  (started from the reference's frame 0; the body is fitted to that frame);
- ``swarmcap track DIR --scale 4 --out OUT/no-start`` (plates, body, placement, heading and
  posture all found from the recording);

each with ``--seeds`` seeds, and scores each run's ``poses.csv`` against Pose2Sim's markerless reference (OpenPose
BODY_25B keypoints triangulated and filtered, frames 0-49): the mean distance over the 12
limb joints (hips, knees, ankles, shoulders, elbows, wrists), per joint, per frame, its
worst frame (over all seeds; the means are over seeds), also after the run's joints are smoothed as the reference was
(Butterworth, 6 Hz), the joint-angle errors (RMSE and bias in degrees per angle, both
sides through ``swarmcap.world.joint_angles.position_angles``: three-point knee and elbow
flexion, hip and shoulder flexion and adduction; ``swarmcap.bench.angles``), the
re-initialisations (``summary.json``) and wall ms per frame (the
whole process, minus the start-up of ``swarmcap inspect`` on the same folder, divided by
the frames). The baseline measured in the same run is decoding alone: reading all
frames of the four videos through the take loader, in ms per frame.

The reference's keypoints are image landmarks, not joint centres: the offset between
them and the model is measured on frame 0, where the first run starts, as (a) the
residual of the body and pose fitted to the reference (what the model's geometry cannot
follow) and (b) the distance per joint after tracking frame 0 (where the silhouettes put
each joint against its landmark). The reference-start run fits the body to frame 0 only.
This trial is not held out: settings were chosen by scoring runs against the reference's
frames 0-49 (:data:`TUNED_ON`, printed with every run), so its figures are tuning figures.
Where the rest of the error lies is measured by ``fitness_gap``: the floor of the run's
body fitted to the reference on every frame, and whether f(x) prefers the tracked pose
to that fit (then the optimiser found the fitness minimum, and the gap is in the
observation and the model).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from .common import metadata, print_table, write_json

#: What was chosen on this recording by scoring against the reference (frames 0-49).
TUNED_ON = ("[init] headings, hypotheses and rounds (raised after scoring against the reference)",
            "the width-fit grid (swarmcap.start.shape.GRID)")
#: Chosen on frames 0-24 only, frames 25-49 not looked at: those frames are held out from these.
TUNED_ON_FIRST_HALF = ("[init] width_frames",)
TUNED_LINE = ("tuned on this trial (frames 0-49 of the reference): " + "; ".join(TUNED_ON) +
              "; on frames 0-24 only (25-49 held out from it): " + "; ".join(TUNED_ON_FIRST_HALF))
#: the reference's frames split into the half later choices were made on and the half kept back
HALVES = {"0-24": slice(0, 25), "25-49": slice(25, 50)}

from swarmcap.evaluate.metrics import LIMB_JOINTS as LIMBS  # noqa: E402
from swarmcap.evaluate.metrics import limb_errors  # noqa: E402

#: The angle errors in the runs' table (three-point flexion; every angle is in the JSON).
ANGLE_COLUMNS = ("knee_angle_r", "knee_angle_l", "elbow_flex_r", "elbow_flex_l")


def _swarmcap(*args: str) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "swarmcap.app.cli", *args], capture_output=True, text=True)
    return time.perf_counter() - t0, done


def decode_ms(take) -> float:
    t0 = time.perf_counter()
    for i in range(take.frame_count):
        take.images(i)
    return (time.perf_counter() - t0) * 1e3 / take.frame_count


def score(run: Path, reference: np.ndarray, fps: float) -> dict:
    """Errors of a run's poses against the reference ``(T, 15, 3)`` over the limb joints, and its angle errors."""
    from swarmcap.export.angles import reference_errors
    from swarmcap.world.smoothing import Smoothing, smooth_poses
    from swarmcap.world.body import load_body
    from swarmcap.world.joints_csv import read_joints_csv
    from swarmcap.world.kinematics import forward_kinematics

    joints = read_joints_csv(run / "poses.csv").as_model_joints()
    out = {}
    variants = {"raw": joints}
    with np.load(run / "checkpoint.npz") as z:
        poses = z["poses"]
    smoothed, _ = smooth_poses(poses, fps, Smoothing.parse("butterworth:6"))
    variants["butterworth 6 Hz"] = forward_kinematics(smoothed, load_body(run / "body.toml")).joints
    for name, J in variants.items():
        e = limb_errors(J, reference)      # (T, 12)
        per_frame = e.mean(axis=1)
        out[name] = {"mean_mm": float(e.mean()), "std_mm": float(per_frame.std()), "worst_frame_mm": float(per_frame.max()),
                     **{f"frames_{h}_mm": float(per_frame[cut].mean()) for h, cut in HALVES.items()},
                     "worst_frame": int(per_frame.argmax()), "per_joint_mm": dict(zip(LIMBS, e.mean(axis=0).round(1).tolist())),
                     "per_frame_mm": per_frame.round(1).tolist()}
        n = min(len(J), len(reference))
        out[name]["angles"] = reference_errors(J[:n], reference[:n])
    summary = json.loads((run / "summary.json").read_text())
    out["frames_tracked"] = int(summary["frames"])
    out["tracking_ms_per_frame"] = summary["ms_per_frame"].get("wall")          # median, end to end
    out["tracking_ms_mean"] = summary["ms_per_frame"].get("wall_mean")
    out["recoveries"] = summary.get("recoveries")
    out["start"] = summary.get("start")
    return out


def _mean_of(per_seed: list[dict], variant: str) -> dict:
    """Figures of several seeds' runs: means over seeds; the worst frame is the worst of all."""
    vs = [s[variant] for s in per_seed]
    means = [v["mean_mm"] for v in vs]
    return {"mean_mm": float(np.mean(means)), "seed_spread_mm": float(np.ptp(means)),
            **{f"frames_{h}_mm": float(np.mean([v[f"frames_{h}_mm"] for v in vs])) for h in HALVES},
            "per_seed_mean_mm": means, "std_mm": float(np.mean([v["std_mm"] for v in vs])),
            "worst_frame_mm": float(max(v["worst_frame_mm"] for v in vs)),
            "per_joint_mm": {j: float(np.mean([v["per_joint_mm"][j] for v in vs])) for j in LIMBS},
            "angles_rmse_deg": {a: float(np.mean([v["angles"][a]["rmse_deg"] for v in vs])) for a in vs[0]["angles"]},
            "angles_bias_deg": {a: float(np.mean([v["angles"][a]["bias_deg"] for v in vs])) for a in vs[0]["angles"]}}


def frame0_offsets(take, reference: np.ndarray, run: Path) -> dict:
    """(a) the body and pose fitted to the reference's frame 0: residual per joint; (b) the
    tracked frame 0 of the reference-start run against the reference, per joint (mm)."""
    from swarmcap.world.body import fit_body
    from swarmcap.world.ik import inverse_kinematics
    from swarmcap.world.joints_csv import read_joints_csv
    from swarmcap.world.kinematics import forward_kinematics
    from swarmcap.world.pose import JOINT_NAMES

    named = {n: reference[0, i] for i, n in enumerate(JOINT_NAMES) if np.all(np.isfinite(reference[0, i]))}
    body = fit_body(named)
    fitted = forward_kinematics(inverse_kinematics(reference[0], body), body).joints[0]
    tracked = read_joints_csv(run / "poses.csv").as_model_joints()[0]
    a = limb_errors(fitted[None], reference[:1])[0]
    b = limb_errors(tracked[None], reference[:1])[0]
    return {"fit_residual_mm": dict(zip(LIMBS, a.round(1).tolist())), "fit_residual_mean_mm": float(a.mean()),
            "tracked_frame0_mm": dict(zip(LIMBS, b.round(1).tolist())), "tracked_frame0_mean_mm": float(b.mean())}


def fitness_gap(take, reference: np.ndarray, run: Path, config, every: int = 4) -> dict:
    """Where the remaining error lies, on the reference-start run ``run``: (a) the floor, the
    run's body fitted to the reference on every frame (inverse kinematics; what a rigid
    cone model can reach against landmarks whose bone lengths vary); (b) on every
    ``every``-th frame, f(x) of the tracked pose against f(x) of that fitted pose, scored with
    the run's own plates and body and its settings ``config`` (a ``TrackerConfig``). If the tracked pose scores lower on a frame, the search
    found the fitness minimum there, and the distance to the reference comes from the
    observation and the model, not from the optimiser."""
    from swarmcap.runs.whole_take import read_start
    from swarmcap.world.ik import inverse_kinematics
    from swarmcap.world.kinematics import forward_kinematics

    start = read_start(run / "start", take.cameras)
    with np.load(run / "checkpoint.npz") as z:
        poses = z["poses"]
    n = min(len(poses), len(reference))
    fitted = np.stack([inverse_kinematics(reference[f], start.body, init=poses[f]) for f in range(n)])
    floor = limb_errors(forward_kinematics(fitted, start.body).joints, reference)
    tracker = start.tracker(take, config)
    try:
        frames, tracked_f, fitted_f = list(range(0, n, every)), [], []
        for f in frames:
            images = take.images(f)
            # the person's evidence from crops placed by the tracked pose (the run placed them two frames back)
            person = tracker.person.observe(images, poses[f]) if tracker.person is not None else None
            obs = tracker.preprocessor.observe(images, person=person)
            v = tracker.fitness.evaluate(obs, np.stack([poses[f], fitted[f]]))
            tracked_f.append(float(v[0]))
            fitted_f.append(float(v[1]))
    finally:
        tracker.close()
    lower = int(np.sum(np.array(tracked_f) < np.array(fitted_f)))
    return {"floor_mean_mm": float(floor.mean()), "floor_per_joint_mm": dict(zip(LIMBS, floor.mean(axis=0).round(1).tolist())),
            "frames": frames, "tracked_fitness": tracked_f, "reference_fit_fitness": fitted_f,
            "frames_tracked_scores_lower": lower}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m swarmcap.bench.real", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", help="write the results here")
    p.add_argument("--markdown", help="write the tables here")
    p.add_argument("--out", default="runs/real", help="run folders (default runs/real); existing runs are redone")
    p.add_argument("--scale", default="4", help="--scale of the track commands (default 4)")
    p.add_argument("--recording", help="the Pose2Sim trial folder (default: the bundled balancing trial)")
    p.add_argument("--config", help="a TOML of tracker settings for both runs")
    p.add_argument("--seeds", type=int, default=3, help="seeds per run (default 3); the figures are their mean")
    p.add_argument("--evidence", default="background",
                   help="comma-separated --evidence settings to run (background, masks, keypoints, all; "
                        "default background)")
    args = p.parse_args(argv)

    from swarmcap.mocap.keypoints import read_keypoints
    from swarmcap.track.config import TrackerConfig, scale_argument
    from swarmcap.world.recordings import bundled_recording
    from swarmcap.world.take import load_take

    folder = Path(args.recording) if args.recording else bundled_recording("pose2sim_balancing")
    trc = folder / "reference_frames_0-49.trc"
    take = load_take(folder)
    reference = read_keypoints(trc, take.cameras).as_model_joints()
    out = Path(args.out)
    startup, done = _swarmcap("inspect", str(folder))
    if done.returncode != 0:
        raise SystemExit(f"swarmcap inspect failed:\n{done.stderr[-2000:]}")
    decode = decode_ms(take)
    extra = ["--config", args.config] if args.config else []
    rows, results = [], {}
    evidences = [e.strip() for e in args.evidence.split(",") if e.strip()]
    runs = [(ev, name, init) for ev in evidences
            for name, init in (("reference-start", ["--init", str(trc)]), ("no-start", []))]
    for ev, start_name, init in runs:
        name = start_name if evidences == ["background"] else f"{ev} {start_name}"
        per_seed = []
        for seed in range(args.seeds):
            run = out / f"{name.replace(' ', '-')}-seed{seed}"
            wall, done = _swarmcap("track", str(folder), "--scale", args.scale, "--out", str(run), "--restart",
                                   "--quiet", "--seed", str(seed), "--evidence", ev, *init, *extra)
            if done.returncode != 0:
                raise SystemExit(f"swarmcap track ({name}, seed {seed}) failed:\n{done.stderr[-3000:]}")
            s = score(run, reference, take.fps)
            s["wall_s"] = wall
            s["wall_ms_per_frame"] = (wall - startup) * 1e3 / s["frames_tracked"]
            # what the process spent before its first frame: plates, model pass, search
            s["start_s"] = wall - startup - s["frames_tracked"] * (s["tracking_ms_mean"] or 0.0) / 1e3
            s["seed"] = seed
            per_seed.append(s)
        results[name] = {"evidence": ev, "start": start_name, "seeds": per_seed,
                         "raw": _mean_of(per_seed, "raw"), "butterworth 6 Hz": _mean_of(per_seed, "butterworth 6 Hz")}
        for variant in ("raw", "butterworth 6 Hz"):
            v = results[name][variant]
            rows.append({"run": name, "joints": variant, "mean": v["mean_mm"], "spread": v["seed_spread_mm"],
                         **{f"frames {h}": v[f"frames_{h}_mm"] for h in HALVES},
                         "std": v["std_mm"], "worst": v["worst_frame_mm"],
                         "reinit": sum((s["recoveries"] or {}).get("reinitialisations", 0) for s in per_seed),
                         "frames": min(s["frames_tracked"] for s in per_seed),
                         "ms": float(np.median([s["wall_ms_per_frame"] for s in per_seed])),
                         "track_ms": float(np.median([s["tracking_ms_per_frame"] for s in per_seed])),
                         "start_s": float(np.median([s["start_s"] for s in per_seed])), "decode_ms": decode,
                         **{f"{a} deg": v["angles_rmse_deg"][a] for a in ANGLE_COLUMNS}})
    first = "reference-start" if evidences == ["background"] else f"{evidences[0]}-reference-start"
    offsets = frame0_offsets(take, reference, out / f"{first}-seed0")
    from dataclasses import replace as _replace

    config = TrackerConfig.load(args.config).with_(scale=scale_argument(args.scale))
    config = config.with_(evidence=_replace(config.evidence, kind=evidences[0]))
    gap = fitness_gap(take, reference, out / f"{first}-seed0", config)
    cols = [("run", "run", "s"), ("joints", "joints", "s"), ("mean", "mean mm", ".1f")] + \
           [(f"frames {h}", f"frames {h} mm", ".1f") for h in HALVES] + [
            ("spread", "seed spread", ".1f"), ("std", "std over frames", ".1f"), ("worst", "worst frame mm", ".1f"),
            ("reinit", "re-inits", "d"), ("frames", "frames", "d"), ("ms", "wall ms/frame", ".1f"),
            ("start_s", "of which start s", ".1f"), ("track_ms", "tracking ms/frame", ".1f"),
            ("decode_ms", "decode-only ms/frame", ".1f")] + [(f"{a} deg", f"{a} RMSE deg", ".1f") for a in ANGLE_COLUMNS]
    print_table(rows, cols)
    joint_rows = [{"joint": j, **{n: results[n]["raw"]["per_joint_mm"][j] for n in results},
                   "fit": offsets["fit_residual_mm"][j], "frame0": offsets["tracked_frame0_mm"][j]} for j in LIMBS]
    jcols = [("joint", "joint", "s")] + [(n, f"{n} mm", ".1f") for n in results] + \
            [("fit", "frame-0 fit residual", ".1f"), ("frame0", "frame 0 tracked", ".1f")]
    print()
    print_table(joint_rows, jcols)
    gap_line = (f"\nreference fitted by the run's body on every frame (the floor): {gap['floor_mean_mm']:.1f} mm; "
                f"f(x) of the tracked pose below that of the fitted pose on {gap['frames_tracked_scores_lower']} of "
                f"{len(gap['frames'])} frames (mean {np.mean(gap['tracked_fitness']):.4f} against "
                f"{np.mean(gap['reference_fit_fitness']):.4f})")
    print(gap_line)
    print(TUNED_LINE)
    if args.markdown:
        import io

        buf = io.StringIO()
        print_table(rows, cols, file=buf)
        print("", file=buf)
        print_table(joint_rows, jcols, file=buf)
        print(gap_line, file=buf)
        print(TUNED_LINE, file=buf)
        Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown).write_text(buf.getvalue())
    if args.json:
        write_json(args.json, rows, {**metadata(), "recording": str(folder), "scale": args.scale,
                                     "startup_s": startup, "decode_ms_per_frame": decode, "frame0_offsets": offsets,
                                     "fitness_gap": gap,
                                     "results": results, "threads": os.environ.get("POCL_MAX_PTHREAD_COUNT")},
                   "real")
    return 0


if __name__ == "__main__":
    sys.exit(main())
