import numpy as np
import pytest

from te_planner.path import JointPath

from conftest import ARM_PATHS


@pytest.mark.parametrize('name', sorted(ARM_PATHS))
def test_passes_through_waypoints_in_order(name):
    w = np.array(ARM_PATHS[name])
    path = JointPath(w)
    np.testing.assert_allclose(path(path.knots), w, atol=1e-12)
    assert np.all(np.diff(path.knots) > 0)


def test_c2_at_the_knots():
    rng = np.random.default_rng(3)
    w = np.cumsum(rng.normal(size=(7, 3)), axis=0)
    path = JointPath(w)
    for kn in path.knots[1:-1]:
        for order in (0, 1, 2):
            left, right = path(kn - 1e-9, order), path(kn + 1e-9, order)
            np.testing.assert_allclose(left, right, atol=1e-6)


def test_grid_holds_every_knot_and_clusters_at_the_ends():
    path = JointPath(ARM_PATHS['s_curve'])
    grid = path.grid(400)
    assert set(np.round(path.knots, 12)) <= set(np.round(grid, 12))
    h = np.diff(grid)
    assert h[0] < 0.01 * h[len(h) // 2] and h[-1] < 0.01 * h[len(h) // 2]
    assert abs(len(h) - 400) < 20


def test_rejects_equal_consecutive_waypoints():
    with pytest.raises(ValueError, match='waypoints 1 and 2 are equal'):
        JointPath([[0, 0], [1, 1], [1, 1]])
