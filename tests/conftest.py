from pathlib import Path

import numpy as np
import pytest

from swarmcap.world.cameras import Camera, CameraGroup


def look_at(name: str, eye, target=(0.0, 0.0, 1000.0), size=(640, 480), f=600.0, dist=None) -> Camera:
    """A camera at ``eye`` (mm) aimed at ``target``, world Z up."""
    return Camera.looking_at(name, size, eye, target, f, dist)


@pytest.fixture
def four_cameras() -> CameraGroup:
    """Four cameras 2.5 m high in the corners of a 6 m room, slight distortion on two."""
    corners = [(3000, 3000), (-3000, 3000), (-3000, -3000), (3000, -3000)]
    dists = [None, np.array([-0.05, 0.01, 0.001, -0.001, 0.0]), None, np.array([0.03, 0, 0, 0, 0.0])]
    return CameraGroup(look_at(f"cam{i + 1}", (x, y, 2500.0), dist=d) for i, ((x, y), d) in enumerate(zip(corners, dists)))


@pytest.fixture(scope="session")
def lab_take(tmp_path_factory):
    """``lab_take(frames=..., path=..., scale=..., seed=..., ...)``: the folder of a lab take
    of the CMU walk (``swarmcap.lab.make_take`` with these arguments), rendered once per test
    run and shared by every module that asks for the same arguments. The folder is shared:
    read it, or copy it (``shutil.copytree``) to change it."""
    from swarmcap.lab import make_take
    from swarmcap.mocap import bundled

    made: dict[tuple, Path] = {}

    def render(motion: str = "cmu_02_01/02_01.amc", **kwargs) -> Path:
        key = (motion, tuple(sorted(kwargs.items())))
        if key not in made:
            out = tmp_path_factory.mktemp("lab") / "take"
            made[key] = Path(make_take(bundled(motion), out, progress=False, **kwargs))
        return made[key]

    return render


@pytest.fixture(scope="session")
def lab_walk_dir(lab_take) -> Path:
    """Seven frames of the CMU walk on the straight path, 480x270 (rendered once per test run)."""
    return lab_take(frames=7, path="straight", scale=0.25, seed=3)


@pytest.fixture(scope="session")
def diagonal_walk_dir(lab_take) -> Path:
    """Twelve frames of the CMU walk on the diagonal path, 480x270, with plates and ground
    truth (rendered once per test run; shared: read only)."""
    return lab_take(frames=12, path="diagonal", scale=0.25, seed=5)


@pytest.fixture(scope="module")
def take_dir(lab_walk_dir) -> Path:
    """Seven frames of the CMU walk on the straight path, 480x270 (rendered once a session)."""
    return lab_walk_dir


@pytest.fixture(scope="module")
def take(take_dir):
    from swarmcap import load_take

    return load_take(take_dir)


#: modules whose tests track takes, render them, run live sessions, worker processes or dask
#: clusters: marked slow, so ``python3 dev.py test --fast`` (``-m "not slow"``) leaves them out
SLOW_MODULES = {
    "test_live", "test_calibrate_person", "test_bootstrap", "test_tracker", "test_cluster", "test_people",
    "test_batch", "test_cluster_faults", "test_cluster_self_connect", "test_warnings_runs", "test_netns",
    "test_angles", "test_parsec", "test_stream", "test_people_outputs", "test_lab_people", "test_pictures",
    "test_smoothing", "test_opensim", "test_person", "test_evidence", "test_fitness_lab", "test_live_access",
    "test_inference_runtime", "test_scaled_decode", "test_still_person",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module is not None and item.module.__name__.rsplit(".", 1)[-1] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
