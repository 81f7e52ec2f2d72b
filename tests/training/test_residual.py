"""training.residual: the residual-action wrapper and the combined policy."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tensegrity_gym  # noqa: F401
from training.residual import ResidualAction, ResidualPolicy, copy_base

ENV = "Tensegrity/SixBar-v0"


class Constant:
    """A base policy that always gives ``value`` (and counts its resets)."""

    def __init__(self, value: float) -> None:
        self.value, self.resets = value, 0

    def reset(self) -> None:
        self.resets += 1

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(24, self.value, dtype=np.float32), None


class Recorder(gym.Wrapper):
    def step(self, action):
        self.last = np.array(action)
        return self.env.step(action)


def test_the_env_gets_base_plus_scaled_correction_clipped_to_the_box():
    inner = Recorder(gym.make(ENV))
    base = Constant(0.9)
    env = ResidualAction(inner, base, scale=0.3)
    env.reset(seed=0)
    assert base.resets == 1
    correction = np.linspace(-1, 1, 24)
    *_, info = env.step(correction)
    np.testing.assert_allclose(inner.last, np.clip(0.9 + 0.3 * correction, -1, 1))
    np.testing.assert_allclose(info["base_action"], 0.9)
    assert inner.last.max() == 1.0 and inner.last.min() == pytest.approx(0.6)


def test_a_zero_correction_replays_the_base_policy_exactly():
    from training import load_policy

    base = load_policy("pretrained/SixBar-v0/bc")
    env = ResidualAction(gym.make(ENV, obs_mode="sensors"), load_policy("pretrained/SixBar-v0/bc"), 0.3)
    ref = gym.make(ENV, obs_mode="sensors")
    obs, ref_obs = env.reset(seed=3)[0], ref.reset(seed=3)[0]
    for _ in range(30):
        obs = env.step(np.zeros(24))[0]
        ref_obs = ref.step(base.predict(ref_obs)[0])[0]
    np.testing.assert_array_equal(obs, ref_obs)


class Half:
    env_id, env_kwargs = ENV, {}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(24, 0.5), None


def test_residual_policy_predicts_what_the_wrapper_sends():
    policy = ResidualPolicy(Half(), Constant(-0.5), scale=0.4)
    action, _ = policy.predict(np.zeros(44))
    assert action.dtype == np.float32
    np.testing.assert_allclose(action, -0.3, rtol=1e-6)
    assert policy.env_id == ENV


@pytest.mark.parametrize("scale", [0.0, -0.1, 3.0, float("nan")])
def test_bad_scale_is_an_error(scale):
    with pytest.raises(ValueError, match="residual scale must be in"):
        ResidualAction(gym.make(ENV), Constant(0.0), scale=scale)


def test_bad_actions_are_errors():
    env = ResidualAction(gym.make(ENV), Constant(0.0))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(24, np.nan))


def test_copy_base_makes_the_run_folder_self_contained(tmp_path):
    src = tmp_path / "bc"
    src.mkdir()
    (src / "policy.safetensors").write_bytes(b"x")
    (src / "env.json").write_text("{}")
    dst = copy_base(src, tmp_path / "run")
    assert sorted(p.name for p in dst.iterdir()) == ["env.json", "policy.safetensors"]
    (src / "policy.safetensors").write_bytes(b"changed")
    assert copy_base(src, tmp_path / "run") == dst  # a second save of the same run folder copies nothing
    assert (dst / "policy.safetensors").read_bytes() == b"x"
