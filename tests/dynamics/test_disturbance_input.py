"""The models' disturbance input f(x, u, w) (thesis sec. 6.4): w adds to the clipped motor input,
the cable-speed limit still holds, and Bw is the exact derivative (point mass) or the MuJoCo one."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tensegrity_gym  # noqa: F401  (registers the envs)
from tensegrity_gym.dynamics.mujoco_model import MujocoModel
from tensegrity_gym.dynamics.point_mass import PointMassModel


def inputs(nu: int):
    """u with one input beyond the box (clipped) and one pushed past the cable-speed limit by w."""
    rng = np.random.default_rng(3)
    u, w = rng.uniform(-0.9, 0.9, nu), rng.uniform(-0.1, 0.1, nu)
    u[0], w[0] = 1.5, -0.05  # clip(u) = 1, u_eff = 0.95: B column zero, Bw column not
    u[1], w[1] = 0.97, 0.05  # u_eff = 1.02 > 1: both columns zero
    return u, w


@pytest.mark.parametrize("name, atol", [("point_mass", 1e-7), ("mujoco", 1e-5)])
def test_disturbance_jacobians_match_finite_differences(name, atol):
    env = gym.make("Tensegrity/SixBar-v0")
    env.reset(seed=0)
    model = PointMassModel.from_env(env) if name == "point_mass" else MujocoModel(env)
    assert model.nw == model.nu
    x = model.state_from_env(env)
    u, w = inputs(model.nu)
    A, B, Bw = model.jacobians_uw(x, u, w)
    eps = 1e-6

    def fd(f):
        return np.stack([model.diff(f(e), f(-e)) / (2 * eps) for e in eps * np.eye(model.nu)], axis=1)

    np.testing.assert_allclose(B, fd(lambda e: model.step(x, u + e, w)), rtol=0, atol=atol)
    np.testing.assert_allclose(Bw, fd(lambda e: model.step(x, u, w + e)), rtol=0, atol=atol)
    assert np.all(B[:, :2] == 0.0) and np.all(Bw[:, 1] == 0.0) and np.abs(Bw[:, 0]).max() > 1e-4
    np.testing.assert_array_equal(B[:, 2:], Bw[:, 2:])  # elsewhere w enters exactly like u
    # No disturbance: the plain step; the disturbance is added after clipping u.
    same = 1e-12 if name == "point_mass" else 1e-9  # (MuJoCo: the solver's warm start)
    np.testing.assert_allclose(model.step(x, u, None), model.step(x, u), rtol=0, atol=same)
    np.testing.assert_allclose(model.step(x, u, np.zeros(model.nu)), model.step(x, u), rtol=0, atol=same)
    np.testing.assert_allclose(model.step(x, np.clip(u, -1, 1) + w), model.step(x, u, w), rtol=0, atol=same)


def test_point_mass_disturbance_jacobians_batch_and_default():
    env = gym.make("Tensegrity/SixBar-v0")
    env.reset(seed=0)
    model = PointMassModel.from_env(env)
    x = model.state_from_env(env)
    u, w = inputs(model.nu)
    A, B, Bw = model.jacobians_uw(np.stack([x, x]), np.stack([u, u]), np.stack([w, np.zeros_like(w)]))
    a, b, bw = model.jacobians_uw(x, u, w)
    np.testing.assert_allclose(A[0], a, atol=1e-12)
    np.testing.assert_allclose(B[0], b, atol=1e-12)
    np.testing.assert_allclose(Bw[0], bw, atol=1e-12)
    a0, b0, bw0 = model.jacobians_uw(x, u)  # w None = zero
    np.testing.assert_allclose(Bw[1], bw0, atol=1e-12)
    np.testing.assert_allclose(b0[:, 1:], model.jacobians(x, u)[1][:, 1:], atol=1e-12)
