"""One source for every default: each settings dataclass built with no arguments equals the
same table built from ``data/tracker.toml``, field by field, so that the public API
(``swarmcap.Preprocessor(cameras)``, ``InitConfig()``, ``ClusterConfig()``) sees what the
tracker and the command line see."""
from dataclasses import fields

import pytest

from swarmcap.fitness.host import FitnessConfig
from swarmcap.net import cluster_config as N
from swarmcap.net.cluster_config import ClusterConfig
from swarmcap.net.settings import Settings
from swarmcap.swarm import SwarmConfig
from swarmcap.track import config as C


def _classes():
    classes = dict(C._section_classes())
    classes["fitness"] = FitnessConfig
    classes["cluster"] = ClusterConfig
    return classes


def _from_toml(table: str):
    """Table ``table`` as ``Settings.load()`` builds it from data/tracker.toml."""
    settings = Settings.load()
    return settings.cluster if table == "cluster" else getattr(settings.tracker, table)


@pytest.mark.parametrize("table", sorted(_classes()))
def test_a_settings_dataclass_default_equals_tracker_toml(table):
    cls = _classes()[table]
    from_toml = _from_toml(table)
    plain = cls()
    if table == "fitness":     # w3 is [evidence] w3 where landmarks are used (TrackerConfig.__post_init__)
        from dataclasses import replace
        plain = replace(plain, w3=from_toml.w3)
    differ = [f"{f.name}: {getattr(plain, f.name)!r} in the dataclass, {getattr(from_toml, f.name)!r} "
              f"from tracker.toml" for f in fields(cls) if getattr(plain, f.name) != getattr(from_toml, f.name)]
    assert not differ, f"[{table}] " + "; ".join(differ)


def test_the_plain_tracker_config_is_the_one_from_tracker_toml():
    assert C.TrackerConfig() == Settings.load().tracker and Settings() == Settings.load()


def test_swarm_defaults_equal_tracker_toml():
    plain = SwarmConfig()
    from_toml = C.TrackerConfig().swarm_config()
    differ = [f.name for f in fields(SwarmConfig) if getattr(plain, f.name) != getattr(from_toml, f.name)]
    assert not differ, f"SwarmConfig defaults differ from tracker.toml in {differ}"


@pytest.mark.parametrize("table, key, value", [("init", "headings", 7), ("cluster", "window", 7)])
def test_the_check_sees_a_disagreeing_default(monkeypatch, table, key, value):
    """A default changed in tracker.toml alone is caught (the tracker's tables and the cluster's)."""
    real = C.tracker_defaults

    def changed():
        d = real()
        d[table] = {**d.get(table, {}), key: value}
        return d

    monkeypatch.setattr(C, "tracker_defaults", changed)
    monkeypatch.setattr(N, "tracker_defaults", changed)
    with pytest.raises(AssertionError, match=key):
        test_a_settings_dataclass_default_equals_tracker_toml(table)
