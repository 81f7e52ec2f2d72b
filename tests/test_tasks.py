import math

import numpy as np
import pytest

from tensegrity_gym.tasks import HeadingTask, WaypointTask


def test_heading_task_fixed_and_random():
    rng = np.random.default_rng(0)
    t = HeadingTask(math.pi / 2)
    t.reset(rng)
    np.testing.assert_allclose(t.command(np.zeros(2)), [0, 1], atol=1e-12)
    r = HeadingTask()
    headings = set()
    for _ in range(5):
        r.reset(rng)
        headings.add(round(r.heading, 6))
        assert np.linalg.norm(r.command(np.zeros(2))) == pytest.approx(1.0)
    assert len(headings) == 5
    r.reset(rng, {"heading": 0.0})
    np.testing.assert_allclose(r.command(np.zeros(2)), [1, 0])


def test_waypoints_advance_in_order_and_finish():
    t = WaypointTask([(1, 0), (1, 1)], radius=0.2)
    t.reset(np.random.default_rng(0))
    np.testing.assert_allclose(t.command(np.array([0.0, 0.0])), [1, 0])
    t.update(np.array([0.9, 0.05]))
    assert t.goal_index == 1 and not t.done
    np.testing.assert_allclose(t.command(np.array([1.0, 0.0])), [0, 1])
    t.update(np.array([1.0, 0.95]))
    assert t.done
    assert np.linalg.norm(t.command(np.array([1.0, 1.0]))) == pytest.approx(1.0)


def test_bad_waypoints():
    with pytest.raises(ValueError, match="waypoints must be"):
        WaypointTask([])
    with pytest.raises(ValueError, match="waypoint_radius"):
        WaypointTask([(0, 1)], radius=0)


def test_heading_correction_steers_back_to_the_start_line_with_hysteresis():
    task = HeadingTask(0.0, line_tolerance=0.05, lookahead=0.3)
    task.reset(np.random.default_rng(0))
    np.testing.assert_allclose(task.command(np.array([0.0, 0.0])), [1.0, 0.0])  # fixes the line through the start
    np.testing.assert_allclose(task.command(np.array([0.5, 0.04])), [1.0, 0.0])  # within tolerance
    c = task.command(np.array([0.5, 0.08]))  # 8 cm to the left: aim 30 cm ahead on the line
    np.testing.assert_allclose(c, np.array([0.3, -0.08]) / np.hypot(0.3, 0.08))
    assert task.correcting
    assert task.command(np.array([0.6, 0.03]))[1] < 0  # still correcting above half the tolerance
    np.testing.assert_allclose(task.command(np.array([0.7, 0.02])), [1.0, 0.0])
    assert not task.correcting


def test_heading_correction_in_the_env_and_its_errors():
    import gymnasium as gym

    with pytest.raises(ValueError, match="heading_correction"):
        gym.make("Tensegrity/SixBar-v0", heading_correction=-1.0)
    env = gym.make("Tensegrity/SixBar-v0", heading=0.0, heading_correction=0.05)
    _, info = env.reset(seed=0)
    np.testing.assert_allclose(info["command"], [1.0, 0.0])
