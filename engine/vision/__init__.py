"""Stage 1, vision: camera images in, what the fitness sees out.

Takes: one synchronised frame of images (``(H, W, 3)`` uint8 per camera) and the cameras.
Gives: an ``Observation`` (silhouettes, bit-packed silhouettes, edge distances) at the
working scale (``preprocess``, ``observation``), and the visual hull of silhouettes
(``carving``). The learned person observation: per view, BlazePose's 33 landmarks, visibility
and the person's own mask from a rotated crop the tracker gives (``crops``, ``person``).
"""
