"""swarmcap live's settings: data/live.toml over tracker.toml, a settings file over both,
the command line over all."""
from pathlib import Path

import pytest

from swarmcap.app.live_cmd import _parser, live_defaults, load_settings, settings_from_args
from swarmcap.track.config import TrackerConfig


def test_live_defaults_are_a_small_swarm_and_start_search_over_the_recording_defaults():
    config, live = load_settings(None)
    recording = TrackerConfig()
    assert (config.particles, config.iterations) == (150, 10)
    assert (recording.particles, recording.iterations) == (300, 20)
    assert config.init.headings == 12 and recording.init.headings == 36
    # what live.toml does not name stays as tracker.toml has it
    assert config.sigma == recording.sigma and config.recovery == recording.recovery
    assert set(live_defaults()) == {"tracker", "init"}
    assert live.plate_seconds == 3.0


def test_a_settings_file_overrides_live_defaults_key_by_key_and_the_command_line_overrides_both(tmp_path):
    path = tmp_path / "live.toml"
    path.write_text("[init]\nheadings = 20\n[tracker]\niterations = 12\n[live]\nplate_seconds = 2.0\n")
    config, live = load_settings(str(path))
    assert config.init.headings == 20 and config.init.hypotheses == 4       # 4: live.toml's
    assert (config.particles, config.iterations) == (150, 12)
    assert live.plate_seconds == 2.0
    args = _parser().parse_args(["--calibration", "c.toml", "--cameras", "a,b", "--config", str(path),
                                 "--particles", "90"])
    config, _ = settings_from_args(args)
    assert (config.particles, config.iterations, config.init.headings) == (90, 12, 20)


def test_a_bad_settings_file_names_itself(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[init]\nheadingz = 3\n")
    with pytest.raises(ValueError, match=r"bad\.toml.*heading"):
        load_settings(str(path))
