"""The limb-swap check inside the swarm's launches: which pairs it mirrors, how many
particles, when it is off (legs swapped mid-walk and put back:
test_bootstrap.py::test_legs_swapped_left_for_right_are_swapped_back)."""
import numpy as np
import pytest

from swarmcap import TrackerConfig
from swarmcap.swarm import MirroredSwarms
from swarmcap.track.recovery import RecoveryConfig, swap_permutation
from swarmcap.runs.whole_take import make_tracker
from swarmcap.vision.evidence import EvidenceConfig
from swarmcap.world.pose import LAYOUT

FAST = dict(particles=80, iterations=2, scale=1.0)


def test_swap_swarm_is_checked():
    for bad in (1, -2):
        with pytest.raises(ValueError, match="swap_swarm"):
            RecoveryConfig(swap_swarm=bad)
    assert RecoveryConfig(swaps=("legs",), swap_swarm=50).swap_swarm == 50


@pytest.mark.parametrize("recovery, per, pairs", [
    (RecoveryConfig(), 30, ("legs", "arms")),
    (RecoveryConfig(swaps=("arms",), swap_swarm=20), 20, ("arms",)),
    (RecoveryConfig(swaps=()), 0, ()),
    (RecoveryConfig(enabled=False), 0, ()),
    (RecoveryConfig(swap_swarm=0), 0, ()),
])
def test_the_swarm_mirrors_the_configured_pairs(take, recovery, per, pairs):
    tracker = make_tracker(take, TrackerConfig(**FAST).with_(recovery=recovery))
    opt = tracker.optimiser
    if not per:
        assert not isinstance(opt, MirroredSwarms) and opt.n == 80
        return
    assert isinstance(opt, MirroredSwarms) and opt.main.n == 80 and opt.n == 80 + per * len(pairs)
    assert [m.n for m in opt.mirrors] == [per] * len(pairs)
    assert [list(p) for p in opt.perms] == [list(swap_permutation(p)) for p in pairs]
    # sub-swarms are one optimiser of their own: the swap check refines the swaps after them
    tracker.configure(tracker.config.with_(swarms=2))
    assert not isinstance(tracker.optimiser, MirroredSwarms) and tracker._mirrored is False


def test_the_landmarks_need_no_mirrors(take):
    config = TrackerConfig(**FAST).with_(evidence=EvidenceConfig(kind="keypoints"))
    assert config.evidence.keypoints
    tracker = make_tracker(take, config)
    assert not isinstance(tracker.optimiser, MirroredSwarms)

