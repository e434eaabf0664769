"""PARSEC sequenceB: bodytrack's start pose converted to swarmcap's, checked against the masks,
and both frames tracked from the masks.

``python -m swarmcap.bench.parsec [--json FILE] [--scale 4 2] [--seeds 5]`` prints:

- **conversion**: the share of limb axis points (``metrics.limb_points_inside``: 10
  segments x 10 points) that project onto each view's foreground mask, for bodytrack's
  ``InitialPose.txt`` converted to the 15 joints (``swarmcap.world.parsec``), for
  bodytrack's own frame-0 estimate (``poses_from_parsec_small.txt``) converted the same
  way, and, as a control that the measure can fail, the start pose with every joint
  angle negated; also the joint distances between the converted start and bodytrack's
  frame-0 estimate;
- **start**: the swarmcap pose fitted to the converted joints (IK, body from
  ``BodyShapeParameters.txt``): its joint error and its own limbs' share inside the masks;
- **tracked**: RAPSO 300x20 from that start over both frames from the FG masks, per
  scale and seed: f(x) of the start pose and of the estimate on each frame (lower is
  better), the estimate's limbs inside the masks, and its joints' distance to
  bodytrack's frame-0 estimate.

There is no ground truth for these frames; nothing here is tuned on them.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np

from swarmcap.track.config import scale_argument

from .common import metadata, print_table, write_json


def _inside(cameras, masks, joints) -> dict:
    from swarmcap.evaluate.metrics import limb_points_inside

    f = limb_points_inside(cameras, masks, joints)     # (V, S)
    per_view = f.mean(axis=1)
    out = {f"view{v + 1}": float(x) for v, x in enumerate(per_view)}
    out["mean"] = float(f.mean())
    out["worst_segment"] = float(f.min())
    return out


def conversion_rows(take, start) -> list[dict]:
    from swarmcap.world.parsec import bodytrack_joints, read_bodytrack_poses

    estimate = bodytrack_joints(read_bodytrack_poses(take.path / "poses_from_parsec_small.txt")[0], start.shape)
    negated = start.pose.copy()
    negated[6:] = -negated[6:]
    rows = []
    for name, joints in (("InitialPose.txt, converted", start.joints),
                         ("bodytrack's frame-0 estimate, converted", estimate),
                         ("control: joint angles negated", bodytrack_joints(negated, start.shape))):
        for frame in range(take.frame_count):
            rows.append({"what": name, "frame": frame, **_inside(take.cameras, take.masks(frame), joints)})
    d = np.linalg.norm(start.joints - estimate, axis=1)
    return rows, {"start_to_bodytrack_estimate_mm": {"mean": float(d.mean()), "max": float(d.max())}}, estimate


def tracked_rows(take, start, estimate, scales: Sequence[float], seeds: int) -> list[dict]:
    from swarmcap.track.config import TrackerConfig
    from swarmcap.track.tracker import Tracker
    from swarmcap.world.ik import inverse_kinematics, joint_error
    from swarmcap.world.kinematics import forward_kinematics

    body = take.body
    pose0 = inverse_kinematics(start.joints, body)
    model0 = forward_kinematics(pose0, body).joints[0]
    ik = np.linalg.norm(model0 - start.joints, axis=1)
    rows = [{"what": "start pose (IK)", "scale": None, "seed": None, "frame": frame,
             **_inside(take.cameras, take.masks(frame), model0)} for frame in range(take.frame_count)]
    extra = {"ik_error_mm": {"mean": float(joint_error(pose0, start.joints, body)), "max": float(ik.max())},
             "start_model_to_bodytrack_estimate_mm": float(np.linalg.norm(model0 - estimate, axis=1).mean())}
    for scale in scales:
        for seed in range(seeds):
            config = TrackerConfig().with_(algorithm="rapso", particles=300, iterations=20, scale=scale, seed=seed)
            tracker = Tracker(take.cameras, body, config)
            tracker.start(pose=pose0)
            for frame in range(take.frame_count):
                images, masks = take.images(frame), take.masks(frame)
                obs = tracker.preprocessor.observe(images, masks)
                f_start = float(tracker.fitness.evaluate(obs, pose0[None])[0])
                est = tracker.step_observation(obs)
                rows.append({"what": "tracked RAPSO 300x20", "scale": f"1/{round(1 / scale)}", "seed": seed,
                             "frame": frame, "f_start": f_start, "f_tracked": est.fitness,
                             "to_bodytrack_mm": float(np.linalg.norm(est.joints - estimate, axis=1).mean()),
                             **_inside(take.cameras, masks, est.joints)})
    return rows, extra


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarmcap.bench.parsec", description=__doc__.split("\n")[0])
    parser.add_argument("--json", help="write the rows and metadata here")
    parser.add_argument("--scale", type=scale_argument, nargs="+", default=[0.25, 0.5], metavar="N",
                        help="divisors of the 640x480 images to track at (default 4 2)")
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args(argv)

    from swarmcap.world.parsec import read_parsec_start
    from swarmcap.world.take import bundled_parsec, load_take

    take = load_take(bundled_parsec())
    start = read_parsec_start(take.path)
    conv, extra, estimate = conversion_rows(take, start)
    views = [f"view{v + 1}" for v in range(len(take.cameras))]
    inside_cols = [(v, v, ".3f") for v in views] + [("mean", "mean", ".3f"), ("worst_segment", "worst segment", ".2f")]
    print("Limb axis points inside the FG masks (share of 10 x 10 points per view):")
    print_table(conv, [("what", "pose", "s"), ("frame", "frame", "d")] + inside_cols)
    d = extra["start_to_bodytrack_estimate_mm"]
    print(f"\nconverted InitialPose.txt vs bodytrack's frame-0 estimate: {d['mean']:.1f} mm mean, {d['max']:.1f} mm max")
    tracked, more = tracked_rows(take, start, estimate, args.scale, args.seeds)
    extra.update(more)
    print(f"IK of the converted joints: {more['ik_error_mm']['mean']:.1f} mm mean, {more['ik_error_mm']['max']:.1f} mm max; "
          f"the fitted start model's joints are {more['start_model_to_bodytrack_estimate_mm']:.1f} mm from bodytrack's "
          "frame-0 estimate\n")
    print_table(tracked, [("what", "pose", "s"), ("scale", "scale", "s"), ("seed", "seed", "d"), ("frame", "frame", "d"),
                          ("f_start", "f(start)", ".4f"), ("f_tracked", "f(tracked)", ".4f"),
                          ("to_bodytrack_mm", "to bodytrack [mm]", ".1f")] + inside_cols)
    runs = [r for r in tracked if "f_tracked" in r]
    print()
    for scale in dict.fromkeys(r["scale"] for r in runs):
        for frame in range(take.frame_count):
            rs = [r for r in runs if r["scale"] == scale and r["frame"] == frame]
            better = sum(r["f_tracked"] < r["f_start"] for r in rs)
            print(f"scale {scale}, frame {frame}: f(x) {rs[0]['f_start']:.4f} at the start, "
                  f"{np.mean([r['f_tracked'] for r in rs]):.4f} tracked (mean of {len(rs)} seeds, better in {better}); "
                  f"limb points on the masks {np.mean([r['mean'] for r in rs]):.3f}")
    if args.json:
        write_json(args.json, conv + tracked, {**metadata(), **extra}, "parsec")
    return 0


if __name__ == "__main__":
    sys.exit(main())
