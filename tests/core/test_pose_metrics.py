"""Pose errors to the nearest goal pose: position in data units, orientation in degrees (sign-invariant)."""

import numpy as np
import pytest

from mamp_jax.metrics.pose import pose_errors


def _rot_z(deg):
    h = np.radians(deg) / 2
    return np.array([np.cos(h), 0.0, 0.0, np.sin(h)])


def test_pose_errors_pick_the_nearest_goal_and_measure_both_errors():
    goals = np.stack([np.r_[0.0, 0.0, 0.0, _rot_z(0)], np.r_[100.0, 0.0, 0.0, _rot_z(90)]])
    states = np.stack([
        np.r_[3.0, 4.0, 0.0, _rot_z(2)],       # 5 mm, 2 deg from goal 0: converged
        np.r_[100.0, 0.0, 0.0, -_rot_z(96)],   # goal 1, the quaternion's other sign, 6 deg: not within 5
        np.r_[50.0, 0.0, 0.0, _rot_z(45)],     # halfway: far from both
    ])
    e = pose_errors(states, goals)
    np.testing.assert_array_equal(e.nearest[:2], [0, 1])
    np.testing.assert_allclose(e.position_error[:2], [5.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(e.angle_error[:2], [2.0, 6.0], atol=1e-3)
    np.testing.assert_array_equal(e.converged, [True, False, False])
    assert float(e.converged_pct) == pytest.approx(100 / 3, rel=1e-5)
    looser = pose_errors(states, goals, angle_tolerance=7.0)
    np.testing.assert_array_equal(looser.converged, [True, True, False])
