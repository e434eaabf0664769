"""Sub-swarms on worker daemons: the paper's Tables 3 and 4 on the lab takes, and a cost model.

Starts ``--workers`` ``swarmcap worker`` daemons on loopback (``--threads`` PoCL threads
each; the same daemons serve every session below) and tracks the lab takes through the
coordinator, RAPSO 300x20 split into sub-swarms, at 480x270 (take scale 1/2):

- ``speed``: ms per frame against sub-swarms (1, 2, 4, 8) and worker processes (1, 2, 4),
  images in memory, observation on the coordinator included; beside it, in this run, the
  in-process tracker with one swarm of 300 on one thread;
- ``pair``: one worker with 300 particles against two with 150, frame by frame in turn;
- ``ping``: a best's trip from one process's exchange to another's, receiver polling
  (the transport alone), and in ``speed`` the age of each best at its use in another
  worker (publication to the collect that took it, so up to one iteration of waiting);
- ``bytes``: bytes per frame on the wire (compact observation, with and without zlib;
  images as PNG; answers; bests);
- ``accuracy``: joint error against the number of sub-swarms on the four lab takes;
- ``kill``: one of three workers killed mid-take (stopped as a frame is sent, SIGKILL
  while the others optimise it), a new one started on its address three quarters in:
  frames lost and error against the same run without the kill, in both exchange modes;
- ``model``: a cost model fitted to ``speed``, ``ping`` and ``bytes``, extrapolated to 8,
  16 and 64 nodes, with its assumptions.

    python -m swarmcap.bench.cluster --rounds 4 --json bench/results/cluster.json
    python -m swarmcap.bench.cluster --parts speed,ping,bytes,model --frames 20

On one 2-core machine several worker processes share the cores: the figures show the
cost of the protocol and of splitting the swarm; the model says what separate nodes
would give. No setting was tuned on these takes.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..net import ClusterConfig, on_workers
from .common import metadata, print_table

PARTS = ("speed", "pair", "ping", "bytes", "accuracy", "kill", "model")
TAKES = ("cmu_straight", "cmu_diagonal", "opensim_straight", "opensim_diagonal")
GIGE_BYTES_PER_S = 117e6            # 1 GigE payload rate after Ethernet/IP/TCP framing
LINK_LATENCY_S = 100e-6             # one way, a switched LAN


def _q(values) -> dict:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "q1": None, "q3": None, "n": 0}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "n": int(v.size)}


#: the coordinator's settings here: a deadline that every answer meets, so that what is
#: measured is the work, not the answers left out
CLUSTER = ClusterConfig(deadline_ms=30000.0)


def _config(particles, iterations, swarms, seed=0):
    from swarmcap.track.config import TrackerConfig

    return TrackerConfig(algorithm="rapso", particles=particles, iterations=iterations, swarms=swarms, scale=0.5,
                         seed=seed)


# ---------------------------------------------------------------- speed (Table 3)
def run_speed(take, endpoints, args) -> list[dict]:
    """Every configuration runs ``--rounds`` blocks of ``--frames`` frames, the blocks of all
    configurations interleaved, so that the load of a shared machine falls on all alike."""
    from swarmcap.runs.whole_take import make_tracker, start_joints

    frames = args.frames + args.warmup
    images = [take.images(i % take.frame_count) for i in range(frames)]
    start = start_joints(take)
    K = args.iterations
    steps = _config(args.particles, K, 1).swarm_config().iterations_run     # iterations after the first evaluation
    # P = 0: in-process, one swarm of N (the baselines, and the cost per particle of the model)
    configs = [(0, 1, n) for n in sorted({args.particles // 4, args.particles // 2, args.particles})] \
        + [(P, S, args.particles) for P in args.procs for S in args.swarms if S >= P]
    samples: dict[tuple, list] = {c: [] for c in configs}
    stats: dict[tuple, list] = {c: [] for c in configs}
    for rnd in range(args.rounds):
        for P, S, N in configs:
            config = _config(N, K, S)
            tracker = make_tracker(take, config, remote=on_workers(endpoints[:P], cluster=CLUSTER) if P else None)
            tracker.start(joints=start)
            for i, img in enumerate(images):
                t0 = time.perf_counter()
                est = tracker.step(img)
                if i >= args.warmup:
                    samples[(P, S, N)].append(((time.perf_counter() - t0) * 1e3, est))
            tracker.close()
            tracker.preprocessor.close()
            if P:
                stats[(P, S, N)].append(tracker.remote.summary())
        print(f"  round {rnd + 1}/{args.rounds}: " + ", ".join(
            f"P{P}/S{S}/N{N} {np.median([t for t, _ in samples[(P, S, N)]]):.0f}" for P, S, N in configs) + " ms/frame",
            flush=True)
    rows = []
    for P, S, N in configs:
        res = samples[(P, S, N)]
        row = {"mode": "workers" if P else "in-process", "processes": max(P, 1), "swarms": S,
               "particles": N, "particles_per_process": max(_sizes(N, S, max(P, 1))),
               "swarms_per_process": int(np.ceil(S / max(P, 1))), "frames": len(res),
               "total_ms": _q([t for t, _ in res]), "observation_ms": _q([e.observation_ms for _, e in res]),
               "optimisation_ms": _q([e.optimisation_ms for _, e in res])}
        if P:
            ages, ex_bytes, messages, ex_s = [], [], 0, 0.0
            for summary in stats[(P, S, N)]:
                for info in summary["per_worker"].values():
                    w = info.get("worker") or {}
                    ex = w.get("exchange") or {}
                    if ex.get("age_ms"):
                        ages.append(ex["age_ms"]["median"])
                    if w.get("frames"):
                        ex_bytes.append(ex["bytes_sent"] / w["frames"])
                    messages += ex.get("received", 0) + ex.get("sent", 0)
                    ex_s += ex.get("exchange_s", 0.0)
            row.update({
                "busiest_worker_ms": _q([max(a.optimise_ms for a in e.cluster.answers) for _, e in res]),
                "decode_ms": _q([np.mean([a.decode_ms for a in e.cluster.answers]) for _, e in res]),
                "exchange_ms_per_iteration": _q([np.mean([a.exchange_s for a in e.cluster.answers]) * 1e3 / (steps + 1)
                                                 for _, e in res]),
                "bests_received_per_frame": _q([np.mean([a.received for a in e.cluster.answers]) for _, e in res]),
                "age_at_use_ms_median_per_worker": ages,
                "exchange_us_per_message": ex_s / messages * 1e6 if messages else None,
                "bytes_out_per_frame": float(np.median([e.cluster.bytes_out for _, e in res])),
                "bytes_in_per_frame": float(np.median([e.cluster.bytes_in for _, e in res])),
                "best_bytes_per_worker_frame": float(np.mean(ex_bytes)) if ex_bytes else None,
                "frames_with_missing_worker": sum(s["frames_with_missing_worker"] for s in stats[(P, S, N)]),
            })
        rows.append(row)
    return rows


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_pair(take, pool, args) -> dict:
    """One worker with one swarm of N against two workers with N/2 each (one sub-swarm
    each), frame by frame in turn, so that both see the same load of a shared machine.
    Besides wall time, each worker's CPU time per frame: with a core of its own, a frame
    takes at least its busiest worker's CPU time, whatever else runs on the machine."""
    from swarmcap.runs.whole_take import make_tracker, start_joints

    endpoints = [w.control for w in pool.workers]
    pids = [w.pid for w in pool.workers[:3]]

    images = [take.images(i % take.frame_count) for i in range(args.pair_frames + args.warmup)]
    one = make_tracker(take, _config(args.particles, args.iterations, 1),
                       remote=on_workers(endpoints[:1], cluster=CLUSTER))
    two = make_tracker(take, _config(args.particles, args.iterations, 2),
                       remote=on_workers(endpoints[1:3], cluster=CLUSTER))
    times = {"one": [], "two": []}
    cpu = {pid: 0.0 for pid in pids}          # CPU seconds over the timed frames, per worker
    try:
        for tracker in (one, two):
            tracker.start(joints=start_joints(take))
        for i, img in enumerate(images):
            for name, tracker, mine in (("one", one, pids[:1]), ("two", two, pids[1:3])):
                c0 = [_cpu_s(p) for p in mine]
                t0 = time.perf_counter()
                tracker.step(img)
                if i >= args.warmup:
                    times[name].append((time.perf_counter() - t0) * 1e3)
                    for p, c in zip(mine, c0):
                        cpu[p] += _cpu_s(p) - c
    finally:
        for tracker in (one, two):
            tracker.close()
            tracker.preprocessor.close()
    ratio = np.asarray(times["two"]) / np.asarray(times["one"])
    n = max(len(times["one"]), 1)
    return {"frames": len(times["one"]), "one_worker_ms": _q(times["one"]), "two_workers_ms": _q(times["two"]),
            "ratio_two_over_one": _q(ratio), "two_faster_frames": int(np.sum(ratio < 1.0)),
            "one_worker_cpu_ms": cpu[pids[0]] / n * 1e3,
            "two_workers_cpu_ms": [cpu[pids[1]] / n * 1e3, cpu[pids[2]] / n * 1e3],
            "cpu": "CPU ms per frame of each worker process (all its threads), over the timed frames",
            "particles": args.particles, "threads_per_worker": args.threads,
            "what": f"1 worker x {args.particles} particles (1 sub-swarm) against 2 workers x "
                    f"{args.particles // 2} (1 sub-swarm each), frames alternating"}


