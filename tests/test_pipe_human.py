"""The human pipe user's pieces without a window: the drag-to-wrench law, the camera
maths of the window, and the shared-autonomy controller of a human trial."""

import collections

import gymnasium as gym
import numpy as np
import pybullet
import pytest

import lopal_envs  # noqa: F401
from lopal.shared_autonomy import SharedAutonomyPolicy
from lopal_envs.pipe.bullet import pixel_ray, project, world_to_pixel
from lopal_envs.pipe.human import MouseUser
from lopal_envs.pipe.robot import HANDLE_OFFSET
from lopal_envs.rollout import shared_autonomy_controller


class FakeViewer:
    """What MouseUser reads from the window: a queue of mouse events."""

    def __init__(self):
        self.mouse = collections.deque()
        self.drag = None

    def poll(self):
        pass

    def set_drag(self, start, end):
        self.drag = None if start is None else (np.array(start), np.array(end))


def _camera(width=640, height=480):
    view = pybullet.computeViewMatrixFromYawPitchRoll([0.4, 0.0, 0.2], 1.0, 50.0, -30.0,
                                                      0.0, 2)
    proj = pybullet.computeProjectionMatrixFOV(45.0, width / height, 0.05, 5.0)
    return {"width": width, "height": height, "view": view, "projection": proj}


def test_pixel_rays_and_projection_are_inverse():
    camera = _camera()
    points = np.array([[0.4, 0.0, 0.2], [0.6, -0.2, 0.1], [0.3, 0.25, 0.35]])
    pixels = project(points, camera)
    assert np.allclose(pixels[0], [320, 240], atol=1e-6)  # the target is in the middle
    for point, (x, y) in zip(points, pixels, strict=True):
        origin, direction = pixel_ray(x, y, camera)
        # the point lies on the ray through its pixel
        offset = point - origin
        assert np.linalg.norm(offset - (offset @ direction) * direction) < 1e-9
        assert world_to_pixel(point, camera) == pytest.approx((x, y))


def _pressed_user(handle, rotation, grab_point, normal):
    viewer = FakeViewer()
    user = MouseUser(stiffness=400.0, damping=50.0, max_force=40.0)
    user.attach(viewer)
    user.reset(None, None, 0.01, np.eye(3))
    viewer.mouse.append(("press", np.zeros(3), normal, normal, True, grab_point))
    return user, viewer


def test_the_drag_pulls_the_handle_like_a_spring_with_a_damper():
    rotation = np.eye(3)
    position = np.array([0.5, 0.0, 0.2])
    handle = position + rotation @ HANDLE_OFFSET
    normal = np.array([0.0, 1.0, 0.0])  # the camera looks along +y
    user, viewer = _pressed_user(handle, rotation, handle, normal)
    still = np.zeros(6)
    # pressed, not moved: holding, no pull
    assert np.allclose(user.wrench(position, rotation, still, 0.0, 1.0), 0.0)
    assert user.correcting
    # the mouse moves 5 cm to +x in the grab plane (a ray from y = -1 hitting it there)
    target = handle + [0.05, 0.0, 0.0]
    viewer.mouse.append(("move", target - normal, normal, normal))
    w = user.wrench(position, rotation, still, 0.0, 1.0)
    assert np.allclose(w[:3], [400.0 * 0.05, 0.0, 0.0]) and np.allclose(w[3:], 0.0)
    assert np.allclose(viewer.drag[1], target)  # the rubber band ends at the target
    # moving handle: the damper acts on the handle's velocity, v + omega x arm
    twist = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 1.0])
    arm = rotation @ HANDLE_OFFSET
    v = twist[:3] + np.cross(twist[3:], arm)
    w = user.wrench(position, rotation, twist, 0.0, 1.0)
    assert np.allclose(w[:3], 400.0 * 0.05 * np.array([1, 0, 0]) - 50.0 * v)
    assert np.allclose(w[3:], -0.4 * twist[3:])  # the hand resists the turn
    # far drags saturate at the hand's strength
    viewer.mouse.append(("move", handle + [0.5, 0, 0] - normal, normal, normal))
    w = user.wrench(position, rotation, still, 0.0, 1.0)
    assert np.linalg.norm(w[:3]) == pytest.approx(40.0)
    assert np.allclose(user.target, handle + [0.3, 0, 0])  # max_reach 0.3 m
    # released: nothing
    viewer.mouse.append(("release",))
    assert np.allclose(user.wrench(position, rotation, still, 0.0, 1.0), 0.0)
    assert not user.correcting and viewer.drag is None


def test_a_press_beside_the_robot_grabs_nothing():
    viewer = FakeViewer()
    user = MouseUser()
    user.attach(viewer)
    user.reset(None, None, 0.01, np.eye(3))
    normal = np.array([0.0, 1.0, 0.0])
    viewer.mouse.append(("press", np.zeros(3), normal, normal, False, np.zeros(3)))
    viewer.mouse.append(("move", np.array([1.0, -1.0, 0.0]), normal, normal))
    assert np.allclose(user.wrench(np.zeros(3), np.eye(3), np.zeros(6), 0.0, 1.0), 0.0)
    assert not user.correcting


def test_mouse_user_drives_the_env_through_the_force_torque_sensor():
    """The wrench reaches the env as a SimulatedUser's does: sensed at the wrist."""
    viewer = FakeViewer()
    user = MouseUser()
    user.attach(viewer)
    env = gym.make("lopal/PipeTrace-v0", user=user)
    obs, info = env.reset(seed=0)
    control = shared_autonomy_controller(env)  # gravity compensation
    tip = info["pose"][:3]
    from lopal_envs.pipe.robot import quat_to_matrix

    handle = tip + quat_to_matrix(env.unwrapped.robot.tip_pose()[1]) @ HANDLE_OFFSET
    normal = np.array([0.0, 1.0, 0.0])
    viewer.mouse.append(("press", np.zeros(3), normal, normal, True, handle))
    viewer.mouse.append(("move", handle + [0.0, 0.0, 0.05] - normal, normal, normal))
    sensed = []
    for _ in range(40):
        obs, _, _, _, info = env.step(control(obs, info))
        sensed.append(info["wrench"][2])
    assert info["user_correcting"] == 1.0 and info["compliance"] == 0.0
    assert sensed[0] > 15.0  # the sensor feels the upward pull (400 N/m x 5 cm) ...
    assert 0.04 < info["pose"][2] - tip[2] < 0.06  # ... and the probe rises to the target
    env.close()


def test_the_shared_autonomy_controller_gives_the_policy_compliance():
    env = gym.make("lopal/PipeTrace-v0")
    obs, info = env.reset(seed=0)

    class Still:
        action_mode = "twist"
        speed_scale = 0.5

        def reset(self):
            pass

        def act(self, pose):
            return np.zeros(6)

    policy = SharedAutonomyPolicy(Still(), speed_feedback=True, substeps=10)
    action = shared_autonomy_controller(env, policy)(obs, info)
    assert action[6] == pytest.approx(2 * policy.compliance - 1)
    assert env.unwrapped.speed_scale == 0.5  # reaches the LED
    gc = shared_autonomy_controller(env)(obs, info)
    assert gc[6] == -1.0 and np.all(gc[:6] == 0.0)
    env.close()
