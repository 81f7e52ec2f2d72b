"""The measurement model h(x): the env's noiseless sensor observation, and its exact Jacobian."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import tensegrity_gym  # noqa: F401  (registers the envs)
from tensegrity_gym.dynamics.point_mass import PointMassModel
from tensegrity_gym.estimation.measurement import MeasurementModel
from tensegrity_gym.estimation.noise import measurement_covariance, orientation_variance

VARIANTS = [
    ("Tensegrity/SixBar-v0", {}),
    ("Tensegrity/SixBar-v0", {"variant": "center_payload", "preset": "center_payload"}),
]


def _moving_env(env_id: str, velocities: bool = True, **kwargs) -> gym.Env:
    env = gym.make(env_id, obs_mode="sensors", sensor_velocities=velocities, **kwargs)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, env.action_space.shape))
    return env


@pytest.mark.parametrize("env_id,kwargs", VARIANTS, ids=["six_bar", "center_payload"])
def test_h_of_the_true_state_is_the_envs_noiseless_sensor_observation(env_id, kwargs) -> None:
    env = _moving_env(env_id, **kwargs)
    obs = env.unwrapped._get_obs()
    model = PointMassModel.from_env(env)
    h = MeasurementModel.from_env(env, n_points=model.n_points)
    assert h.layout == {k: s for k, s in env.unwrapped.obs_layout("sensors").items() if k != "command"}
    z = h(model.state_from_env(env))
    assert z.shape == (h.nz,) == (obs.size - 2,)
    # Rod vectors: the node sites lie on each rod body's z axis, so only rounding separates them.
    np.testing.assert_allclose(z[h.layout["rod_vectors"]], obs[h.layout["rod_vectors"]], atol=1e-12)
    np.testing.assert_allclose(z[h.layout["rest_deviation"]], obs[h.layout["rest_deviation"]], atol=1e-12)
    np.testing.assert_allclose(z[h.layout["node_velocities"]], obs[h.layout["node_velocities"]], atol=1e-12)
    assert np.abs(obs[h.layout["node_velocities"]]).max() > 1e-3  # the robot does move


def test_h_without_velocities_and_its_checks() -> None:
    env = _moving_env("Tensegrity/SixBar-v0", velocities=False)
    h = MeasurementModel.from_env(env)
    assert h.nz == 18 + 24 and "node_velocities" not in h.layout
    x = PointMassModel.from_env(env, compile=False).state_from_env(env)
    np.testing.assert_allclose(h(x), env.unwrapped._get_obs()[:-2], atol=1e-12)
    with pytest.raises(ValueError, match=r"x must have shape \(96,\)"):
        h(x[:-1])
    with pytest.raises(ValueError, match=r"xs must have shape \(T, 96\)"):
        h.batch(x)
    with pytest.raises(ValueError, match="neutral_rest"):
        MeasurementModel(env.unwrapped.topology, 12, np.zeros(3))


@pytest.mark.parametrize("env_id,kwargs", VARIANTS, ids=["six_bar", "center_payload"])
def test_h_jacobian_and_batch_against_finite_differences(env_id, kwargs) -> None:
    env = _moving_env(env_id, **kwargs)
    model = PointMassModel.from_env(env)
    h = MeasurementModel.from_env(env, n_points=model.n_points)
    x = model.state_from_env(env)
    z, jac = h.jacobian(x)
    np.testing.assert_array_equal(z, h(x))
    eps = 1e-6
    fd = np.stack([(h(x + eps * e) - h(x - eps * e)) / (2 * eps) for e in np.eye(h.nx)], axis=1)
    np.testing.assert_allclose(jac, fd, atol=1e-7)
    xs = x + 0.01 * np.random.default_rng(1).standard_normal((7, h.nx))
    np.testing.assert_allclose(h.batch(xs), np.stack([h(xi) for xi in xs]), atol=1e-14)


def test_ekf_model_jacobian_against_finite_differences() -> None:
    """The A the EKF uses: the point-mass model's exact derivative of its step."""
    env = _moving_env("Tensegrity/SixBar-v0", preset="table_5_1", timestep=0.001, frame_skip=5)
    model = PointMassModel.from_env(env)
    x, u = model.state_from_env(env), np.full(model.nu, 0.3)
    _, a, _ = model.step_and_jacobians(x, u)
    eps = 1e-6
    fd = np.stack([(model.step(x + eps * e, u) - model.step(x - eps * e, u)) / (2 * eps) for e in np.eye(model.nx)], 1)
    np.testing.assert_allclose(a, fd, atol=2e-5 * max(1.0, np.abs(fd).max()))


def test_measurement_covariance_from_table_5_2() -> None:
    s = math.radians(5.0)
    v = orientation_variance(s)
    assert 0.98 * s**2 < v < s**2  # E[sin^2] / 2 of a Rayleigh tilt: just under s^2
    rng = np.random.default_rng(0)
    w = rng.normal(0, s, (200_000, 2))
    theta = np.linalg.norm(w, axis=1)
    assert v == pytest.approx(np.mean(np.sin(theta) ** 2) / 2, rel=0.01)
    # ... and what SensorNoise does: the noise along a direction perpendicular to the rod.
    from tensegrity_gym.wrappers import _rotate_randomly

    rod = np.array([0.6, 0.0, 0.8])
    noisy = _rotate_randomly(np.tile(rod, (200_000, 1)), s, rng)
    assert np.var(noisy @ np.array([0.0, 1.0, 0.0])) == pytest.approx(v, rel=0.02)
    assert np.var(noisy @ np.array([0.8, 0.0, -0.6])) == pytest.approx(v, rel=0.02)
    layout = {"rod_vectors": slice(0, 18), "rest_deviation": slice(18, 42), "node_velocities": slice(42, 78)}
    r = np.diag(measurement_covariance(layout))
    np.testing.assert_allclose(r[:18], v)
    np.testing.assert_allclose(r[18:42], 0.05**2)
    np.testing.assert_allclose(r[42:], 1.0)
    with pytest.raises(ValueError, match="node_velocity"):
        measurement_covariance(layout, node_velocity=0.0)