def _sizes(particles: int, swarms: int, procs: int) -> list[int]:
    """Particles per process for ``swarms`` sub-swarms over ``procs`` workers (coordinator's split)."""
    from swarmcap.swarm.subswarms import split_particles
    from swarmcap.net.coordinator import assign

    sizes = split_particles(particles, swarms)
    return [sum(sizes[i] for i in ids) for ids in assign(swarms, [str(i) for i in range(procs)]).values()]


# ---------------------------------------------------------------- ping
def _ping_receiver(parent_endpoint: str, session: str, count: int, conn) -> None:
    from swarmcap.net.exchange import ZmqExchange

    ex = ZmqExchange("tcp://127.0.0.1:*", [parent_endpoint], session=session)
    conn.send("ready")
    end = time.monotonic() + 60
    while ex.stats.received < count and time.monotonic() < end:
        if ex._sub.poll(100):
            ex.collect(1, 0)
    conn.send(list(ex.stats.ages_ms))
    ex.close()


def run_ping(count: int = 2000, interval_s: float = 0.002) -> dict:
    from swarmcap.net.exchange import ZmqExchange

    session = "b" * 16
    ex = ZmqExchange("tcp://127.0.0.1:*", [], session=session)
    ctx = multiprocessing.get_context("spawn")
    here, there = ctx.Pipe()
    proc = ctx.Process(target=_ping_receiver, args=(ex.endpoint, session, count, there))
    proc.start()
    assert here.recv() == "ready"
    pose = np.zeros(27)
    time.sleep(0.5)                              # let the subscription join
    sent = 0
    t_end = time.monotonic() + 120
    while not here.poll() and time.monotonic() < t_end:
        ex.publish(0, 0, pose, 1.0 - sent * 1e-6)
        sent += 1
        time.sleep(interval_s)
    ages = here.recv()
    proc.join(10)
    ex.close()
    return {"messages": len(ages), "sent": sent, "interval_ms": interval_s * 1e3, "latency_ms": _q(ages),
            "p90_ms": float(np.percentile(ages, 90)) if ages else None,
            "what": "publish() in one process to the receiver's collect(), receiver polling its socket"}


