"""Runs: whole takes tracked into resumable run folders.

Takes: a take (``swarmcap.world.take``) and ``TrackerConfig``. Gives: a run folder
(``poses.csv``, ``summary.json``, a checkpoint) and the result in memory. ``prepare``
readies a take (plates, start pose, body widths); ``whole_take`` tracks one person
(``track_take``, ``TrackRun``), its frames read and observed ahead in threads by
``stream``; ``people_take`` tracks several people (starts, who enters and leaves,
identity), ``people_folder`` writes their run folder in the layout of ``people_layout``,
and ``people_checkpoint`` resumes it.
"""
