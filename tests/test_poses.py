"""Gripper frame, control points, pose helpers and camera look-at (zoo.geometry.poses)."""
import numpy as np
import torch

from zoo.geometry import (GRIPPER_DEPTH, GRIPPER_WIDTH, canonical_control_points, control_points, grasp_pose,
                          invert_pose, look_at, rotation_z, transform_points)


def _random_pose(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = q, rng.normal(size=3)
    return t


def test_identity_control_points_are_the_canonical_set():
    w, d = GRIPPER_WIDTH, GRIPPER_DEPTH
    expected = np.array([[0, 0, 0], [0, 0, d / 2], [w / 2, 0, d / 2], [-w / 2, 0, d / 2], [w / 2, 0, d], [-w / 2, 0, d]])
    np.testing.assert_allclose(control_points(np.eye(4)), expected, atol=0)
    np.testing.assert_allclose(canonical_control_points(0.1, 0.2)[4], [0.05, 0, 0.2])
    assert GRIPPER_WIDTH == 0.08 and GRIPPER_DEPTH == 0.06


def test_control_points_transform_like_a_loop_numpy_and_torch():
    rng = np.random.default_rng(0)
    poses = np.stack([_random_pose(rng) for _ in range(6)]).reshape(2, 3, 4, 4)
    out = control_points(poses, 0.1, 0.05)
    assert out.shape == (2, 3, 6, 3)
    canon = canonical_control_points(0.1, 0.05)
    for a in range(2):
        for b in range(3):
            ref = np.array([poses[a, b, :3, :3] @ p + poses[a, b, :3, 3] for p in canon])
            np.testing.assert_allclose(out[a, b], ref, atol=1e-12)
    t = control_points(torch.as_tensor(poses, dtype=torch.float32), 0.1, 0.05)
    assert isinstance(t, torch.Tensor) and t.dtype == torch.float32 and t.shape == (2, 3, 6, 3)
    np.testing.assert_allclose(t.numpy(), out, atol=1e-5)
    # a pure translation moves every point by it
    shift = np.eye(4)
    shift[:3, 3] = [1.0, 2.0, 3.0]
    np.testing.assert_allclose(control_points(shift) - control_points(np.eye(4)), np.tile([1.0, 2.0, 3.0], (6, 1)))


def test_transform_points_broadcasts_and_inverse_undoes():
    rng = np.random.default_rng(1)
    poses = np.stack([_random_pose(rng) for _ in range(4)])
    pts = rng.normal(size=(10, 3))
    out = transform_points(poses, pts)
    assert out.shape == (4, 10, 3)
    back = transform_points(invert_pose(poses)[:, None], out[:, :, None])[:, :, 0]
    np.testing.assert_allclose(back, np.broadcast_to(pts, (4, 10, 3)), atol=1e-12)
    np.testing.assert_allclose(poses @ invert_pose(poses), np.broadcast_to(np.eye(4), (4, 4, 4)), atol=1e-12)
    tp = invert_pose(torch.as_tensor(poses))
    np.testing.assert_allclose(tp.numpy(), invert_pose(poses), atol=1e-12)
    np.testing.assert_allclose(rotation_z(np.pi / 2)[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_look_at_points_the_camera_and_keeps_world_up_up():
    eyes = np.array([[0.5, 0.2, 0.4], [-0.3, 0.6, 0.1], [0.0, 0.0, 0.8], [0.0, 0.0, -0.5]])
    poses = look_at(eyes, [0.0, 0.0, 0.05])
    assert poses.shape == (4, 4, 4)
    for eye, pose in zip(eyes, poses):
        r = pose[:3, :3]
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(r) - 1) < 1e-12
        np.testing.assert_allclose(pose[:3, 3], eye)
        fwd = np.array([0, 0, 0.05]) - eye
        np.testing.assert_allclose(r[:, 2], fwd / np.linalg.norm(fwd), atol=1e-12)
    for pose in poses[:2]:    # not looking straight down: image x is horizontal, image y points down
        assert abs(pose[2, 0]) < 1e-12 and pose[2, 1] < 0
    # the target projects to the image centre: camera coordinates (0, 0, distance)
    cam = transform_points(invert_pose(poses[0]), np.array([[0.0, 0.0, 0.05]]))[0]
    np.testing.assert_allclose(cam[:2], 0, atol=1e-12)
    assert cam[2] > 0


def test_grasp_pose_holds_the_centre_at_three_quarters_depth():
    centre = np.array([0.1, -0.2, 0.3])
    pose = grasp_pose(centre, [1.0, 1.0, 0.0], [0.0, 0.3, 1.0])
    r = pose[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r[:, 0], np.array([1, 1, 0]) / np.sqrt(2), atol=1e-12)
    local = transform_points(invert_pose(pose), centre[None])[0]
    np.testing.assert_allclose(local, [0, 0, 0.75 * GRIPPER_DEPTH], atol=1e-12)