# ---------------------------------------------------------------- bytes
def run_bytes(take, frames: int = 5) -> dict:
    from swarmcap.net import compact
    from swarmcap.runs.whole_take import take_body
    from swarmcap.vision.preprocess import Preprocessor

    config = _config(300, 20, 8)
    pre = Preprocessor(take.cameras, scale=config.scale, backgrounds=take.backgrounds())
    none, zl, png, raw = [], [], [], []
    ms = {k: [] for k in ("encode_none", "decode_none", "encode_zlib", "decode_zlib", "encode_png")}
    cams = take.cameras
    for i in range(frames):
        images = take.images(i)
        obs = pre.observe(images)
        raw.append(obs.silhouette.size * 4 + obs.edge_distance.nbytes)    # float32 silhouettes + distances
        for mode, sizes in (("none", none), ("zlib", zl)):
            t0 = time.perf_counter()
            fields, bufs = compact.encode_observation(obs, 12.0, mode)
            t1 = time.perf_counter()
            compact.decode_observation(fields, bufs, cams, 12.0)
            t2 = time.perf_counter()
            ms[f"encode_{mode}"].append((t1 - t0) * 1e3)
            ms[f"decode_{mode}"].append((t2 - t1) * 1e3)
            sizes.append(sum(len(b) for b in bufs))
        t0 = time.perf_counter()
        png.append(sum(len(b) for b in compact.encode_images(images)[1]))
        ms["encode_png"].append((time.perf_counter() - t0) * 1e3)
    pre.close()
    from swarmcap.net.protocol import encode

    rig = json.dumps(compact.rig_fields(take.cameras, take_body(take)))
    best = sum(len(f) for f in encode(7, 1234, np.zeros(27), 0.123456789, "c" * 32, sent=time.time(), round=20))
    V, H, W = obs.silhouette.shape
    return {"views": V, "resolution": f"{W}x{H}", "image_size": "x".join(map(str, take.cameras[0].size)),
            "observation_uncompressed": float(np.median(none)), "observation_zlib": float(np.median(zl)),
            "observation_float32": float(np.median(raw)), "images_png": float(np.median(png)),
            "session_header_rig_bytes": len(rig), "best_message": best,
            "ms": {k: float(np.median(v)) for k, v in ms.items()}}


