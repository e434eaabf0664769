"""bench.live: glass-to-pose latency, the frame rate held and the frames dropped by
``swarmcap live`` on a lab take served as four live MJPEG streams at 25 fps, beside the
same take tracked from files in the same run.

    python -m swarmcap.bench.live --json bench/results/live.json

The take (CMU 02_01 diagonal, 480x270 JPEG views) is served by
``python -m swarmcap.lab.serve_take`` in a process of its own (as cameras are outside
the tracker's process): its empty-scene plates for ``--lead-in`` seconds, then the take,
forwards then backwards (so the motion has no jump), every camera on one clock. ``swarmcap live`` learns the plates from its first
``--plate-seconds``, finds the person when they appear and tracks for ``--seconds``, once
per ``--evidence`` setting. Latency is from the capture time of a group's oldest frame
(when it came out of its reader) to the pose sent; the frame rate held is tracked frames
per second; dropped counts frames delivered and never tracked. The joint error is
measured against the take's ground truth at the frame each group showed (the server's
clock and the tracker's are the same ``CLOCK_MONOTONIC``). Files: the same take and
settings through ``track_take`` (its start joints, frames read ahead in threads), all
frames once; its wall time per frame is the rate it could hold.

Settings: the tracker's defaults but ``--particles`` x ``--iterations`` and no limb-swap
check (``[recovery] swaps = []``), sized for 25 fps on two cores; they were chosen
for speed on this take, not for accuracy.

``--recording DIR`` serves a real recording instead (a Pose2Sim folder with its markerless
reference TRC): the frames its reference covers, at 1 / ``--scale`` of
their size as a camera's substream would be, at the recording's frame rate. It has no
empty scene, so the plates are learned with the person in them (the hull and model passes
cut them out) and the person is found by the landmarks. Errors are over the 12 limb joints against
the reference, as ``bench.real`` scores them; the files rows start from nothing, as
``swarmcap track`` does: every frame, then every N-th frame of the served sequence, N the
input rate over the rate the live session held (what live tracking saw).

    python -m swarmcap.bench.live --recording engine/data/pose2sim_balancing --evidence all \
        --json bench/results/live_real.json
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from .common import code_digest, metadata, print_table, write_json


def _config(args, evidence: str):
    """The bench's settings (``--particles`` x ``--iterations``, no swap check over
    ``--config``), or with ``--live-defaults`` those of ``swarmcap live`` itself."""
    if args.live_defaults:
        from swarmcap.app.live_cmd import load_settings

        config, _ = load_settings(args.config)
        return config.with_(evidence=replace(config.evidence, kind=evidence))
    from swarmcap.track.config import TrackerConfig

    config = TrackerConfig.load(args.config)
    config = config.with_(particles=args.particles, iterations=args.iterations,
                          recovery=replace(config.recovery, swaps=()),
                          evidence=replace(config.evidence, kind=evidence))
    return config


def _errors(take, frames: np.ndarray, joints: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Mean joint error per frame (mm): against the take's ground truth, or over the limb
    joints against ``reference (T, 15, 3)`` at ``frames``."""
    from swarmcap.evaluate.metrics import limb_errors
    from swarmcap.runs.whole_take import ground_truth_errors

    if reference is None:
        return ground_truth_errors(take, frames, joints)
    frames = np.asarray(frames, int)
    return np.nanmean(limb_errors(joints, reference[frames]), axis=1)


def _stat(x, q):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if len(x) else None


def from_files(take, config, frames: int | None = None, reference: np.ndarray | None = None) -> dict:
    from swarmcap.runs.whole_take import track_take

    r = track_take(take, config, frames=frames, pipeline=True)
    wall = r.wall_ms[1:]               # the first frame's includes the start
    errors = r.errors if reference is None else _errors(take, r.frames, r.joints, reference)
    return {"mode": "files", "evidence": config.evidence.kind, "frames": int(len(r.frames)),
            "wall_ms_median": _stat(wall, 50), "wall_ms_p95": _stat(wall, 95),
            "fps_possible": 1000.0 / _stat(wall, 50),
            "error_mm_mean": float(np.nanmean(errors)) if errors is not None else None,
            "error_mm_median": _stat(errors, 50) if errors is not None else None}


