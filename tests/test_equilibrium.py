"""Settled rest on flat ground (preset Table 4.3): tensions, contacts, penetration, energy."""

import mujoco
import numpy as np
import pytest

from tensegrity_gym.equilibrium import rest_states
from tensegrity_gym.mjcf import build_model
from tensegrity_gym.params import get_preset
from tensegrity_gym.physics import TensegrityPhysics
from tensegrity_gym.topology import make_topology

PRESET = get_preset("table_4_3")


def resting(variant="six_bar", face=0, params=PRESET):
    topology = make_topology(variant)
    model = build_model(topology, params)
    data = mujoco.MjData(model)
    rest = rest_states(variant, params)
    data.qpos[:] = rest.qpos[face]
    data.act[:] = rest.act
    mujoco.mj_forward(model, data)
    return model, data, TensegrityPhysics(model, data, topology), rest


@pytest.mark.parametrize("face", range(8))
def test_rest_on_every_face(face):
    model, data, ph, rest = resting(face=face)
    tensions = ph.cable_tensions()
    assert tensions.min() >= 0
    np.testing.assert_allclose(tensions, 50.0, rtol=0.25)
    # Three ground contacts, at the nodes of the base face.
    assert sorted(ph.contact_nodes().tolist()) == sorted(rest.faces[face].tolist())
    assert ph.ground_penetration() <= 2e-3
    assert ph.body_penetration() == 0.0


def test_rest_is_an_equilibrium_and_energy_never_grows():
    model, data, ph, _ = resting()
    start = ph.node_positions().copy()
    energy = [ph.mechanical_energy()]
    for _ in range(1000):  # 2 s, zero control
        mujoco.mj_step(model, data)
        energy.append(ph.mechanical_energy())
        assert ph.body_penetration() == 0.0
    mujoco.mj_forward(model, data)
    assert np.abs(ph.node_positions() - start).max() < 1e-4
    assert np.max(np.diff(energy)) < 1e-6


def test_energy_never_grows_after_a_kick():
    model, data, ph, _ = resting()
    rng = np.random.default_rng(0)
    data.qvel[:] = rng.normal(0, 0.3, model.nv)
    mujoco.mj_forward(model, data)
    energy = [ph.mechanical_energy()]
    for _ in range(1500):
        mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
        energy.append(ph.mechanical_energy())
    energy = np.array(energy)
    # Passive system: total energy may only fall (tolerance: integrator round-off, 1 mJ).
    assert np.max(energy[1:] - np.minimum.accumulate(energy)[:-1]) < 1e-3
    assert energy[-1] < energy[0]


def test_zero_gravity_shape_is_the_closed_form_equilibrium():
    rest = rest_states("six_bar", PRESET)
    topology = make_topology("six_bar")
    closed_form = topology.node_positions(PRESET.rod_length)
    np.testing.assert_allclose(rest.shape, closed_form, atol=1e-4)


def test_rest_height_and_caching():
    a = rest_states("six_bar", PRESET)
    assert a is rest_states("six_bar", PRESET)
    assert 0.2 < a.com_height.mean() < 0.3
    assert np.ptp(a.com_height) < 1e-4  # all faces are equivalent


@pytest.mark.parametrize("variant", ["six_bar_paired", "six_bar_underactuated", "center_payload"])
def test_other_variants_settle(variant):
    params = get_preset("center_payload" if variant == "center_payload" else "table_4_3")
    model, data, ph, _ = resting(variant, params=params)
    assert ph.cable_tensions().min() > 0
    assert ph.ground_penetration() <= 2e-3
    assert ph.body_penetration() == 0.0
    assert len(ph.contact_nodes()) == 3
