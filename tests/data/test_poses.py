"""Synthetic pose demonstrations (R^3 and R^3 x S^3) for the orientation issue."""

import numpy as np
import pytest

from mamp_jax.data.poses import pose_demos, pose_goals, slerp
from mamp_jax.manifolds import continuous_quaternions, quat_angle


@pytest.mark.parametrize("close_paths", [False, True])
def test_pose_demos_end_on_their_goal_poses_with_unit_continuous_quaternions(close_paths):
    demos = pose_demos(n_demos=6, n_points=120, n_goals=2, close_paths=close_paths)
    goal_pos, goal_quat = pose_goals(2)
    for i, d in enumerate(demos):
        assert d.shape == (120, 7)
        np.testing.assert_allclose(np.linalg.norm(d[:, 3:], axis=1), 1.0, atol=1e-9)
        np.testing.assert_allclose(d[-1, :3], goal_pos[i % 2], atol=1e-9)
        np.testing.assert_allclose(d[-1, 3:], goal_quat[i % 2], atol=1e-9)
        assert np.all(np.sum(d[1:, 3:] * d[:-1, 3:], axis=1) > 0)  # no sign flips
        np.testing.assert_allclose(np.asarray(continuous_quaternions(d[:, 3:])), d[:, 3:], atol=1e-6)
        assert np.linalg.norm(d[-1] - d[-2]) < 1e-3 * np.linalg.norm(d[1] - d[0])  # eases in


def test_goal_orientations_are_far_apart_and_paths_pass_close_when_asked():
    _, quats = pose_goals(3)
    for a in range(3):
        for b in range(a + 1, 3):
            assert float(quat_angle(quats[a], quats[b])) >= np.pi / 2 - 1e-6
    near = pose_demos(n_demos=4, n_goals=2, close_paths=True, orientation=False)
    goal_pos, _ = pose_goals(2)
    # Demos of goal 0 start next to goal 1 (above it), and the reverse.
    assert np.linalg.norm(near[0][0, :2] - goal_pos[1, :2]) < 150  # 25 % of the 600 mm box
    assert np.linalg.norm(near[1][0, :2] - goal_pos[0, :2]) < 150  # 25 % of the 600 mm box


def test_slerp_is_the_short_way_and_bad_requests_are_named():
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q1 = -np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0])  # the same rotation as +, the long way round
    path = slerp(q0, q1, np.linspace(0, 1, 11))
    assert float(quat_angle(path[0], path[-1])) == pytest.approx(0.6, abs=1e-6)
    with pytest.raises(ValueError, match="3 demos cannot reach 4 goals"):
        pose_demos(n_demos=3, n_goals=4)
    with pytest.raises(ValueError, match="n_goals must be >= 1"):
        pose_goals(0)


def test_poses_from_matrices_round_trip_with_continuous_signs():
    from mamp_jax.data.poses import poses_from_matrices
    from mamp_jax.manifolds import matrix_from_quat

    demo = pose_demos(n_demos=1, n_points=50, n_goals=1)[0]
    rotations = np.asarray(matrix_from_quat(demo[:, 3:]), np.float64)
    poses = poses_from_matrices(demo[:, :3], rotations)
    assert poses.shape == (50, 7)
    assert np.all(np.sum(poses[1:, 3:] * poses[:-1, 3:], axis=1) > 0)
    np.testing.assert_allclose(np.abs(np.sum(poses[:, 3:] * demo[:, 3:], axis=1)), 1.0, atol=1e-5)  # same rotations
    with pytest.raises(ValueError, match=r"expected positions \(T, 3\) and rotations \(T, 3, 3\)"):
        poses_from_matrices(demo[:, :3], rotations[:-1])
