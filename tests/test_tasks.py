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
