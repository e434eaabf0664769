"""Vision: camera images in, what the fitness sees out.

Takes: one synchronised frame of images (``(H, W, 3)`` uint8 per camera) and the cameras.
Gives: an ``Observation`` (silhouettes, bit-packed silhouettes, edge distances, optional 2D
keypoints) at the working scale (``preprocess``, ``observation``) and the visual hull of
silhouettes (``carving``). The learned person observation: per view, BlazePose's 33
landmarks, visibility and the person's own mask from a rotated crop (``crops``, ``person``),
placed by a body pose (``person_evidence``), turned into the fitness's keypoint targets
(``keypoints``) and fused with background subtraction as ``[evidence]`` says (``evidence``).
"""
