"""swarmcap: real-time marker-less multi-camera human motion tracking with PSO on OpenCL."""
from .world.pose import JOINT_NAMES, PART_NAMES, LAYOUT, POSE_SIZE
from .world.body import Body, default_body, load_body, fit_body
from .world.kinematics import forward_kinematics, rest_pose
from .world.cameras import Camera, CameraGroup
from .world.calibration import load_calibration, save_calibration, CalibrationError
from .world.joints_csv import read_joints_csv, write_joints_csv, read_people_csv, write_people_csv, JointTrack
from .world.take import load_take, Take, TakeError
from .vision.observation import Observation
from .track.config import TrackerConfig
from .track.tracker import Tracker, FrameEstimate
from .runs.whole_take import track_take, TrackResult
from .track.people_tracker import PeopleTracker
from .runs.people_take import track_people, PeopleResult
from .swarm import make_optimiser, SwarmConfig
from .mocap import load_motion, Motion
from .mocap.retarget import retarget
from .world.ik import inverse_kinematics
from .fitness.host import Fitness, FitnessConfig
from .vision.preprocess import Preprocessor, PreprocessConfig
from .mocap.keypoints import read_keypoints
from .world.recordings import bundled_recording

__all__ = [
    "JOINT_NAMES", "PART_NAMES", "LAYOUT", "POSE_SIZE", "Body", "default_body", "load_body", "fit_body",
    "forward_kinematics", "rest_pose", "Camera", "CameraGroup", "load_calibration", "save_calibration",
    "CalibrationError", "read_joints_csv", "write_joints_csv", "read_people_csv", "write_people_csv", "JointTrack", "load_take", "Take", "TakeError",
    "Observation", "TrackerConfig", "Tracker", "FrameEstimate", "track_take", "TrackResult", "PeopleTracker",
    "track_people", "PeopleResult", "make_optimiser",
    "SwarmConfig", "load_motion", "Motion", "retarget", "inverse_kinematics", "Fitness", "FitnessConfig",
    "Preprocessor", "PreprocessConfig", "read_keypoints", "bundled_recording",
]
