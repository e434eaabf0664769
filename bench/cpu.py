"""CPU time of one frame's parts: a measure that a loaded machine moves much less than wall time.

    python -m swarmcap.bench.cpu --json cpu.json
    OTHER_CHECKOUT/.venv/bin/python bench/cpu.py --json base.json     # the same on other code

On a machine shared with other work, wall times drift by several times; the CPU time a
process spends (all its threads: PoCL's included) on a fixed piece of work drifts far
less, so two versions of the code run one after the other can be compared. Parts, each
the median over repeats after warm-up:

- ``evaluate_6000``: the fitness of 6000 hypotheses in 4 views at 480x270 in one call
  (kinematics, projection, rasterisation, reductions, transfers, combination);
- ``evaluate_20x300``: the same hypotheses in 20 calls of 300, as the optimiser makes them,
  and ``..._host``: the calling thread's share of it (the Python side and the launches);
- ``optimiser``: RAPSO 300x20's own work for one frame, against a stand-in fitness that
  costs nothing (same random numbers as with the kernels);
- ``observe_full`` / ``observe_working``: the observation of four 1920x1080 lab views at
  1/4 from full-size images and from images already at 480x270 (as JPEG and video views
  are decoded), 1 and 2 threads over views, default settings of the checkout.

Only public API present in older checkouts too is used, so this file runs on them as a script.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def _median_cpu(fn, repeats: int, warmup: int = 2, clock=time.process_time) -> float:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        c = clock()
        fn()
        out.append(clock() - c)
    return float(np.median(out) * 1e3)


def run(repeats: int = 9) -> dict:
    import cv2

    from swarmcap.fitness.host import Fitness
    from swarmcap.lab.model_scenes import corner_cameras, model_observation, perturbed_poses
    from swarmcap.swarm import make_optimiser
    from swarmcap.track.config import TrackerConfig
    from swarmcap.vision.preprocess import PreprocessConfig, Preprocessor
    from swarmcap.world.body import default_body
    from swarmcap.world.kinematics import rest_pose
    from swarmcap.world.pose import LAYOUT

    out = {}
    body = default_body()
    cams = corner_cameras(1920, 1080)
    fit = Fitness(cams, body)
    pose = rest_pose(body)
    poses = perturbed_poses(pose, 6000, seed=0)
    obs = model_observation(cams, 0.25, pose, body)
    fit.evaluate(obs, poses)
    out["evaluate_6000_cpu_ms"] = _median_cpu(lambda: fit.evaluate(obs, poses), repeats)

    def frame():
        for k in range(20):
            fit.evaluate(obs, poses[k * 300:(k + 1) * 300])

    out["evaluate_20x300_cpu_ms"] = _median_cpu(frame, repeats)
    out["evaluate_20x300_host_cpu_ms"] = _median_cpu(frame, repeats, clock=time.thread_time)

    cfg = TrackerConfig().swarm_config()
    periodic = LAYOUT.periodic
    opt = make_optimiser(cfg, dim=LAYOUT.size, lower=LAYOUT.lower, upper=LAYOUT.upper, periodic=periodic)
    centre = LAYOUT.clip(pose) if hasattr(LAYOUT, "clip") else pose
    sigma = TrackerConfig().sigma_array
    values = np.random.default_rng(1).random(cfg.particles)
    frames = iter(range(10 ** 6))
    out["optimiser_cpu_ms"] = _median_cpu(
        lambda: opt.step(lambda x: values, centre, sigma, np.random.default_rng([0, next(frames)])),
        3 * repeats, clock=time.thread_time)

    from swarmcap.bench.preprocess import lab_frame

    cameras, images, _, plates = lab_frame()
    small = [cv2.resize(im, (480, 270), interpolation=cv2.INTER_AREA) for im in images]
    for threads in (1, 2):
        pre = Preprocessor(cameras, scale=0.25, backgrounds=plates, config=PreprocessConfig(threads=threads))
        out[f"observe_full_{threads}t_cpu_ms"] = _median_cpu(lambda: pre.observe(images), 3 * repeats)
        try:
            pre.observe(small)
        except ValueError:          # older code takes full-size images only
            pass
        else:
            out[f"observe_working_{threads}t_cpu_ms"] = _median_cpu(lambda: pre.observe(small), 3 * repeats)
        pre.close()
    return out


def _commit() -> str | None:
    try:
        import swarmcap

        root = os.path.dirname(os.path.dirname(os.path.abspath(swarmcap.__file__)))
        done = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        return done.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m swarmcap.bench.cpu", description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args(argv)
    figures = run(args.repeats)
    for k, v in figures.items():
        print(f"{k:32s} {v:8.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"benchmark": "cpu", "metadata": {"commit": _commit(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                                         "load_average": os.getloadavg()},
                       "rows": [figures]}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
