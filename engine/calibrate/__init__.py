"""Camera calibration for users: intrinsics from board images, cameras placed and synchronised
from the person, conversion between formats, checks.

Takes: images of a checkerboard or ChArUco board (``intrinsics``), recordings of a person
(``landmarks``: BlazePose in every view; ``extrinsics``: the cameras' poses from those
landmarks, with ``bundle``'s adjustment; ``sync``: each camera's time offset), calibration
files in any format ``swarmcap.world.calibration.load_calibration`` reads, takes. Gives:
Anipose TOML with per-image errors and the parameters the images cannot pin down
(``intrinsics``), camera poses in the person's world with reprojection errors
(``calibrate_extrinsics``), offsets in frames (``find_offsets``), Anipose / EasyMocap /
Qualisys files (``writers``), and every view with the floor grid and the camera centres
drawn into it (``check``). ``synthetic`` is a person of known motion for tests.
"""
