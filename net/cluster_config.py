"""``ClusterConfig``: how a coordinator runs frames on worker daemons, the ``[cluster]``
table of ``data/tracker.toml`` (``swarmcap.net.settings`` reads it with the tracker's
tables from one settings file)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from ..track.config import tracker_defaults
from ..world.settings import check_keys, field_names

SENDS = ("observation", "images")
COMPRESSIONS = ("none", "zlib")

#: ``data/tracker.toml``'s ``[cluster]`` table: the one source of the defaults below.
_CLUSTER = tracker_defaults()["cluster"]


@dataclass(frozen=True)
class ClusterConfig:
    """How a coordinator runs frames on worker daemons (``[cluster]`` of ``data/tracker.toml``).

    deadline_ms: a frame's estimate is the best of the answers that arrived within this
    many ms of sending it (the first answer is always waited for); heartbeat_s: interval
    of heartbeats both ways; timeout_s: silence after which a worker (or, on the
    worker, the coordinator) counts as gone; connect_timeout_s: a worker that has not
    answered (no handshake, no status) this many seconds after the start is reported as
    unusable ("no answer"); one that refuses our key or speaks another protocol is known
    at once; setup_timeout_s: longest wait for a reachable worker to set up a session;
    send: "observation" (compact silhouettes and edge distances, computed once by the
    coordinator) or "images" (PNG; every worker runs the observation
    pipeline); compress: "zlib" deflates the observation; window: frames ahead of a
    worker's current frame whose bests it keeps; max_message_mb: larger messages are
    dropped; lockstep: every exchange waits (up to lockstep_wait_ms) for the bests of
    all other sub-swarms of the same round, so that a run does not depend on timing
    (same seed, same poses) at the price of waiting for the slowest worker; the paper's
    asynchronous sharing is the default.
    """

    deadline_ms: float = _CLUSTER["deadline_ms"]
    heartbeat_s: float = _CLUSTER["heartbeat_s"]
    timeout_s: float = _CLUSTER["timeout_s"]
    connect_timeout_s: float = _CLUSTER["connect_timeout_s"]
    setup_timeout_s: float = _CLUSTER["setup_timeout_s"]
    send: str = _CLUSTER["send"]
    compress: str = _CLUSTER["compress"]
    window: int = _CLUSTER["window"]
    max_message_mb: float = _CLUSTER["max_message_mb"]
    lockstep: bool = _CLUSTER["lockstep"]
    lockstep_wait_ms: float = _CLUSTER["lockstep_wait_ms"]

    def __post_init__(self) -> None:
        if self.send not in SENDS:
            raise ValueError(f"cluster.send must be one of {SENDS}, got {self.send!r}")
        if self.compress not in COMPRESSIONS:
            raise ValueError(f"cluster.compress must be one of {COMPRESSIONS}, got {self.compress!r}")
        if not isinstance(self.lockstep, bool):
            raise ValueError(f"cluster.lockstep must be true or false, got {self.lockstep!r}")
        for name in ("deadline_ms", "heartbeat_s", "timeout_s", "connect_timeout_s", "setup_timeout_s",
                     "max_message_mb", "lockstep_wait_ms"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
                raise ValueError(f"cluster.{name} must be a positive number, got {v!r}")
        if self.timeout_s < 2 * self.heartbeat_s:
            raise ValueError(f"cluster.timeout_s ({self.timeout_s}) must be at least twice heartbeat_s "
                             f"({self.heartbeat_s})")
        if not (isinstance(self.window, int) and 0 <= self.window <= 100):
            raise ValueError(f"cluster.window must be an integer in [0, 100], got {self.window!r}")

    @classmethod
    def from_table(cls, table: Mapping) -> "ClusterConfig":
        """A settings file's ``[cluster]`` table merged over ``data/tracker.toml``'s
        (``ValueError`` on an unknown key or a bad value)."""
        if not isinstance(table, Mapping):
            raise ValueError(f"[cluster] must be a table, got {table!r}")
        merged = {**tracker_defaults()["cluster"], **table}
        check_keys(merged, field_names(cls), "[cluster] keys")
        return cls(**merged)