# ---------------------------------------------------------------- accuracy (Table 4) and kill
def _track(take, config, endpoints, on_frame=None, cluster: ClusterConfig = CLUSTER):
    from swarmcap.runs.whole_take import make_tracker, track_take

    tracker = make_tracker(take, config, remote=on_workers(endpoints, cluster=cluster))
    try:
        result = track_take(take, config, tracker=tracker, on_frame=on_frame)
    finally:
        tracker.close()
        tracker.preprocessor.close()
    return result, tracker.remote.summary(), tracker.remote.frames


def run_accuracy(takes, endpoints, args) -> list[dict]:
    rows = []
    for name, take in takes.items():
        for S in args.swarms:
            P = min(S, len(endpoints))
            for seed in range(args.seeds):
                result, summary, _ = _track(take, _config(args.particles, args.iterations, S, seed), endpoints[:P])
                rows.append({"take": name, "swarms": S, "processes": P, "seed": seed, "frames": len(result.frames),
                             "error_mm": float(np.mean(result.errors)), "error_std_mm": float(np.std(result.errors)),
                             "frames_with_missing_worker": summary["frames_with_missing_worker"]})
                print(f"  {name} S={S} P={P} seed {seed}: {rows[-1]['error_mm']:.1f} mm", flush=True)
    return rows


def run_kill(takes, pool, args) -> list[dict]:
    """Per take, seed and exchange mode: the run without the kill, then with it. In
    "lockstep" mode a run does not depend on timing, so the difference is the kill's alone;
    in "async" mode (the default, as in the paper) it also holds the run-to-run spread."""
    from swarmcap.net.local import start_worker

    rows = []
    for name, take, seed, mode in [(n, t, s, m) for m in args.kill_modes for n, t in takes.items()
                                   for s in range(args.kill_seeds)]:
        T = take.frame_count
        config = _config(args.particles, args.iterations, 6, seed)
        cluster = replace(CLUSTER, lockstep=(mode == "lockstep"))
        endpoints = [w.control for w in pool.workers[:3]]
        ref, _, _ = _track(take, config, endpoints, cluster=cluster)
        victim = pool.workers[2]
        port = victim.control.rsplit(":", 1)[1]
        state = {}

        def on_frame(est, snapshot):
            if est.frame == T // 2:
                # it takes its share of the next frame and dies before it has shared anything: the
                # worst case (stopped first, so that what the others saw of it does not depend on timing)
                os.kill(victim.process.pid, signal.SIGSTOP)
                threading.Timer(0.1, victim.process.kill).start()
            if est.frame == 3 * T // 4:
                victim.process.wait()
                state["new"] = start_worker(threads=args.threads, bind=f"tcp://127.0.0.1:{port}",
                                            args=["--publish", "tcp://127.0.0.1:0"])

        try:
            result, summary, reports = _track(take, config, endpoints, on_frame, cluster=cluster)
        finally:
            if "new" in state:
                pool.workers[2] = state["new"]
        rows.append({"take": name, "seed": seed, "mode": mode, "frames": T, "frames_tracked": len(result.frames),
                     "error_mm_no_kill": float(np.mean(ref.errors)), "error_mm_kill": float(np.mean(result.errors)),
                     "difference_mm": float(np.mean(result.errors) - np.mean(ref.errors)),
                     "frames_with_missing_worker": summary["frames_with_missing_worker"],
                     "frames_resent": summary["frames_resent"],
                     "workers_lost": summary["workers_lost"], "rejoins": summary["rejoins"],
                     "answered_last_frame": len(reports[-1].answered)})
        r = rows[-1]
        print(f"  {name} seed {seed} {mode}: {r['frames_tracked']}/{T} frames, {r['error_mm_kill']:.1f} mm with the kill, "
              f"{r['error_mm_no_kill']:.1f} without", flush=True)
    return rows


