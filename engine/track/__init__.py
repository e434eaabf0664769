"""Stage 4, tracking: frames in, poses out.

Takes: cameras, a body, a start and frames (images or observations). Gives: one
``FrameEstimate`` per frame (``tracker``: the per-frame API), whole takes tracked into
resumable output folders (``whole_take``, its frames read and observed ahead in threads
by ``stream``), the settings (``config``, TOML merged over
``data/tracker.toml``) and the accuracy measures (``metrics``). Stage 3, the optimisers
it drives, is ``swarmcap.swarm``; ``subswarm_set`` is what the tracker asks of them, in
this process or on worker daemons (``swarmcap.net``, which comes after this stage).
Several people: ``find_people`` (the hull's people), ``people_tracker`` (one tracker
each, the views explained jointly), ``people_run`` (a whole take: starts, who enters and
leaves, identity) and ``people_folder`` (its run folder).
"""
