"""Which frames a start's model pass tracks: the plate samples, and ``[background]
model_fps`` frames a second between them."""
from types import SimpleNamespace

import numpy as np
import pytest

from swarmcap.runs.prepare import _model_steps
from swarmcap.vision.background import BackgroundConfig


def _case(fps: float, count: int, samples: list[int]):
    return SimpleNamespace(frames=np.array(samples)), SimpleNamespace(fps=fps, frame_count=count)


def test_a_60_fps_take_is_tracked_every_second_frame_and_at_every_sample():
    bg, take = _case(60.0, 100, [0, 3, 7, 50, 99])
    steps, sampled = _model_steps(bg, take, None, None, 30.0)
    assert sampled == {0, 3, 7, 50, 99}
    assert steps == sorted(set(range(0, 100, 2)) | sampled)
    assert steps == sorted(steps) and len(steps) == 53


def test_a_25_fps_take_is_tracked_every_frame_and_only_up_to_the_frames_asked():
    bg, take = _case(25.0, 100, [0, 10, 20, 90])
    steps, sampled = _model_steps(bg, take, 30, None, 30.0)
    assert steps == list(range(21)) and sampled == {0, 10, 20}
    # frames given (a live start): exactly those
    assert _model_steps(bg, take, None, [4, 9], 30.0) == ([4, 9], {4, 9})


def test_model_fps_0_tracks_every_frame_and_a_negative_one_is_refused():
    bg, take = _case(60.0, 100, [0, 50, 99])
    assert _model_steps(bg, take, None, None, 0.0)[0] == list(range(100))
    assert BackgroundConfig().model_fps == 0.0
    with pytest.raises(ValueError, match="model_fps"):
        BackgroundConfig(model_fps=-1.0)
