"""The scripted rolling gait: it rolls SixBar-v0, and its actions are valid for every env."""

import gymnasium as gym
import numpy as np
import pytest

from tensegrity_gym.gaits import RollingGait, com_sensitivity


def _check_action(env: gym.Env, action: np.ndarray) -> None:
    assert action.dtype == np.float32
    assert action.shape == env.action_space.shape
    assert env.action_space.contains(action)


def test_rolls_six_bar_half_a_metre_in_ten_seconds():
    env = gym.make("Tensegrity/SixBar-v0", heading=0.0)
    gait = RollingGait(env)
    obs, info = env.reset(seed=0)
    start = info["com_position"][:2].copy()
    min_height = info["com_height"]
    for step in range(1000):
        action, state = gait.predict(obs)
        assert state is None
        _check_action(env, action)
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated, f"terminated at step {step} (height {info['com_height']:.3f} m)"
        min_height = min(min_height, info["com_height"])
    assert truncated  # the 1000-step time limit
    shift = info["com_position"][:2] - start
    assert np.linalg.norm(shift) >= 0.5
    assert shift @ info["command"] >= 0.5  # along the commanded heading
    assert min_height > 0.78 * env.unwrapped.rest_com_height
    env.close()


def test_predict_works_for_every_env(env_id):
    env = gym.make(env_id, heading=np.pi / 2)
    gait = RollingGait(env)
    obs, _ = env.reset(seed=1)
    for step in range(60):
        action, _ = gait.predict(obs, episode_start=np.array([step == 0]))
        _check_action(env, action)
        obs, _, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
    assert gait.phase in ("push", "recover")
    env.close()


@pytest.mark.parametrize("cable", [17, 11])
def test_com_sensitivity_predicts_the_settled_shift(cable):
    """Shorten one cable by 2 cm on a base face: the CoM moves the way the linear model says."""
    env = gym.make("Tensegrity/SixBar-v0")
    u = env.unwrapped
    env.reset(seed=0, options={"face": 0, "yaw": 0.0})
    predicted = -0.02 * com_sensitivity(env)[:2, cable]
    start = u.physics.com()[:2]
    action = np.zeros(24, dtype=np.float32)
    action[cable] = -1.0
    for _ in range(10):  # 10 steps x 10 ms x 0.2 m/s = 2 cm
        env.step(action)
    for _ in range(100):
        env.step(np.zeros(24, dtype=np.float32))
    measured = u.physics.com()[:2] - start
    cosine = measured @ predicted / (np.linalg.norm(measured) * np.linalg.norm(predicted))
    assert cosine > 0.95
    assert 0.4 < np.linalg.norm(measured) / np.linalg.norm(predicted) < 1.3
    env.close()
