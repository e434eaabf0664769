"""The ``swarmcap worker`` daemon: one node's sub-swarms, session after session.

    swarmcap worker --bind tcp://0.0.0.0:5601 --key worker.key_secret --allow allowed/

A coordinator (``swarmcap track --workers ...``, or ``swarmcap.Tracker(...,
remote=swarmcap.net.on_workers([...]))``) connects to ``--bind`` and opens a session:
cameras, body, settings, seed. Then, frame after frame, it sends the observation (or the images), the re-diversification centre
and the ids of the sub-swarms this worker runs for that frame. The worker optimises
them on its own OpenCL fitness, publishing its bests on ``--publish`` (PUB) as it goes
and folding in its peers' bests from their PUB sockets whenever they have arrived,
never waiting for them (unless the session asks for lockstep); at the end of the frame
it answers with its best. A frame sent again (a later attempt, after a peer was lost)
replaces the earlier attempt.

Two threads: the I/O thread owns the control socket (answers hellos, heartbeats both
ways, drops the session of a coordinator that fell silent, queues jobs); the main
thread computes. A frame that is superseded by a newer one before it is done is
abandoned at the next iteration. Kernels, buffers and the OpenCL context are kept from
session to session. SIGTERM (or Ctrl-C) tells the coordinator that this worker leaves,
closes the sockets and exits 0.

Every control message carries the session id; messages of another session, of another
pose layout, oversized, malformed or of another protocol version are dropped and
counted (``status`` reports the counters), never unpickled.

Limits (``WorkerConfig``, each settable on the command line): a session whose settings
exceed one (``max_particles``, ``max_iterations``, ``max_cameras``, ``max_camera_width``
/ ``max_camera_height``, ``max_threads``) is refused with an answer that names the field
and the limit. The largest part of a control message the socket accepts follows from
them (``zmq.MAXMSGSIZE``; a larger one cuts its connection, counted under
``connections_cut``), and a frame larger than the session's own sizes allow is dropped
under ``dropped_oversized``. Any failure inside a session (bad input, ``MemoryError``, an
OpenCL error) ends that session with a ``refused`` answer naming it; the daemon serves on.

The daemon is ``swarmcap.net.worker_daemon`` (its I/O thread ``worker_io``, its jobs
``worker_jobs``, a session ``worker_session``), its settings and limits
``swarmcap.net.worker_limits``; this module is its command line.
"""
from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from dataclasses import fields

import zmq

from .worker_daemon import WorkerDaemon, publish_endpoint
from .worker_limits import LIMIT_CEILINGS, LIMIT_OPTIONS, WORKER_DEFAULTS, WorkerConfig, check_limits

__all__ = ["LIMIT_CEILINGS", "LIMIT_OPTIONS", "WorkerConfig", "WorkerDaemon", "build_parser", "check_limits",
           "config_from_args", "main", "publish_endpoint"]

log = logging.getLogger("swarmcap.net.worker")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarmcap worker", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    # every default is None: a value not given comes from --config, then data/worker.toml
    p.add_argument("--bind", help="control endpoint, e.g. tcp://0.0.0.0:5601 (port 0 or *: any free port)")
    p.add_argument("--publish", help="endpoint of this worker's bests (PUB); default: --bind's host, port + 1")
    p.add_argument("--advertise", help="host name or address by which peers reach --publish")
    p.add_argument("--key", help="this node's CURVE certificate (.key_secret from `swarmcap keys`)")
    p.add_argument("--allow", help="folder of the public .key files of the clients to admit")
    p.add_argument("--insecure", action="store_true", default=None,
                   help="allow plain TCP on a non-loopback address (no keys: anyone who can reach it may use it)")
    p.add_argument("--device", help="OpenCL device: cpu, gpu or a name substring (default: PoCL CPU)")
    p.add_argument("--max-message-mb", type=float, dest="max_message_mb", help="drop larger control messages")
    p.add_argument("--sessions", type=int, help="exit after this many sessions (0: serve until SIGTERM)")
    lim = p.add_argument_group("session limits", "a session that exceeds one is refused, naming the field")
    lim.add_argument("--max-particles", type=int, dest="max_particles",
                     help=f"particles of a session, all sub-swarms together (default {WORKER_DEFAULTS['max_particles']})")
    lim.add_argument("--max-iterations", type=int, dest="max_iterations",
                     help=f"iterations per frame (default {WORKER_DEFAULTS['max_iterations']})")
    lim.add_argument("--max-cameras", type=int, dest="max_cameras",
                     help=f"cameras (views) of a session (default {WORKER_DEFAULTS['max_cameras']})")
    lim.add_argument("--max-camera-width", type=int, dest="max_camera_width",
                     help=f"pixels, full-size width of each camera (default {WORKER_DEFAULTS['max_camera_width']})")
    lim.add_argument("--max-camera-height", type=int, dest="max_camera_height",
                     help=f"pixels, full-size height of each camera (default {WORKER_DEFAULTS['max_camera_height']})")
    lim.add_argument("--max-threads", type=int, dest="max_threads",
                     help="preprocess threads a session (send = images) may ask for "
                          f"(default {WORKER_DEFAULTS['max_threads']})")
    p.add_argument("--config", help="TOML file with a [worker] table (under the command line, over the defaults)")
    p.add_argument("-v", "--verbose", action="store_true", help="log each session")
    return p


def config_from_args(args: argparse.Namespace) -> WorkerConfig:
    """Command line over ``--config`` over ``data/worker.toml``."""
    config = WorkerConfig.load(args.config)
    given = {f.name: getattr(args, f.name) for f in fields(WorkerConfig) if getattr(args, f.name, None) is not None}
    return config.with_(**given)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        daemon = WorkerDaemon(config_from_args(args))
    except (ValueError, OSError, zmq.ZMQError) as exc:
        print(f"swarmcap worker: error: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: daemon.stop())
    # one line for whoever started us (swarmcap track --local-workers reads it)
    print(json.dumps({"listening": daemon.endpoints()}), flush=True)
    daemon.serve()
    log.info("worker stopped after %d sessions", daemon.sessions_served)
    return 0


if __name__ == "__main__":
    sys.exit(main())