# ---------------------------------------------------------------- cost model
def fit_model(speed: list[dict], ping: dict | None, sizes: dict | None, particles: int, iterations: int,
              cores: int) -> dict:
    """Least-squares fits (see ``formula``) and predictions for more nodes (see ``assumptions``).

    a, b: per iteration, fixed and per particle, from the in-process rows (one swarm of N on
    one thread); w0, c: a worker's extra per frame and per extra sub-swarm and iteration, from
    the one-worker rows; mu: per best handled, from the workers' exchange counters."""
    K1 = _config(particles, iterations, 1).swarm_config().iterations_run + 1     # fitness calls per frame
    base = [r for r in speed if r["mode"] == "in-process" and r["optimisation_ms"]["median"] is not None]
    one = [r for r in speed if r["mode"] == "workers" and r["processes"] == 1
           and r["busiest_worker_ms"]["median"] is not None]
    if len({r["particles"] for r in base}) < 2 or len(one) < 2:
        return {"error": "need in-process rows of two particle counts and two one-worker rows"}
    A = np.array([[K1, K1 * r["particles"]] for r in base], float)
    y = np.array([r["optimisation_ms"]["median"] for r in base])
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    rest = np.array([r["busiest_worker_ms"]["median"] - K1 * (a + b * r["particles_per_process"]) for r in one])
    B = np.array([[1.0, K1 * (r["swarms_per_process"] - 1)] for r in one])
    (w0, c), *_ = np.linalg.lstsq(B, rest, rcond=None)
    workers = [r for r in speed if r["mode"] == "workers"]
    obs = float(np.median([r["observation_ms"]["median"] for r in workers]))
    decode = float(np.median([r["decode_ms"]["median"] for r in workers]))
    mu = float(np.median([r["exchange_us_per_message"] for r in workers if r["exchange_us_per_message"]])) * 1e-3
    loop = float(np.median([r["optimisation_ms"]["median"] - r["busiest_worker_ms"]["median"] for r in workers])) \
        - decode
    obs_bytes = sizes["observation_uncompressed"] if sizes else None
    zlib_bytes = sizes["observation_zlib"] if sizes else None
    # deflating once on the coordinator and inflating on each node, instead of plain copies
    zlib_extra = (sizes["ms"]["encode_zlib"] - sizes["ms"]["encode_none"] + sizes["ms"]["decode_zlib"]
                  - sizes["ms"]["decode_none"]) if sizes and "ms" in sizes else 0.0
    preds = []
    for W in (1, 2, 4, 8, 16, 64):
        for S in sorted({W, max(W, 8)}):
            n_w, s_w = int(np.ceil(particles / W)), int(np.ceil(S / W))
            opt = K1 * (a + b * n_w) + w0 + K1 * c * (s_w - 1) + K1 * mu * (S - s_w)
            for name, B_, extra in (("uncompressed", obs_bytes, 0.0), ("zlib", zlib_bytes, zlib_extra)):
                if B_ is None:
                    continue
                send = W * B_ / GIGE_BYTES_PER_S * 1e3
                total = obs + send + 2 * LINK_LATENCY_S * 1e3 + decode + loop + opt + extra
                preds.append({"nodes": W, "swarms": S, "particles_per_node": n_w, "observation": name,
                              "send_ms": send, "optimise_ms": opt, "total_ms": total, "fps": 1e3 / total})
    return {
        "fit": {"a_ms_per_iteration": a, "b_ms_per_particle_iteration": b, "w0_ms_per_frame": w0,
                "c_ms_per_swarm_iteration": c, "exchange_ms_per_message": mu,
                "residual_base_ms": (y - A @ np.array([a, b])).tolist(),
                "residual_workers_ms": (rest - B @ np.array([w0, c])).tolist(),
                "observation_ms": obs, "decode_ms": decode, "loopback_overhead_ms": loop,
                "exchange_latency_ms": ping["latency_ms"]["median"] if ping else None},
        "formula": "T(W) = t_obs + W * B / bandwidth + 2 * latency + t_decode + t_loop + (K+1) * (a + b * ceil(N/W)) "
                   "+ w0 + (K+1) * c * (ceil(S/W) - 1) + (K+1) * mu * (S - ceil(S/W))",
        "assumptions": [
            f"each node runs one worker with one PoCL thread on a core of its own, as fast as one core of this "
            f"machine ({cores} cores; other sessions loaded it, see the metadata's load averages)",
            "the coordinator computes the observation once (t_obs, measured here) and sends it to every node "
            "in turn over one 1 GigE link (117 MB/s payload), so sending grows with the number of nodes; "
            "zlib adds its measured deflate (once) and inflate (on each node, in parallel) times",
            f"one-way link latency {LINK_LATENCY_S * 1e6:.0f} us; loopback costs (t_loop, t_decode) as measured",
            "every sub-swarm publishes its best at every iteration and every node handles every other "
            "sub-swarm's best (mu per message, measured); bests are small (425 bytes), so they cost CPU, "
            "not bandwidth",
            "the asynchronous exchange never waits, so a best's latency costs staleness, not time",
            "a frame waits for its slowest node; the model has no spread between nodes",
            "N = 300 particles split evenly (strong scaling): at 64 nodes a node has 5 particles, which "
            "this model times but which the accuracy figures do not cover",
        ],
        "predictions": preds,
    }


