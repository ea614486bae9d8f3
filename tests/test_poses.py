"""Tests of camera positions and velocities from extrinsics (the study's eq. 4)."""

import numpy as np
import pytest

from data_tools.poses import (
    camera_to_world_rotation,
    extrinsic_from_pose,
    positions_from_extrinsics,
    velocities_from_extrinsics,
)


def test_position_is_minus_rt_t():
    rng = np.random.default_rng(0)
    for _ in range(5):
        R = camera_to_world_rotation(*rng.uniform(-1, 1, 3))
        P = rng.normal(size=3) * 10
        E = extrinsic_from_pose(R, P)
        np.testing.assert_allclose(positions_from_extrinsics(E)[0], P, atol=1e-12)
        np.testing.assert_allclose(positions_from_extrinsics(E[:3])[0], P, atol=1e-12)


def test_velocity_by_temporal_difference():
    dt = 0.1
    t = np.arange(10) * dt
    P = np.stack([2.0 * t, 0 * t + 1.65, 7.0 * t], axis=1)
    R = camera_to_world_rotation(0.3, 0.05)
    E = np.stack([extrinsic_from_pose(R, p) for p in P])
    v = velocities_from_extrinsics(E, dt)
    assert v.shape == (10, 3)
    np.testing.assert_allclose(v, np.tile([2.0, 0.0, 7.0], (10, 1)), atol=1e-9)
    v34 = velocities_from_extrinsics(E[:, :3, :], dt)
    np.testing.assert_allclose(v34, v)


def test_bad_extrinsics():
    with pytest.raises(ValueError):
        positions_from_extrinsics(np.zeros((3, 3, 3)))
    with pytest.raises(ValueError):
        velocities_from_extrinsics(np.tile(np.eye(4), (3, 1, 1)), 0.0)
