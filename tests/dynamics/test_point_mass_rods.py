"""Point-mass model of the rod-actuated six-bar: rod lengths are states driven by the input."""

import gymnasium as gym
import numpy as np
import pytest

import tensegrity_gym  # noqa: F401
from tensegrity_gym.dynamics.point_mass import PointMassModel

ROD = "Tensegrity/SixBarRodActuated-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ROD, heading=0.3)
    e.reset(seed=0)
    return e


@pytest.fixture(scope="module")
def model(env):
    return PointMassModel.from_env(env)  # compiled (cached on disk after the first run)


def test_state_is_nodes_then_rod_lengths(env, model):
    assert (model.nx, model.nu, model.n_act) == (78, 6, 6)
    x = model.state_from_env(env)
    np.testing.assert_array_equal(x[72:], 1.0)  # the env's act: the commanded rod lengths
    np.testing.assert_allclose(model.rod_lengths(x), 1.0, atol=4e-3)  # the env's servos sag a few mm
    np.testing.assert_array_equal(model.all_rest_lengths(x), model.neutral_rest)  # passive cables


def test_rod_lengths_follow_the_input_at_max_rod_speed_and_stop_at_bounds(env, model):
    x = model.state_from_env(env)
    u = np.array([1.0, -1.0, 0.5, 0.0, -0.5, 3.0])
    xs = model.rollout(x, np.tile(u, (50, 1)))
    expected = 1.0 + np.clip(u, -1, 1) * 0.10 * 0.5  # 0.5 s at 10 cm/s per unit input
    np.testing.assert_allclose(xs[-1, 72:], expected, atol=1e-12)
    # the rod constraint tracks the moving length: a lag of about 2 L'/w = 2 mm at full speed
    np.testing.assert_allclose(model.rod_lengths(xs[-1]), expected, atol=3e-3)
    xs = model.rollout(xs[-1], np.tile([1.0, -1.0, 1.0, -1.0, 1.0, -1.0], (400, 1)))
    np.testing.assert_allclose(xs[-1, 72:], [1.15, 0.75, 1.15, 0.75, 1.15, 0.75], atol=1e-12)
    np.testing.assert_allclose(model.rod_lengths(xs[-1]), xs[-1, 72:], atol=1e-3)  # settled on its bounds
    assert np.isfinite(xs).all()


def test_jacobians_match_central_differences(env, model):
    x = model.rollout(model.state_from_env(env), np.tile([0.5, -0.5, 0.2, 0.0, -0.3, 0.4], (20, 1)))[-1]
    u = np.array([0.3, -0.2, 0.5, -0.6, 0.1, 0.0])
    _, a, b = model.step_and_jacobians(x, u)
    eps = 1e-6
    for j in (0, 3, 5):
        fd = (model.step(x, u + eps * np.eye(6)[j]) - model.step(x, u - eps * np.eye(6)[j])) / (2 * eps)
        np.testing.assert_allclose(b[:, j], fd, atol=1e-6)
    for i in (2, 40, 72, 77):  # a node z, a velocity, two rod lengths
        d = eps * np.eye(model.nx)[i]
        fd = (model.step(x + d, u) - model.step(x - d, u)) / (2 * eps)
        np.testing.assert_allclose(a[:, i], fd, atol=1e-5)
    assert np.abs(b[:, 0]).max() > 1e-3  # a rod motor moves the nodes
