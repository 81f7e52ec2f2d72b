import math

import numpy as np
import pytest

from tensegrity_gym.terrain import Terrain


def test_incline_height():
    t = Terrain("incline", incline_deg=10)
    assert t.height_at(2.0, -3.0) == pytest.approx(2.0 * math.tan(math.radians(10)))
    assert Terrain().height_at(5.0, 5.0) == 0.0


def test_rough_heights_are_seeded_and_bounded():
    a, b, c = Terrain("rough", rough_seed=1), Terrain("rough", rough_seed=1), Terrain("rough", rough_seed=2)
    assert np.array_equal(a.heights(), b.heights()) and not np.array_equal(a.heights(), c.heights())
    h = [a.height_at(x, y) for x, y in np.random.default_rng(0).uniform(-5, 5, (200, 2))]
    assert 0.0 <= min(h) and max(h) <= a.rough_height and np.std(h) > 0.002


@pytest.mark.parametrize(
    "kwargs, match",
    [({"kind": "ice"}, "terrain must be one of"), ({"incline_deg": -1}, "incline_deg"), ({"rough_height": 0}, "rough_height")],
)
def test_bad_terrain(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Terrain(**kwargs)
