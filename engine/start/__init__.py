"""The start: finding a person in one frame, with no pose to start from.

Takes: an ``Observation`` of the views (silhouettes, and landmarks where learned evidence
runs), a body, the fitness and an optimiser factory. Gives: start poses. ``auto_init``
searches the visual hull (headings x hypotheses refined by a swarm, ``[init]``);
``landmark_start`` triangulates the person's BlazePose landmarks and fits the body to them;
``find_people`` finds several people as blobs of the hull (``[people]``); ``shape`` fits
the shoulder and hip widths to tracked frames. Used at a take's first frame (``swarmcap.runs.prepare``) and by the tracker when it searches for a person again.
"""
