"""The limb-swap check inside the swarm: which pairs it mirrors, how many particles, when it
is off, and which frames it reports as swapped (legs swapped mid-walk and put back:
test_bootstrap.py::test_legs_swapped_left_for_right_are_swapped_back)."""
import numpy as np
import pytest

from swarmcap import TrackerConfig
from swarmcap.track.recovery import MIN_SWAP_RAD, RecoveryConfig, swap_permutation, swapped, swapped_pair
from swarmcap.track.whole_take import make_tracker
from swarmcap.vision.evidence import EvidenceConfig
from swarmcap.world.pose import LAYOUT

FAST = dict(particles=80, iterations=2, scale=1.0)


def legs_apart() -> np.ndarray:
    pose = LAYOUT.clip(np.zeros(LAYOUT.size))
    pose[LAYOUT.names.index("hip_l_flex")] = 0.4
    pose[LAYOUT.names.index("hip_r_flex")] = -0.3
    pose[LAYOUT.names.index("knee_r")] = 0.5
    return LAYOUT.clip(pose)


def test_swapped_pair_tells_which_side_the_estimate_took():
    center = legs_apart()
    assert swapped_pair(center, center, ("legs", "arms")) == ""
    assert swapped_pair(center, swapped(center, "legs"), ("legs", "arms")) == "legs"
    assert swapped_pair(center, swapped(center, "legs"), ("arms",)) == ""
    # most of the way from the centre to its swap: swapped; a quarter of the way: not
    between = lambda t: center + t * (swapped(center, "legs") - center)
    assert swapped_pair(center, between(0.75), ("legs",)) == "legs"
    assert swapped_pair(center, between(0.25), ("legs",)) == ""
    # legs together: their swap is the same pose, nothing to report
    together = LAYOUT.clip(np.zeros(LAYOUT.size))
    assert np.linalg.norm(swapped(together, "legs") - together) < MIN_SWAP_RAD
    assert swapped_pair(together, swapped(together, "legs"), ("legs",)) == ""


def test_swap_share_is_checked():
    with pytest.raises(ValueError, match="swap_share"):
        RecoveryConfig(swap_share=0.3)             # two pairs: 60 % of the swarm
    assert RecoveryConfig(swaps=("legs",), swap_share=0.5).swap_share == 0.5
    with pytest.raises(ValueError, match="swap_share"):
        RecoveryConfig(swap_share=-0.1)


@pytest.mark.parametrize("recovery, per, pairs", [
    (RecoveryConfig(), 8, ("legs", "arms")),
    (RecoveryConfig(swaps=("arms",), swap_share=0.25), 20, ("arms",)),
    (RecoveryConfig(swaps=()), 0, ()),
    (RecoveryConfig(enabled=False), 0, ()),
    (RecoveryConfig(swap_share=0.0), 0, ()),
])
def test_the_swarm_mirrors_the_configured_pairs(take, recovery, per, pairs):
    tracker = make_tracker(take, TrackerConfig(**FAST).with_(recovery=recovery))
    opt = tracker.optimiser
    assert opt.mirror_particles == per
    assert [list(p) for p in opt.mirrors] == [list(swap_permutation(p)) for p in pairs]
    # sub-swarms share the mirrored particles out
    tracker.configure(tracker.config.with_(swarms=2))
    assert [s.mirror_particles for s in tracker.optimiser.swarms] == [per // 2] * 2


def test_the_landmarks_need_no_mirrors(take):
    config = TrackerConfig(**FAST).with_(evidence=EvidenceConfig(kind="keypoints"))
    assert config.evidence.keypoints
    tracker = make_tracker(take, config)
    assert tracker.optimiser.mirror_particles == 0