# ---------------------------------------------------------------- main
def _parse_ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m swarmcap.bench.cluster", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated, of {', '.join(PARTS)}")
    p.add_argument("--take", default="cmu_diagonal", help="take of the speed and bytes parts")
    p.add_argument("--takes", default=",".join(TAKES), help="takes of the accuracy and kill parts")
    p.add_argument("--workers", type=int, default=4, help="worker daemons started on loopback")
    p.add_argument("--threads", type=int, default=1, help="PoCL threads per worker (and of the in-process baseline)")
    p.add_argument("--procs", type=_parse_ints, default=[1, 2, 4], help="worker processes of the speed part")
    p.add_argument("--swarms", type=_parse_ints, default=[1, 2, 4, 8], help="sub-swarm counts")
    p.add_argument("--particles", type=int, default=300)
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--frames", type=int, default=12, help="timed frames per block of a speed row")
    p.add_argument("--rounds", type=int, default=3, help="blocks per speed row, interleaved with the other rows")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--pair-frames", type=int, default=40, help="timed frames of the pair part")
    p.add_argument("--seeds", type=int, default=3, help="seeds per accuracy cell")
    p.add_argument("--kill-seeds", type=int, default=2)
    p.add_argument("--kill-modes", type=lambda t: [m for m in t.split(",") if m], default=["async", "lockstep"],
                   help="exchange modes of the kill part: async, lockstep")
    p.add_argument("--cache", default="runs/takes")
    p.add_argument("--json", help="write results here (parts already in the file and not rerun are kept, each with "
                                  "the commit and load of its own run under results.provenance)")
    args = p.parse_args(argv)
    parts = [x.strip() for x in args.parts.split(",") if x.strip()]
    unknown = set(parts) - set(PARTS)
    if unknown:
        p.error(f"unknown parts {sorted(unknown)}; known: {', '.join(PARTS)}")
    # the in-process baseline and every worker run on the same number of threads
    os.environ["POCL_MAX_PTHREAD_COUNT"] = str(args.threads)

    from swarmcap.lab.standard_takes import standard_take
    from swarmcap.net.local import LocalWorkers
    from swarmcap.world.take import load_take

    out = {}
    if args.json and Path(args.json).exists():
        out = json.loads(Path(args.json).read_text()).get("results", {})
    take = load_take(standard_take(args.take, args.cache))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    load_before = os.getloadavg()
    needs_workers = {"speed", "pair", "accuracy", "kill"} & set(parts)
    with LocalWorkers(args.workers if needs_workers else 1, threads=args.threads) as pool:
        endpoints = pool.endpoints
        if "ping" in parts:
            print("ping: a best between two processes", flush=True)
            out["ping"] = run_ping()
        if "bytes" in parts:
            print("bytes per frame", flush=True)
            out["bytes"] = run_bytes(take)
        if "speed" in parts:
            print(f"speed: RAPSO {args.particles}x{args.iterations} on {args.take}, {args.rounds} x {args.frames} "
                  "frames a row", flush=True)
            out["speed"] = run_speed(take, endpoints, args)
        if "pair" in parts:
            print(f"pair: 1 x {args.particles} against 2 x {args.particles // 2}, {args.pair_frames} frames", flush=True)
            out["pair"] = run_pair(take, pool, args)
        takes = {}
        if {"accuracy", "kill"} & set(parts):
            takes = {n: load_take(standard_take(n, args.cache)) for n in args.takes.split(",") if n.strip()}
        if "accuracy" in parts:
            print("accuracy against sub-swarms", flush=True)
            out["accuracy"] = run_accuracy(takes, endpoints, args)
        if "kill" in parts:
            print("kill one of three workers mid-take", flush=True)
            kept = [{"mode": "async", **r} for r in out.get("kill", []) if r.get("mode", "async") not in args.kill_modes]
            out["kill"] = kept + run_kill(takes, pool, args)
    if "model" in parts and out.get("speed"):
        out["model"] = fit_model(out["speed"], out.get("ping"), out.get("bytes"), args.particles, args.iterations,
                                 cores)
    report(out, args)
    if args.json:
        meta = metadata()
        # parts kept from earlier runs keep their own provenance
        provenance = out.setdefault("provenance", {})
        for part in parts:
            provenance[part] = {"commit": meta["commit"], "time": meta["time"], "load_average_before": load_before,
                                "load_average_after": os.getloadavg()}
        meta.update({"threads_per_worker": args.threads, "worker_processes": args.workers, "cores": cores,
                     "take": args.take, "takes": args.takes, "load_average_before": load_before,
                     "load_average_after": os.getloadavg(),
                     "settings": {k: v for k, v in vars(args).items() if k != "json"}})
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"benchmark": "cluster", "metadata": meta, "results": out}, indent=2,
                                   default=float) + "\n")
    return 0


