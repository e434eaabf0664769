"""Tracking: the per-frame core, frames in, poses out.

Takes: cameras, a body, a start pose and frames (images or observations). Gives: one
``FrameEstimate`` per frame (``tracker``: the per-frame API ``Tracker.step``), several
people tracked together with the views explained jointly in depth order
(``people_tracker``), the settings of a run (``config``, TOML merged over
``data/tracker.toml``), the fit monitor and the limb-swap check (``recovery``) and what the
tracker asks of the optimisers (``subswarm_set``: in this process or on worker daemons,
``swarmcap.net``, which comes after this stage). The optimisers it drives
are ``swarmcap.swarm``; the search it falls back on is ``swarmcap.start``; whole takes are
``swarmcap.runs``.
"""
