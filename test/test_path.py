import numpy as np
import pytest

from te_planner.path import TURN_INTERVALS, JointPath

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


def _worst_turn_ratio(path, grid):
    """The largest interval length over the least turning length |q'| / |q''| at its ends
    and middle, computed here from the spline's derivatives."""
    a, b = grid[:-1], grid[1:]
    rho = [np.linalg.norm(path(s, 1), axis=1) / np.linalg.norm(path(s, 2), axis=1)
           for s in (a, 0.5 * (a + b), b)]
    return float(np.max((b - a) / np.min(rho, axis=0)))


def test_the_grid_resolves_sharp_turns():
    """
    A random walk of 0.05 rad steps turns nearly straight back at some waypoints (|q'| of
    the chord-length spline down to 0.005): the grid has at least TURN_INTERVALS intervals
    per turning length there for every 1000 intervals asked for, so twice as many on a
    grid of twice the size; a smooth path's grid is not refined at all.
    """
    w = np.cumsum(np.random.default_rng(0).uniform(-1, 1, (200, 2)) * 0.05, axis=0)
    path = JointPath(w)
    plain = path.grid(1000, per_turn=0)
    assert _worst_turn_ratio(path, plain) > 10.0          # the turns are sharp
    for n in (1000, 2000):
        grid = path.grid(n)
        assert _worst_turn_ratio(path, grid) <= 1000.0 / (TURN_INTERVALS * n) * (1 + 1e-12)
        assert set(np.round(path.grid(n, per_turn=0), 12)) <= set(np.round(grid, 12))
    assert len(path.grid(1000)) < 3 * len(plain)
    smooth = JointPath(ARM_PATHS['s_curve'])
    np.testing.assert_array_equal(smooth.grid(1000), smooth.grid(1000, per_turn=0))
