"""physics.py read-outs against their plain-numpy definitions, bit for bit (the env's step relies on them)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import tensegrity_gym  # noqa: F401
from tensegrity_gym.physics import cable_tensions


def _reference_tensions(length, velocity, rest, k, d, max_tension):
    t = k * (length - rest)
    t += d * velocity
    return np.minimum(np.maximum(t, 0.0), max_tension)


def test_cable_tensions_is_the_clipped_spring_damper_bit_for_bit():
    rng = np.random.default_rng(0)
    n = 24
    length, rest = rng.uniform(0.3, 0.5, (2, n))
    velocity = rng.normal(0.0, 0.5, n)
    k, d = np.full(n, 400.0), np.full(n, 5.0)
    max_tension = np.full(n, 60.0)
    max_tension[3] = 0.0  # a snapped cable: no tension at all
    velocity[5] = np.nan  # NaN propagates, as np.minimum / np.maximum do
    got = cable_tensions(length, velocity, rest, k, d, max_tension)
    want = _reference_tensions(length, velocity, rest, k, d, max_tension)
    assert np.array_equal(got, want, equal_nan=True) and np.isnan(got[5]) and got[3] == 0.0
    assert ((got[~np.isnan(got)] >= 0) & (got[~np.isnan(got)] <= max_tension[~np.isnan(got)])).all()
    batch = cable_tensions(np.tile(length, (3, 1)), np.tile(velocity, (3, 1)), np.tile(rest, (3, 1)), k, d, max_tension)
    assert np.array_equal(batch, np.tile(want, (3, 1)), equal_nan=True)  # (N, C) batches broadcast the same way


def test_ground_penetration_and_node_positions_match_numpy_definitions():
    env = gym.make("Tensegrity/CenterPayload-v0").unwrapped  # rods and a payload: some contacts may not be floor ones
    env.reset(seed=0)
    ph, data = env.physics, env.data
    rng = np.random.default_rng(1)
    seen = 0
    for _ in range(60):
        env.step(rng.uniform(-1, 1, env.action_space.shape))
        c = data.contact
        floor = (c.geom == ph.floor).any(axis=1)
        want = max(0.0, -float(c.dist[floor].min())) if floor.any() else 0.0
        got = ph.ground_penetration()
        assert type(got) is float and got == want
        seen += int(floor.any())
        assert np.array_equal(ph.node_positions(), data.site_xpos[ph.node_sites])
    assert seen > 0  # the robot stood on the floor