def from_files_every(take, config, reference: np.ndarray, every: int, ticks: int) -> dict:
    """The recording tracked from files as the live session saw it: every ``every``-th of
    ``ticks`` frames of the served sequence (its reference's frames, forwards then
    backwards), from nothing."""
    from swarmcap.lab.played_take import frame_shown
    from swarmcap.live.start import window_take
    from swarmcap.runs.whole_take import track_take

    shown = np.array([frame_shown(k, len(reference), True) for k in range(0, ticks, every)])
    with tempfile.TemporaryDirectory() as tmp:
        sub = window_take(take.cameras, [take.images(int(f), scale=config.scale) for f in shown], config.scale,
                          take.fps / every, Path(tmp) / "every")
        r = track_take(sub, config, pipeline=True)
    errors = _errors(take, shown, r.joints, reference)
    return {"mode": "files", "evidence": config.evidence.kind, "frames": int(len(r.frames)), "every": every,
            "wall_ms_median": _stat(r.wall_ms[1:], 50), "wall_ms_p95": _stat(r.wall_ms[1:], 95),
            "fps_possible": 1000.0 / _stat(r.wall_ms[1:], 50),
            "error_mm_mean": float(np.nanmean(errors)), "error_mm_median": _stat(errors, 50)}


def live(take, config, args, reference: np.ndarray | None = None) -> dict:
    from swarmcap.live.config import LiveConfig
    from swarmcap.live.session import LiveSession
    from swarmcap.runs.whole_take import take_body

    served = ["--lead-in", str(args.lead_in)]
    if reference is not None:          # a recording: its reference's frames, no empty scene, a substream
        served = ["--frames", str(len(reference)), "--scale", f"{1.0 / args.scale:g}"]
    server = subprocess.Popen([sys.executable, "-m", "swarmcap.lab.serve_take", str(take.path), *served,
                               "--bounce", *(["--rtsp"] if args.protocol == "rtsp" else [])],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    hello = json.loads(server.stdout.readline())
    got = []
    try:
        cfg = LiveConfig(fps=hello["fps"], plate_seconds=args.plate_seconds, http_port=-1, view_fps=0.0)
        with tempfile.TemporaryDirectory() as out:
            session = LiveSession(take.cameras, hello["urls"], config, cfg, Path(out) / "run",
                                  body=take_body(take) if reference is None else None,
                                  on_estimate=lambda est, info: got.append((est, info)), record_views=False)
            figures = session.run(duration_s=args.seconds)
    finally:
        server.stdin.close()
        server.wait(10)
    ticks = np.array([round((info["captured"] - hello["t0"]) * hello["fps"]) for _, info in got])
    from swarmcap.lab.mjpeg_server import frame_shown

    joints = np.array([est.joints for est, _ in got])

    def errors_sent_before(lag: int) -> np.ndarray:
        """Errors against the frames the server sent ``lag`` ticks before each group arrived."""
        shown = np.array([-1 if t - lag < hello["lead_in_ticks"]
                          else frame_shown(t - lag - hello["lead_in_ticks"], hello["frames"], True) for t in ticks])
        ok = shown >= 0
        return _errors(take, shown[ok], joints[ok], reference) if ok.any() else np.array([])

    err = errors_sent_before(0)
    # the transport's delay (network, decoder) hides from the capture times: the lag whose
    # frames the poses fit best is it, in frames
    by_lag = {lag: float(np.nanmean(e)) for lag in range(4) if len(e := errors_sent_before(lag))}
    lat = figures["latency_ms"]
    start = [e for e in figures["events"] if e["message"].startswith("started in")]
    return {"mode": "live", "evidence": config.evidence.kind, "frames": figures["frames_tracked"],
            "seconds": figures["tracking_s"], "fps_in": hello["fps"], "fps_held": figures["fps_held"],
            "latency_ms_median": lat["median"], "latency_ms_p95": lat["p95"], "latency_ms_max": lat["max"],
            "step_ms_median": figures["step_ms"]["median"], "step_ms_p95": figures["step_ms"]["p95"],
            "frames_delivered": figures["frames_delivered"], "frames_dropped": figures["frames_dropped"],
            "dropped_pct": figures["dropped_pct"], "group_spread_ms_median": figures["group_spread_ms"]["median"],
            "missing_from_groups": figures.get("missing_from_groups"),
            "error_mm_mean": float(np.nanmean(err)) if len(err) else None,
            "error_mm_median": _stat(err, 50) if len(err) else None,
            "error_mm_by_transport_lag": by_lag,
            "transport_lag_frames": min(by_lag, key=by_lag.get) if by_lag else None,
            "start": start[0]["message"] if start else None,
            "targets_met": bool(figures["fps_held"] and figures["fps_held"] >= 0.95 * hello["fps"]
                                and figures["dropped_pct"] <= 5.0 and lat["median"] is not None
                                and lat["median"] <= 80.0 and lat["p95"] <= 150.0)}


def _recording(folder: str):
    """The recording and its markerless reference ``(T, 15, 3)`` mm (its ``reference*.trc``)."""
    from swarmcap.mocap.keypoints import read_keypoints
    from swarmcap.world.take import load_take

    take = load_take(folder)
    trcs = sorted(Path(folder).glob("reference*.trc"))
    if not trcs:
        raise SystemExit(f"{folder}: no reference*.trc to score against")
    return take, read_keypoints(trcs[0], take.cameras).as_model_joints()


def main(argv: list[str] | None = None) -> int:
    from swarmcap.lab.standard_takes import standard_take
    from swarmcap.world.take import load_take

    p = argparse.ArgumentParser(prog="python -m swarmcap.bench.live", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--take", default="cmu_diagonal")
    p.add_argument("--recording", help="a real recording's folder (Pose2Sim, with its reference TRC) instead of "
                   "a lab take")
    p.add_argument("--scale", type=int, default=4, help="with --recording: work on (and serve) 1/N of its size")
    p.add_argument("--evidence", default="background,all", help="comma-separated --evidence settings")
    p.add_argument("--particles", type=int, default=150)
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--config", help="TOML of tracker settings under the above")
    p.add_argument("--seconds", type=float, default=20.0, help="seconds of live tracking per setting")
    p.add_argument("--plate-seconds", type=float, default=3.0, dest="plate_seconds")
    p.add_argument("--lead-in", type=float, default=4.0, dest="lead_in",
                   help="seconds of empty scene before the person (covers the plates' seconds)")
    p.add_argument("--protocol", choices=("mjpeg", "rtsp"), default="mjpeg",
                   help="the streams: HTTP MJPEG, or RTSP (H.264 over RTP, as IP cameras send)")
    p.add_argument("--live-defaults", action="store_true", dest="live_defaults",
                   help="the settings of `swarmcap live` (data/live.toml under --config) instead of the bench's")
    p.add_argument("--render-scale", type=float, default=0.25, dest="render_scale",
                   help="size of the lab take's views (0.25: 480x270; 1: 1920x1080, served as they are)")
    p.add_argument("--cache", default="runs/takes")
    p.add_argument("--json")
    args = p.parse_args(argv)
    reference = None
    if args.recording:
        take, reference = _recording(args.recording)
        name = Path(args.recording).name
    else:
        take = load_take(standard_take(args.take, args.cache, render_scale=args.render_scale, image_format="jpeg"))
        name = args.take
    load_before = os.getloadavg()[0]
    rows = []
    for evidence in [e.strip() for e in args.evidence.split(",") if e.strip()]:
        config = _config(args, evidence)
        if reference is not None:
            config = config.with_(scale=1.0 / args.scale)
        print(f"{evidence}: live for {args.seconds:g} s", flush=True)
        rows.append({"take": name, "particles": config.particles, "iterations": config.iterations,
                     **live(take, config, args, reference)})
        print(f"{evidence}: from files", flush=True)
        frames = None if reference is None else len(reference)
        rows.append({"take": name, "particles": config.particles, "iterations": config.iterations,
                     **from_files(take, config, frames, reference)})
        held = rows[-2]["fps_held"]
        if reference is not None and held:
            every = max(1, round(take.fps / held))
            print(f"{evidence}: from files, every {every}th frame as live", flush=True)
            rows.append({"take": name, "particles": config.particles, "iterations": config.iterations,
                         **from_files_every(take, config, reference, every, rows[-2]["frames"] * every)})
    print_table(rows, [("mode", "mode", "s"), ("evidence", "evidence", "s"), ("frames", "frames", "d"),
                       ("fps_held", "fps held", ".1f"), ("fps_possible", "fps (files)", ".1f"),
                       ("latency_ms_median", "latency ms", ".0f"), ("latency_ms_p95", "p95", ".0f"),
                       ("dropped_pct", "dropped %", ".1f"), ("error_mm_mean", "error mm", ".1f")])
    if args.json:
        meta = metadata()
        meta.update({"code": code_digest(__file__), "load_before": round(load_before, 2), "protocol": args.protocol,
                     "live_defaults": args.live_defaults, "render_scale": args.render_scale,
                     "recording": args.recording, "scale": 1.0 / args.scale if args.recording else None,
                     "take_frames": take.frame_count, "take_size": list(take.cameras[0].size), "fps": take.fps,
                     "settings": {"particles": rows[0]["particles"], "iterations": rows[0]["iterations"],
                                  "swaps": "live defaults" if args.live_defaults else [],
                                  "plate_seconds": args.plate_seconds, "seconds": args.seconds,
                                  "lead_in_s": args.lead_in}})
        write_json(args.json, rows, meta, "live")
    return 0


if __name__ == "__main__":
    sys.exit(main())
