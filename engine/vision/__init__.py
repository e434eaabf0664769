"""Stage 1, vision: camera images in, what the fitness sees out.

Takes: one synchronised frame of images (``(H, W, 3)`` uint8 per camera) and the cameras.
Gives: an ``Observation`` (silhouettes, bit-packed silhouettes, edge distances) at the
working scale (``preprocess``, ``observation``), the 2D keypoint targets of the
fitness from BlazePose landmarks (``keypoints``), and the visual hull of silhouettes
(``carving``).
"""
