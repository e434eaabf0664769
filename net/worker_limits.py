"""A worker's settings and the limits it sets to what a session may ask of it.

``WorkerConfig`` is ``data/worker.toml`` (a TOML file's ``[worker]`` table merged over it,
then the command line). A session whose settings exceed a limit (``max_particles``,
``max_iterations``, ``max_cameras``, ``max_camera_width`` / ``max_camera_height``,
``max_threads``) is refused with an answer naming the field and the option that sets
the limit (``check_limits``); the largest message part the control socket accepts follows
from them (``largest_part``).
"""
from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from swarmcap.world.settings import check_keys, field_names

from .protocol import MAX_HEADER_BYTES, ProtocolError
from .security import endpoint_host

WORKER_DEFAULTS = tomllib.loads(resources.files("swarmcap").joinpath("data/worker.toml").read_text())["worker"]

#: the highest value each session limit may be set to
LIMIT_CEILINGS = {"max_particles": 1_000_000, "max_iterations": 100_000, "max_cameras": 64,
                  "max_camera_width": 16384, "max_camera_height": 16384, "max_threads": 256}

#: the option that sets each limit
LIMIT_OPTIONS = {name: "--" + name.replace("_", "-") for name in LIMIT_CEILINGS}


def check_limits(session, config: "WorkerConfig") -> None:
    """Refuse (``ProtocolError`` naming the field) a session (a ``WorkerSession``: its swarm,
    fitness settings and cameras) whose sizes exceed ``config``'s limits."""
    def over(field: str, value, limit_name: str) -> None:
        limit = getattr(config, limit_name)
        if value > limit:
            raise ProtocolError(f"{field} = {value} exceeds this worker's limit of {limit} "
                                f"(swarmcap worker {LIMIT_OPTIONS[limit_name]})", "limits")

    over("swarm.particles", session.swarm.particles, "max_particles")
    over("swarm.iterations", session.swarm.iterations, "max_iterations")
    over("cameras", len(session.cameras), "max_cameras")
    for c in session.cameras:
        over(f"camera {c.name!r} size[0] (width)", c.size[0], "max_camera_width")
        over(f"camera {c.name!r} size[1] (height)", c.size[1], "max_camera_height")
    over("fitness.band_rows", session.fitness_config.band_rows, "max_camera_height")


@dataclass(frozen=True)
class WorkerConfig:
    """Settings of the daemon (``data/worker.toml``); see ``swarmcap worker --help``."""

    bind: str = WORKER_DEFAULTS["bind"]
    publish: str | None = WORKER_DEFAULTS.get("publish")
    advertise: str | None = WORKER_DEFAULTS.get("advertise")
    key: str | None = WORKER_DEFAULTS.get("key")
    allow: str | None = WORKER_DEFAULTS.get("allow")
    device: str | None = WORKER_DEFAULTS.get("device")
    insecure: bool = WORKER_DEFAULTS["insecure"]
    max_message_mb: float = WORKER_DEFAULTS["max_message_mb"]
    sessions: int = WORKER_DEFAULTS["sessions"]
    max_particles: int = WORKER_DEFAULTS["max_particles"]
    max_iterations: int = WORKER_DEFAULTS["max_iterations"]
    max_cameras: int = WORKER_DEFAULTS["max_cameras"]
    max_camera_width: int = WORKER_DEFAULTS["max_camera_width"]
    max_camera_height: int = WORKER_DEFAULTS["max_camera_height"]
    max_threads: int = WORKER_DEFAULTS["max_threads"]

    def __post_init__(self) -> None:
        endpoint_host(self.bind)
        if self.publish is not None:
            endpoint_host(self.publish)
        if not self.max_message_mb > 0:
            raise ValueError(f"max_message_mb must be > 0, got {self.max_message_mb}")
        if self.sessions < 0:
            raise ValueError(f"sessions must be >= 0, got {self.sessions}")
        for name, high in LIMIT_CEILINGS.items():
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= high):
                raise ValueError(f"{name} must be an integer in [1, {high}], got {v!r}")

    def largest_part(self) -> int:
        """Bytes of the largest message part a session within these limits sends: a header,
        a frame's edge distances of every view (deflated at worst a little larger), or one
        view as PNG (3 bytes a pixel, a filter byte a row, chunk overheads)."""
        pixels = self.max_camera_width * self.max_camera_height
        observation = self.max_cameras * pixels
        png = 3 * pixels + self.max_camera_height
        return int(max(MAX_HEADER_BYTES, max(observation, png) * 1.01 + 65536))

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> "WorkerConfig":
        """Defaults with a TOML file's ``[worker]`` table merged over them."""
        if path is None:
            return cls()
        try:
            data = tomllib.loads(Path(path).read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{path}: cannot read worker settings: {exc}") from None
        table = data.get("worker", {})
        try:
            check_keys(data, {"worker"}, "tables")
            check_keys(table, field_names(cls), "[worker] keys")
            return replace(cls(), **table)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None

    def with_(self, **changes) -> "WorkerConfig":
        return replace(self, **changes)
