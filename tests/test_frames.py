"""obs_frame="command" (tensegrity_gym.frames): the heading and the yaw drop out of the observation."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import tensegrity_gym  # noqa: F401
from tensegrity_gym.wrappers import StateEstimate

SIXBAR = "Tensegrity/SixBar-v0"


@pytest.mark.parametrize("obs_mode", ["state", "sensors"])
def test_turning_the_robot_with_its_command_leaves_the_observation_unchanged(env_id, obs_mode):
    env = gym.make(env_id, obs_mode=obs_mode, sensor_velocities=obs_mode == "sensors", obs_frame="command")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (20, env.action_space.shape[0]))
    runs = []
    for turn in (0.0, 2.0):  # the same start and pushes, the robot and its heading turned by 2 rad
        obs, _ = env.reset(seed=0, options={"face": 1, "yaw": 0.3 + turn, "heading": 0.5 + turn})
        runs.append([obs] + [env.step(a)[0] for a in actions])
    layout = env.unwrapped.obs_layout()
    np.testing.assert_allclose(runs[0], runs[1], atol=2e-6)  # chaos grows rounding differences a little
    assert np.array_equal(runs[0][0][layout["command"]], [1.0, 0.0])


def test_command_frame_is_the_world_frame_turned():
    world, frame = gym.make(SIXBAR), gym.make(SIXBAR, obs_frame="command")
    a, _ = world.reset(seed=4, options={"heading": math.pi / 2})
    b, _ = frame.reset(seed=4, options={"heading": math.pi / 2})
    layout = world.unwrapped.obs_layout()
    nodes_a, nodes_b = a[layout["node_positions"]].reshape(-1, 3), b[layout["node_positions"]].reshape(-1, 3)
    np.testing.assert_allclose(nodes_b, np.column_stack([nodes_a[:, 1], -nodes_a[:, 0], nodes_a[:, 2]]), atol=1e-15)
    rest = layout["rest_lengths"]
    np.testing.assert_allclose(b[rest], a[rest] - world.unwrapped.rest.act, atol=1e-15)  # deviations from neutral


def test_estimators_need_the_world_frame():
    pytest.importorskip("casadi")
    env = gym.make(SIXBAR, obs_mode="sensors", sensor_velocities=True, obs_frame="command")
    with pytest.raises(ValueError, match="obs_frame='world'"):
        StateEstimate(env, "ekf")


def test_bad_frame_raises():
    with pytest.raises(ValueError, match=r"obs_frame must be one of \['world', 'command'\]"):
        gym.make(SIXBAR, obs_frame="robot")
