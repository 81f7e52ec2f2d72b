"""make_estimator on the env: the at-rest experiment in short, reset from an observation, layouts, errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tensegrity_gym  # noqa: F401  (registers the envs)
from tensegrity_gym.dynamics.point_mass import PointMassModel
from tensegrity_gym.estimation import make_estimator
from tensegrity_gym.wrappers import SensorNoise


def _env(**kwargs) -> gym.Env:
    kw = {"preset": "table_5_1", "timestep": 0.001, "frame_skip": 5, "obs_mode": "both", "sensor_velocities": True}
    return gym.make("Tensegrity/SixBar-v0", **{**kw, **kwargs})


@pytest.mark.parametrize("name", ["ekf", "ukf"])
def test_estimates_at_rest_from_noisy_sensors(name: str) -> None:
    env = SensorNoise(_env())
    est = make_estimator(name, env)
    assert est.model.dt == env.unwrapped.dt == 0.005
    obs, info = env.reset(seed=3)
    x0 = est.reset(obs, info)  # from the rod vectors: the rest face and yaw
    truth = est.model.state_from_env(env)
    assert np.abs(x0[:36] - truth[:36]).max() < 0.01
    zero = np.zeros(env.action_space.shape)
    errors = []
    for _ in range(100):
        obs, *_ = env.step(zero)
        errors.append(est.update(obs, zero) - est.model.state_from_env(env))
    e = np.array(errors)[-50:]
    p = e[:, :36].reshape(-1, 12, 3)
    assert np.abs(p).mean() < 0.005  # m
    assert np.abs(p - p.mean(axis=1, keepdims=True)).mean() < 0.004
    assert np.abs(e[:, 36:72]).mean() < 0.05  # m/s (measurements: 1 m/s noise)
    assert np.abs(e[:, 72:]).mean() < 0.005  # m (encoders: 5 cm noise)
    # The estimate in the state layout is close to the env's true state observation.
    s = est.state_observation()
    true_s = env.unwrapped._get_obs()["state"]
    assert s.shape == true_s.shape
    np.testing.assert_array_equal(s[-2:], obs["sensors"][-2:])
    assert np.abs(s[:36] - true_s[:36]).max() < 0.01
    assert np.abs(s[72:96] - true_s[72:96]).max() < 0.01
    cov = est.covariance
    assert cov.shape == (96, 96) and np.array_equal(cov, cov.T)
    # x-y translation is not observable: its variance exceeds that of the shape.
    com_xy_var = cov[0:36:3, 0:36:3].mean()
    assert com_xy_var > cov[2:36:3, 2:36:3].diagonal().mean()


def test_make_estimator_checks() -> None:
    env = _env()
    with pytest.raises(ValueError, match="name must be one of"):
        make_estimator("pf", env)
    with pytest.raises(ValueError, match="obs_mode 'sensors' or 'both'"):
        make_estimator("ukf", gym.make("Tensegrity/SixBar-v0"))
    with pytest.raises(ValueError, match="dt"):
        make_estimator("ukf", env, model=PointMassModel.from_env(env, dt=0.01))
    with pytest.raises(ValueError, match="unknown EKF option"):
        make_estimator("ekf", env, scheme="merwe")
    allowed = r"allowed: \['model', 'orientation_deg', .*'scheme', 'alpha', 'beta', 'kappa', 'resample'\]"
    with pytest.raises(ValueError, match=r"unknown UKF option\(s\) \['bogus', 'gamma'\]; " + allowed):
        make_estimator("ukf", env, bogus=1, gamma=2.0)
    with pytest.raises(ValueError, match=r"unknown EKF option\(s\) \['alpha'\]; allowed: \['model', "):
        make_estimator("ekf", env, alpha=0.3)
    with pytest.raises(ValueError, match="flat ground"):
        make_estimator("ekf", gym.make("Tensegrity/SixBar-v0", obs_mode="sensors", terrain="incline"))
    est = make_estimator("ekf", env)
    obs, info = env.reset(seed=0)
    hint = r"obs must have shape \(80,\) at step 0, got \(44,\) \(an env made with sensor_velocities"
    with pytest.raises(ValueError, match=hint):
        est.reset(obs["sensors"][:44])
    est.reset(obs, info)
    with pytest.raises(ValueError, match="'sensors'"):
        est.update({"state": obs["state"]}, np.zeros(24))


def test_sensors_without_velocities_and_explicit_start() -> None:
    env = _env(sensor_velocities=False, obs_mode="sensors")
    est = make_estimator("ukf", env, scheme="merwe", alpha=0.3)
    obs, info = env.reset(seed=1)
    truth = est.model.state_from_env(env)
    p0 = np.eye(96) * 1e-4
    np.testing.assert_allclose(est.reset(obs, info, state=truth, covariance=p0), truth, atol=1e-12)
    zero = np.zeros(24)
    for _ in range(20):
        obs, *_ = env.step(zero)
        x = est.update(obs, zero)
    err = np.abs(x - est.model.state_from_env(env))
    assert err[:36].max() < 0.005 and err[36:72].max() < 0.1  # m, m/s: the model settles into its own rest shape
