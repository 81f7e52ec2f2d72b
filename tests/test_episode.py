import gymnasium as gym
import numpy as np
import pytest

from tensegrity_gym.episode import run_episode


class Constant:
    def __init__(self, action):
        self.action = action

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.action, None


def test_summary_of_a_still_robot():
    env = gym.make("Tensegrity/SixBar-v0", heading=0.0, max_episode_steps=50)
    rec = run_episode(env, Constant(np.zeros(24, np.float32)), seed=0)
    s = rec.summary(env)
    assert len(rec.com) == 51 and s["duration_s"] == pytest.approx(0.5)
    assert s["distance_m"] < 1e-4 and s["energy_J"] == 0.0
    assert s["min_com_height_ratio"] == pytest.approx(1.0, abs=1e-3)
    assert s["mean_total_tension_N"] == pytest.approx(24 * 50, rel=0.05)


def test_energy_counts_motor_work_against_tension():
    env = gym.make("Tensegrity/SixBar-v0", max_episode_steps=10)
    action = np.zeros(24, np.float32)
    action[0] = -1.0  # reel cable 1 in at full speed against its ~50 N tension
    rec = run_episode(env, Constant(action), seed=0)
    s = rec.summary(env)
    v = env.unwrapped.params.max_cable_speed
    expected = sum(t[0] for t in rec.tension[1:]) * v * env.unwrapped.dt / 0.65
    assert s["energy_J"] == pytest.approx(expected)
    assert 0.9 * 50 * v * 0.1 / 0.65 < s["energy_J"] < 1.5 * 50 * v * 0.1 / 0.65


def test_render_every_keeps_frames():
    env = gym.make("Tensegrity/SixBar-v0", render_mode="rgb_array", width=64, height=48, max_episode_steps=6)
    try:
        rec = run_episode(env, Constant(np.zeros(24, np.float32)), seed=0, render_every=3)
    except Exception as e:  # pragma: no cover - depends on the machine's OpenGL
        pytest.skip(f"no OpenGL context: {e}")
    assert len(rec.frames) == 3 and rec.frames[0].shape == (48, 64, 3)
