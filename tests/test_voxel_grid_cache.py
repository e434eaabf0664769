"""The voxel grids a start builds again and again are made once per cameras and extent."""
from __future__ import annotations

import dataclasses

import numpy as np

from swarmcap.vision.carving import VoxelGrid
from swarmcap.world.cameras import CameraGroup
from swarmcap.world.recordings import bundled_recording
from swarmcap.world.take import load_take


def _cameras() -> CameraGroup:
    take = load_take(bundled_recording("pose2sim_balancing"))
    cams = take.cameras.scaled(0.125)
    take.close()
    return cams


def test_the_same_cameras_and_extent_give_the_same_grid():
    cams = _cameras()
    grid = VoxelGrid.around_cameras(cams, voxel=200.0)
    assert VoxelGrid.around_cameras(_cameras(), voxel=200.0) is grid        # equal cameras, another object
    assert VoxelGrid.around_cameras(cams, voxel=250.0) is not grid
    assert VoxelGrid.around_cameras(cams, voxel=200.0, top=2000.0) is not grid


def test_a_moved_camera_gets_a_grid_of_its_own_that_matches_a_fresh_one():
    cams = _cameras()
    grid = VoxelGrid.around_cameras(cams, voxel=200.0)
    moved = list(cams)
    moved[1] = dataclasses.replace(moved[1], tvec=moved[1].tvec + np.array([40.0, 0.0, 0.0]))
    moved = CameraGroup(moved)
    other = VoxelGrid.around_cameras(moved, voxel=200.0)
    assert other is not grid
    c = moved.centers()
    fresh = VoxelGrid(moved, (*c[:, :2].min(axis=0), -300.0), (*c[:, :2].max(axis=0), 2400.0), 200.0)
    assert np.array_equal(other.visible, fresh.visible) and all(
        np.array_equal(a, b) for a, b in zip(other.pixels, fresh.pixels))
    assert not np.array_equal(other.pixels[1], grid.pixels[1])
