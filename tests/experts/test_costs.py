"""The rolling cost's height term on sloped ground: measured above the ground below the CoM; its
value-only evaluation and its cached Hessian blocks."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("casadi")

import tensegrity_gym  # noqa: E402,F401  (registers the envs)
from experts.costs import RollingCost, RollingWeights  # noqa: E402
from tensegrity_gym.dynamics.point_mass import PointMassModel  # noqa: E402


def test_height_penalty_uses_the_height_above_an_incline_with_its_jacobian():
    env = gym.make("Tensegrity/SixBar-v0", terrain="incline", incline_deg=10.0)
    env.reset(seed=0)
    model = PointMassModel.from_env(env, compile=False)
    x = model.state_from_env(env)
    x[model.nx // 2 :] = 0.0  # at rest
    x[0 : model.nx // 2 : 3] += 1.5  # 1.5 m up the slope: 0.26 m higher in absolute z
    z, Jz = model.com_height(x)
    absolute = model.com_position(x)[0][2]
    assert absolute - z == pytest.approx(1.5 * np.tan(np.radians(10.0)), abs=0.02)
    weights = RollingWeights(velocity=0.0, shape=0.0, height=2000.0, input=0.0)
    cost = RollingCost(model, np.zeros(0), min_height=z + 0.01, weights=weights)
    cost.neutral = model.rest_lengths(x)[0]
    l, g, _ = cost.terminal(x)
    assert l == pytest.approx(2000.0 * 0.01**2, rel=1e-9)  # 1 cm below the floor of the height above ground
    np.testing.assert_allclose(g, -2 * 2000.0 * 0.01 * Jz, rtol=1e-9, atol=1e-12)
    flat = RollingCost(PointMassModel.from_env(env, terrain=None, compile=False), cost.neutral, z + 0.01, weights)
    assert flat.terminal(x)[0] == 0.0  # a flat-ground cost sees the absolute height, 0.25 m above the floor


def test_value_only_stage_and_terminal_are_the_full_costs_values_and_the_hessian_follows_the_weights():
    env = gym.make("Tensegrity/SixBar-v0")
    env.reset(seed=0)
    model = PointMassModel.from_env(env, compile=False)
    x = model.state_from_env(env)
    x[model._v] = 0.2  # moving: 0.35 m/s horizontally, above the speed cap below
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, model.nu)
    z = model.com_position(x)[0][2]
    neutral = env.unwrapped.rest.act
    for weights in (RollingWeights(), RollingWeights(discount=0.9, max_speed=0.1)):
        for min_height in (0.5 * z, 2.0 * z):  # above the floor of the height term, and below it
            cost = RollingCost(model, neutral, min_height, weights)
            for k in (0, 3):
                assert cost.stage_value(x, u, k) == cost.stage(x, u, k).l
                assert cost.terminal_value(x, k) == cost.terminal(x, k)[0]
            Jr, Jz = model.rest_lengths(x)[1], model.com_position(x)[1][2]
            for shape in (weights.shape, 2.0 * weights.shape):  # the cached blocks follow a weight change
                cost.w = dataclasses.replace(cost.w, shape=shape, max_speed=None, discount=1.0)
                H = cost.stage(x, u, 0).lxx
                expected = 2 * shape * (Jr.T @ Jr)
                if min_height > z:
                    expected = expected + 2 * cost.w.height * np.outer(Jz, Jz)
                np.testing.assert_array_equal(H, expected)
                assert not H.flags.writeable  # shared by the knots: read-only
