"""Every table of a settings file in one place: the tracker's and the cluster's.

A settings file (``swarmcap track --config X.toml``, merged over ``data/tracker.toml``)
holds the tables of the stages that own them: ``[tracker]``, ``[sigma]``, ``[fitness]``,
``[evidence]`` ... are ``swarmcap.track.config.TrackerConfig``'s, ``[cluster]`` is
``swarmcap.net.cluster_config.ClusterConfig``'s. ``Settings`` reads both from the same
merged tables, so that one call loads a file and an unknown key in any table is an error
naming the file. ``TrackerConfig.load`` alone reads the tracker's tables and accepts the
``[cluster]`` table, leaving it to this module.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Mapping

from ..track.config import TrackerConfig, read_settings_file
from .cluster_config import ClusterConfig


@dataclass(frozen=True)
class Settings:
    """A settings file's tables over the defaults: ``tracker`` (``TrackerConfig``) and
    ``cluster`` (``ClusterConfig``, for a coordinator of worker daemons)."""

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)

    @classmethod
    def from_tables(cls, data: Mapping, source: str = "config") -> "Settings":
        """Settings from TOML tables (each merged over ``data/tracker.toml``'s); ``ValueError``
        naming ``source`` on an unknown table or key or a bad value."""
        tracker = TrackerConfig.from_tables(data, source)
        try:
            cluster = ClusterConfig.from_table(data.get("cluster", {}))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: {exc}") from None
        return cls(tracker=tracker, cluster=cluster)

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> "Settings":
        """The defaults, with a TOML file's tables merged over them (None: the defaults)."""
        if path is None:
            return cls.from_tables({}, "defaults")
        return cls.from_tables(read_settings_file(path), str(path))

    def with_(self, **changes: Any) -> "Settings":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """Every value, table by table, as the settings file names them."""
        return {**self.tracker.to_dict(), "cluster": asdict(self.cluster)}
