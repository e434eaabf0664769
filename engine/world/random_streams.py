"""The run's random streams, one per use, in one table.

Every draw of a tracking run comes from ``numpy.random.default_rng([seed, frame, tag])``
with ``tag`` from ``STREAMS`` (the per-frame swarm draws from ``[seed, frame]``, which the
worker daemons repeat), so that two searches never share a stream and a seeded run is
reproducible whatever else runs.
"""
from __future__ import annotations

import numpy as np

#: use -> tag; tags are never reused (a new use takes a new number)
STREAMS = {
    "research": 91,         # the search for the person again after the fit degraded (a re-initialisation)
    "swap_check": 92,       # the limb-swap check: a swapped pose (or a small swarm's estimate) refined
    "width_fit": 93,        # the shoulder and hip widths fitted at the start
    "start_heading": 94,    # the start's best hypothesis turned to face where the person walks
}


def stream(seed: int, frame: int, use: str) -> np.random.Generator:
    """The generator of ``use`` (a key of ``STREAMS``) at ``frame`` of a run seeded ``seed``."""
    try:
        tag = STREAMS[use]
    except KeyError:
        raise ValueError(f"unknown random stream {use!r}; the streams are {', '.join(STREAMS)}") from None
    return np.random.default_rng([int(seed), int(frame), tag])


def frame_stream(seed: int, frame: int) -> np.random.Generator:
    """The per-frame swarm's generator (re-diversification and the optimiser's draws)."""
    return np.random.default_rng([int(seed), int(frame)])
