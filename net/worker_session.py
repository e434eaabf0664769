"""One session on a worker: its settings, checked against the worker's limits, the
observation pipeline (for ``send = "images"``), the fitness and the optimisers.

The header fields are checked by ``swarmcap.net.protocol.SessionRequest``, the settings
tables and the rig by ``swarmcap.net.compact``; anything wrong raises ``ProtocolError``
naming the field, and the session is refused.
"""
from __future__ import annotations

import json

from . import compact
from .protocol import MAX_HEADER_BYTES, Message, ProtocolError, SessionRequest
from .worker_limits import check_limits


class WorkerSession:
    """What the compute thread keeps of a session: settings, observation pipeline, optimisers.

    msg: the ``session`` message (checked by ``SessionRequest`` and ``compact``); daemon:
    the ``WorkerDaemon`` (its limits, and the fitness kept from the previous session)."""

    def __init__(self, msg: Message, daemon):
        from swarmcap.fitness.host import FitnessConfig
        from swarmcap.swarm import SwarmConfig
        from swarmcap.world.pose import LAYOUT

        req = SessionRequest.parse(msg.header)
        h = msg.header
        self.id = msg.session
        self.swarm = compact.dataclass_from(SwarmConfig, h.get("swarm"), "swarm settings")
        self.fitness_config = compact.dataclass_from(FitnessConfig, h.get("fitness"), "fitness settings")
        self.scale, self.seed, self.sigma, self.send = req.scale, req.seed, req.sigma, req.send
        self.window, self.lockstep, self.lockstep_wait_s = req.window, req.lockstep, req.lockstep_wait_s
        self.cameras = compact.cameras_from(h)
        self.body = compact.body_from(h)
        if self.swarm.swarms > self.swarm.particles:
            raise ProtocolError("swarm.swarms exceeds swarm.particles")
        check_limits(self, daemon.config)
        self.rig_key = json.dumps([h["cameras"], h["body"], compact.dataclass_fields(self.fitness_config)],
                                  sort_keys=True)
        self.fitness, self.reused = daemon.fitness_for(self)
        self.preprocessor = None
        if self.send == "images":
            from swarmcap.vision.preprocess import PreprocessConfig, Preprocessor

            pre = compact.dataclass_from(PreprocessConfig, h.get("preprocess"), "preprocess settings")
            if pre.threads > daemon.config.max_threads:
                raise ProtocolError(f"preprocess.threads = {pre.threads} exceeds this worker's limit of "
                                    f"{daemon.config.max_threads} (swarmcap worker --max-threads)", "limits")
            plates = None
            if msg.buffers:
                plates = [compact.decode_png(b, c.size, f"background of {c.name}")
                          for b, c in zip(msg.buffers, self.cameras)]
                if len(plates) != len(self.cameras):
                    raise ProtocolError(f"{len(msg.buffers)} backgrounds for {len(self.cameras)} cameras")
            self.preprocessor = Preprocessor(self.cameras, scale=self.scale, backgrounds=plates, config=pre)
        self.sizes = _split(self.swarm.particles, self.swarm.swarms)
        self.periodic = LAYOUT.periodic
        self.optimisers: dict[tuple[int, ...], object] = {}
        self.frames = 0

    def optimiser(self, ids: tuple[int, ...], exchange):
        """The SubSwarms of ``ids`` (made once per id set; their sizes are the session's split)."""
        from swarmcap.swarm import SubSwarms
        from swarmcap.world.pose import LAYOUT

        opt = self.optimisers.get(ids)
        if opt is None:
            sizes = [self.sizes[i] for i in ids]
            cfg = self.swarm.with_(particles=sum(sizes), swarms=len(ids))
            opt = SubSwarms(cfg, len(ids), exchange, dim=LAYOUT.size, lower=LAYOUT.lower, upper=LAYOUT.upper,
                            periodic=self.periodic, swarm_ids=list(ids))
            if opt.sizes != sizes:
                raise RuntimeError(f"sub-swarm sizes {opt.sizes} differ from the session's split {sizes}")
            self.optimisers[ids] = opt
        return opt

    def frame_bytes(self) -> int:
        """The largest frame message of this session: header, centre pose, and the
        observation (silhouette bits and edge distances, deflated at worst a little larger)
        or the views as PNG (with masks)."""
        pixels = [c.size[0] * c.size[1] for c in self.cameras.scaled(self.scale)] if self.send == "observation" \
            else [c.size[0] * c.size[1] for c in self.cameras]
        if self.send == "observation":
            data = sum(p + p // 8 + 64 for p in pixels)
        else:
            data = 2 * sum(4 * p + 65536 for p in pixels)
        return int(MAX_HEADER_BYTES + 8 * len(self.sigma) + data * 1.01 + 65536)

    def close(self) -> None:
        if self.preprocessor is not None:
            self.preprocessor.close()


def _split(total: int, count: int) -> list[int]:
    from swarmcap.swarm.subswarms import split_particles

    return split_particles(total, count)
