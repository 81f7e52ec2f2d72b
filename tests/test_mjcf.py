import mujoco
import numpy as np
import pytest

from tensegrity_gym.mjcf import build_mjcf, build_model, neutral_rest_lengths, rest_length_bounds
from tensegrity_gym.params import get_preset
from tensegrity_gym.terrain import Terrain
from tensegrity_gym.topology import center_payload, make_topology, six_bar

PRESET = get_preset("table_4_3")


def test_state_is_the_thesis_96_dimensional_tangent():
    m = build_model(six_bar(), PRESET)
    assert (m.nq, m.nv, m.na, m.nu) == (42, 36, 24, 24)
    assert 2 * m.nv + m.na == 96


def test_cables_pull_only_with_series_stiffness():
    m = build_model(six_bar(), PRESET)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    length = d.ten_length[0]
    for rest, expected in [(length - 0.1, 400 * 0.1), (length + 0.05, 0.0)]:
        d.act[0] = rest
        mujoco.mj_forward(m, d)
        assert -d.actuator_force[0] == pytest.approx(expected, abs=1e-6)


def test_rest_length_bounds_and_neutral():
    t = six_bar()
    lo, hi = rest_length_bounds(t, PRESET)
    rest = neutral_rest_lengths(t, PRESET)
    assert np.all(lo < rest) and np.all(rest < hi)
    np.testing.assert_allclose(rest, 0.6 * 0.6124 - 50 / 400, atol=1e-4)
    m = build_model(t, PRESET)
    np.testing.assert_allclose(m.actuator_actrange[:, 0], lo)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], PRESET.max_cable_speed)


def test_passive_cables_of_the_underactuated_robot_have_fixed_rest_lengths():
    t = make_topology("six_bar_underactuated")
    m = build_model(t, PRESET)
    assert m.na == 6
    passive = np.setdiff1d(np.arange(24), t.actuated_cables)
    rest = m.actuator_biasprm[passive, 0] / -m.actuator_biasprm[passive, 1]
    np.testing.assert_allclose(rest, neutral_rest_lengths(t, PRESET)[passive])


def test_contact_time_constant_is_two_timesteps():
    m = build_model(six_bar(), PRESET, timestep=0.001)
    np.testing.assert_allclose(m.geom_solref[:, 0], 0.002)


def test_bent_rods_of_the_center_payload():
    t = center_payload(rod_bend_deg=135)
    m = build_model(t, get_preset("center_payload"))
    assert m.ngeom == 1 + 12 + 1  # floor, two capsules per rod, payload
    assert m.body("payload").mass == pytest.approx(0.9)
    assert "i12" in build_mjcf(t, get_preset("center_payload"))


def test_inner_rest_lengths_must_fit_their_range():
    with pytest.raises(ValueError, match="inner_rest_length_range"):
        build_mjcf(center_payload(), get_preset("center_payload").replace(inner_pretension=60.0))


@pytest.mark.parametrize("kind", ["flat", "incline", "rough"])
def test_terrains_compile(kind):
    m = build_model(six_bar(), PRESET, Terrain(kind))
    assert m.geom("floor").id == 0


def test_rolling_friction_switches_to_six_dimensional_contacts():
    m = build_model(six_bar(), PRESET.replace(rolling_friction=0.002))
    assert m.geom_condim[0] == 6 and m.geom_friction[0, 2] == pytest.approx(0.002)
    assert build_model(six_bar(), PRESET).geom_condim[0] == 3
