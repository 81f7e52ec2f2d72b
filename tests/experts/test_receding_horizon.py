import math

import gymnasium as gym
import numpy as np
import pytest

import experts
from experts.receding_horizon import ILQRExpert, make_model
from tensegrity_gym.episode import run_episode


@pytest.mark.parametrize("model", ["point_mass", "mujoco"])
def test_ilqr_expert_accepts_every_variant_and_stays_in_the_box(env_id, model):
    env = gym.make(env_id, heading=0.5)
    expert = experts.make("ilqr", env, model=model, horizon=3)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        action, state = expert.predict(obs)
        assert state is None and action.shape == env.action_space.shape and action.dtype == np.float32
        assert env.action_space.contains(action)
        obs, *_ = env.step(action)
    assert len(expert.solve_times) == 5


def test_ilqr_expert_rolls_along_the_command():
    env = gym.make("Tensegrity/SixBar-v0", heading=math.radians(60), max_episode_steps=150)
    record = run_episode(env, ILQRExpert(env, model="point_mass"), seed=1)
    s = record.summary(env)
    assert not record.terminated
    assert s["speed_along_command_m_s"] > 0.15 and abs(s["heading_error_deg"]) < 40
    assert s["min_com_height_ratio"] > 0.75 and s["peak_penetration_m"] < 5e-3


def test_bad_names():
    env = gym.make("Tensegrity/SixBar-v0")
    with pytest.raises(ValueError, match="expert must be one of"):
        experts.make("pid", env)
    with pytest.raises(ValueError, match="model must be one of"):
        make_model("rigid", env)
    with pytest.raises(ValueError, match="horizon and iterations"):
        ILQRExpert(env, horizon=0)
    with pytest.raises(ValueError, match=r"unknown cost weight\(s\) \['speed'\]; allowed: \['velocity'"):
        ILQRExpert(env, weights={"speed": 1.0})


def test_weights_dict_changes_only_the_named_weights_of_the_variant_default():
    from experts.costs import RollingWeights

    six = ILQRExpert(gym.make("Tensegrity/SixBar-v0"), weights={"velocity": 0.4})
    assert six.cost.w == RollingWeights(velocity=0.4)
    loop = ILQRExpert(gym.make("Tensegrity/SixBarUnderactuated-v0"), weights={"velocity": 0.4})
    assert loop.cost.w == RollingWeights(velocity=0.4, shape=2.0)  # the variant's shape weight is kept
