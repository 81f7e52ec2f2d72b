"""benchmarks/drop_test.py and benchmarks/terrain.py: physics checks of one drop, short runs with
resume, the tables, and the argument checks."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from benchmark_scripts import load_benchmark


def test_random_rotations_are_rotations_and_seeded():
    b = load_benchmark("drop_test")
    r = b.random_rotation(np.random.default_rng(3))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_array_equal(r, b.random_rotation(np.random.default_rng(3)))


def test_one_drop_is_honest():
    """0.5 m onto flat ground: touchdown after the free fall, energy only dissipated, finite."""
    b = load_benchmark("drop_test")
    env = b.make_env("SixBar")
    r = b.drop(env, 0.5, seed=0, speed=1.0, after=0.5)
    assert r["finite"]
    assert r["touchdown_s"] == pytest.approx(math.sqrt(2 * 0.5 / 9.81), abs=0.01)  # lowest point starts 0.5 m up
    # Release energy: m g (drop height) + kinetic, relative to the settled robot (CoM ~ rest height up).
    mass = env.unwrapped.physics.total_mass
    assert r["energy_release_j"] == pytest.approx(mass * (9.81 * 0.5 + 0.5 * 1.0**2), rel=0.15)
    assert r["energy_gain_fraction"] < 1e-3 and r["energy_left_1s_fraction"] != r["energy_left_1s_fraction"]  # nan: < 1 s
    assert 0 < r["peak_penetration_mm"] < 10 and r["peak_tension_n"] <= r["max_tension_n"]
    assert r["peak_node_g"] > 10 and math.isnan(r["peak_payload_g"])


def test_drop_benchmark_runs_and_tabulates(tmp_path):
    b = load_benchmark("drop_test")
    argv = ["--variants", "CenterPayload", "--heights", "0.5", "--drops", "1", "--after", "0.3", "--no-stiffness",
            "--no-timestep", "--out", str(tmp_path)]
    assert b.main(argv) == 0
    rows = list(csv.DictReader((tmp_path / "runs.csv").open()))
    assert len(rows) == 1 and rows[0]["finite"] == "True" and float(rows[0]["peak_payload_g"]) > 1
    assert "| variant | CenterPayload |" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "peaks_vs_height.png").exists() and (tmp_path / "com_tracks.png").exists()


@pytest.mark.parametrize("argv, match", [(["--heights", "0"], "--heights"), (["--speed", "-1"], "--speed")])
def test_drop_benchmark_rejects_bad_arguments(argv, match, capsys):
    b = load_benchmark("drop_test")
    with pytest.raises(SystemExit):
        b.main(argv)
    assert match in capsys.readouterr().err


def test_terrain_benchmark_short_run_resumes(tmp_path):
    b = load_benchmark("terrain")
    argv = ["--variants", "SixBar", "--angles", "5", "--directions", "up", "--seeds", "1", "--seconds", "0.05",
            "--no-held-out", "--horizon", "3", "--models", "flat", "--out", str(tmp_path)]
    assert b.main(argv) == 0
    rows = list(csv.DictReader((tmp_path / "runs.csv").open()))
    assert [(r["model"], r["terrain"], r["direction"], r["horizon"]) for r in rows] == [("flat", "incline", "up", "3")]
    assert b.main(argv) == 0  # resumed: nothing new
    assert len(list(csv.DictReader((tmp_path / "runs.csv").open()))) == 1
    assert "| incline | SixBar (24) | flat | incline | 5 | up | 3 | 1 |" in (tmp_path / "table.md").read_text()


def test_above_ground_height_is_the_models_com_height():
    pytest.importorskip("casadi")
    import gymnasium as gym

    import tensegrity_gym  # noqa: F401

    b = load_benchmark("terrain")
    env = gym.make("Tensegrity/SixBar-v0", terrain="incline", incline_deg=10.0)
    env.reset(seed=0)
    expert = b.make_expert(env, "terrain", horizon=3)
    view, model = expert.cost.model, expert.model
    assert isinstance(view, b.AboveGroundHeight) and not isinstance(model, b.AboveGroundHeight)
    x = model.state_from_env(env)
    c, jac = view.com_position(x)
    # The model's CoM is MuJoCo's (symmetric capsules), the ground below it the same plane.
    assert c[2] == pytest.approx(env.unwrapped.com_height, abs=1e-9)
    slope = math.tan(math.radians(10.0))
    com = model.com_position(x)[0]
    assert c[2] == pytest.approx(com[2] - slope * com[0], abs=1e-12)
    np.testing.assert_allclose(jac[2], model.com_position(x)[1][2] - slope * model.com_position(x)[1][0], atol=1e-12)
    np.testing.assert_array_equal(jac[:2], model.com_position(x)[1][:2])
