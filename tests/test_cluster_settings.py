"""The settings of a file in one place: ``swarmcap.net.Settings`` reads the tracker's tables
(``TrackerConfig``) and the cluster's ``[cluster]`` (``ClusterConfig``) from the same
tables merged over ``data/tracker.toml``; ``TrackerConfig`` alone accepts a file with a
``[cluster]`` table and leaves it to the cluster."""
import argparse
from dataclasses import asdict

import pytest

from swarmcap import TrackerConfig
from swarmcap.net import ClusterConfig, Settings
from swarmcap.net.coordinator import on_workers


def _file(tmp_path, text: str):
    path = tmp_path / "my.toml"
    path.write_text(text)
    return path


def test_one_file_sets_the_tracker_and_the_cluster(tmp_path):
    path = _file(tmp_path, "[tracker]\nparticles = 60\n\n[cluster]\ndeadline_ms = 2500.0\nlockstep = true\n")
    settings = Settings.load(path)
    assert settings.tracker.particles == 60 and settings.tracker == TrackerConfig.load(path)
    assert settings.cluster == ClusterConfig(deadline_ms=2500.0, lockstep=True)
    assert settings.cluster.timeout_s == ClusterConfig().timeout_s        # what the file does not name
    d = settings.to_dict()
    assert d["cluster"] == asdict(settings.cluster) and d["particles"] == 60
    assert "cluster" not in TrackerConfig.load(path).to_dict()


def test_the_tracker_accepts_a_cluster_table_and_leaves_it_be(tmp_path):
    # accepted as before the [cluster] table moved to swarmcap.net (its values are not the tracker's)
    assert TrackerConfig.from_tables({"cluster": {"deadline_ms": 10.0}}) == TrackerConfig()
    assert not hasattr(TrackerConfig(), "cluster")
    with pytest.raises(ValueError, match=r"unknown tables \['clusters'\]"):
        TrackerConfig.from_tables({"clusters": {}})


@pytest.mark.parametrize("text, message", [
    ("[cluster]\ndeadline = 5.0\n", r"my.toml: unknown \[cluster\] keys \['deadline'\]"),
    ("[cluster]\nsend = \"video\"\n", r"my.toml: cluster.send must be one of"),
    ("[cluster]\ntimeout_s = 0.5\nheartbeat_s = 0.5\n", r"my.toml: cluster.timeout_s \(0.5\) must be at least twice"),
    ("cluster = 3\n", r"my.toml: \[cluster\] must be a table"),
    ("[tracker]\nparticle = 3\n", r"my.toml: unknown \[tracker\] keys \['particle'\]"),
])
def test_a_bad_cluster_or_tracker_value_names_the_file(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        Settings.load(_file(tmp_path, text))


def test_the_coordinator_gets_the_cluster_settings_from_the_worker_set():
    assert on_workers(["tcp://127.0.0.1:5601"]).cluster == ClusterConfig()
    mine = ClusterConfig(deadline_ms=20.0)
    assert on_workers("tcp://127.0.0.1:5601", cluster=mine).cluster is mine


def test_the_track_command_reads_the_cluster_table_under_its_options(tmp_path):
    from swarmcap.app.cli import settings_from_args

    path = _file(tmp_path, "[tracker]\nswarms = 2\n\n[cluster]\ndeadline_ms = 2500.0\nconnect_timeout_s = 5.0\n")
    none = dict(algorithm=None, particles=None, iterations=None, swarms=None, seed=None, predict=None, scale=None,
                evidence=None, deadline=None, connect_timeout=None)
    got = settings_from_args(argparse.Namespace(config=str(path), **none))
    assert got.tracker.swarms == 2 and (got.cluster.deadline_ms, got.cluster.connect_timeout_s) == (2500.0, 5.0)
    got = settings_from_args(argparse.Namespace(config=str(path), **{**none, "deadline": 700.0, "particles": 50}))
    assert got.tracker.particles == 50 and (got.cluster.deadline_ms, got.cluster.connect_timeout_s) == (700.0, 5.0)