def report(out: dict, args) -> None:
    if out.get("speed"):
        rows = [{"mode": r["mode"], "P": r["processes"], "S": r["swarms"], "n": r["particles_per_process"],
                 "total": r["total_ms"]["median"], "q1": r["total_ms"]["q1"], "q3": r["total_ms"]["q3"],
                 "obs": r["observation_ms"]["median"], "opt": r["optimisation_ms"]["median"],
                 "busiest": (r.get("busiest_worker_ms") or {}).get("median"),
                 "ex": (r.get("exchange_ms_per_iteration") or {}).get("median"),
                 "age": float(np.median(r["age_at_use_ms_median_per_worker"]))
                 if r.get("age_at_use_ms_median_per_worker") else None} for r in out["speed"]]
        print_table(rows, [("mode", "mode", "s"), ("P", "processes", "d"), ("S", "sub-swarms", "d"),
                           ("n", "particles/process", "d"), ("total", "ms/frame", ".1f"), ("q1", "q1", ".1f"),
                           ("q3", "q3", ".1f"), ("obs", "observation", ".1f"), ("opt", "optimisation", ".1f"),
                           ("busiest", "busiest worker", ".1f"), ("ex", "exchange ms/it", ".3f"),
                           ("age", "best age at use ms", ".2f")])
    if out.get("pair"):
        pr = out["pair"]
        print(f"\n{pr['what']}: {pr['one_worker_ms']['median']:.1f} against {pr['two_workers_ms']['median']:.1f} ms/frame "
              f"(median ratio {pr['ratio_two_over_one']['median']:.2f}; two faster in {pr['two_faster_frames']} of "
              f"{pr['frames']} frames); CPU per frame {pr['one_worker_cpu_ms']:.1f} ms for the one, "
              f"{' and '.join(f'{c:.1f}' for c in pr['two_workers_cpu_ms'])} ms for the two")
    if out.get("ping"):
        lat = out["ping"]["latency_ms"]
        print(f"\nexchange latency (transport, loopback): median {lat['median']:.3f} ms, "
              f"q1 {lat['q1']:.3f}, q3 {lat['q3']:.3f}, p90 {out['ping']['p90_ms']:.3f} over {lat['n']} bests")
    if out.get("bytes"):
        b = out["bytes"]
        print(f"\nbytes per frame and worker at {b['resolution']}: observation {b['observation_uncompressed']:,.0f} "
              f"(zlib {b['observation_zlib']:,.0f}; float32 arrays would be {b['observation_float32']:,.0f}); "
              f"images as PNG {b['images_png']:,.0f}; a best {b['best_message']}")
        print("ms: " + ", ".join(f"{k} {v:.1f}" for k, v in b["ms"].items()))
    if out.get("accuracy"):
        acc = out["accuracy"]
        cells = {}
        for r in acc:
            cells.setdefault((r["swarms"], r["processes"]), {}).setdefault(r["take"], []).append(r["error_mm"])
        rows = []
        for (S, P), by_take in sorted(cells.items()):
            row = {"S": S, "P": P}
            for t, v in by_take.items():
                row[t] = float(np.mean(v))
            row["mean"] = float(np.mean([np.mean(v) for v in by_take.values()]))
            rows.append(row)
        takes = sorted({r["take"] for r in acc}, key=lambda t: TAKES.index(t) if t in TAKES else 99)
        print()
        print_table(rows, [("S", "sub-swarms", "d"), ("P", "processes", "d")] + [(t, t, ".1f") for t in takes]
                    + [("mean", "mean", ".1f")])
    if out.get("kill"):
        print()
        print_table(out["kill"], [("take", "take", "s"), ("seed", "seed", "d"), ("mode", "exchange", "s"),
                                  ("frames_tracked", "frames", "d"),
                                  ("error_mm_no_kill", "no kill mm", ".1f"), ("error_mm_kill", "kill mm", ".1f"),
                                  ("difference_mm", "difference", "+.1f"),
                                  ("frames_with_missing_worker", "frames missing a worker", "d"),
                                  ("frames_resent", "frames sent again", "d"), ("rejoins", "rejoins", "d")])
        for mode in sorted({r.get("mode", "async") for r in out["kill"]}):
            d = np.array([r["difference_mm"] for r in out["kill"] if r.get("mode", "async") == mode])
            lost = sum(r["frames"] - r["frames_tracked"] for r in out["kill"] if r.get("mode", "async") == mode)
            print(f"{mode}: {len(d)} runs, frames lost {lost}, difference mean {d.mean():+.1f} mm, "
                  f"largest |difference| {np.abs(d).max():.1f} mm")
    if out.get("model") and "predictions" in out["model"]:
        m = out["model"]["fit"]
        print(f"\ncost model: a = {m['a_ms_per_iteration']:.3f} ms/iteration, b = {m['b_ms_per_particle_iteration'] * 1e3:.2f} "
              f"us per particle-iteration, w0 = {m['w0_ms_per_frame']:.1f} ms per frame on a worker, "
              f"c = {m['c_ms_per_swarm_iteration']:.3f} ms per extra swarm-iteration, "
              f"mu = {m['exchange_ms_per_message'] * 1e3:.1f} us per best handled")
        print_table(out["model"]["predictions"], [("nodes", "nodes", "d"), ("swarms", "sub-swarms", "d"),
                                                   ("particles_per_node", "particles/node", "d"),
                                                   ("observation", "observation", "s"), ("send_ms", "send ms", ".1f"),
                                                   ("optimise_ms", "optimise ms", ".1f"),
                                                   ("total_ms", "ms/frame", ".1f"), ("fps", "fps", ".1f")])


if __name__ == "__main__":
    sys.exit(main())
