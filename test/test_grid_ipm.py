"""
The banded interior-point method (te_planner.grid_ipm) against the conic solver on the
same convex problem: the seeds of multiple shooting, the coarse solves of a time_factor
search and the whole-grid solution shooting starts from are its answers.
"""

import numpy as np
import pytest

from te_planner import grid_ipm
from te_planner.direct import AT_NODES, DirectFailure, solve_direct
from te_planner.examples import panda_sine_waypoints, random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.pmp.ladder import FINE_SEED_INTERVALS, SEED_INTERVALS, seed_nodes
from te_planner.sampling import GridMotion


@pytest.fixture(scope='module')
def panda():
    return RobotModel.from_urdf_file(example_robot_urdf('panda_description/urdf/panda.urdf'))


def _cost(pd, motion, eps2):
    return motion.duration + eps2 * motion.energy(pd)


def _against_conic(pd, eps2, nodes):
    """(cost of the interior-point answer, cost of Clarabel's, the first's largest
    excess over a limit at its grid points)."""
    x = grid_ipm.solve_x(pd, eps2, nodes)
    assert x is not None, 'the interior-point method did not converge'
    ours = GridMotion(pd.s[nodes], x)
    ref = solve_direct(pd, eps2 ** 0.5, nodes=nodes)
    return _cost(pd, ours, eps2), _cost(pd, ref, eps2), float(np.max(ours.limit_excess(
        pd, AT_NODES)))


def _check(pd, eps2, nodes):
    J, J_ref, excess = _against_conic(pd, eps2, nodes)
    # the same optimum to the solvers' tolerances (Clarabel's gap is 1e-8 relative), never
    # worse than the conic solver's by more than that, and the limits kept at the nodes
    assert abs(J - J_ref) <= 1e-7 * J_ref, (J, J_ref)
    assert J <= J_ref * (1 + 1e-8), (J, J_ref)
    assert excess <= 1e-9


@pytest.mark.parametrize('eps2', [0.1, 1e-3, 1e-5, 1e-7])
def test_panda_seed_grids_against_the_conic_solver(panda, eps2):
    # the sine path rides the velocity limits near the time optimum; the walk has gravity
    # and torque-limit arcs
    names = panda.joint_names[:7]
    sub = panda.subset(names)
    for w in (panda_sine_waypoints(sub, 50), random_walk_waypoints(panda, names, 10, 3)):
        path = JointPath(w)
        pd = compute_path_dynamics(sub, path, path.grid(1000))
        for n in (SEED_INTERVALS, FINE_SEED_INTERVALS):
            _check(pd, eps2, seed_nodes(pd, n))


@pytest.mark.parametrize('eps2', [0.1, 1e-2, 1e-4])
def test_walk_on_its_refined_whole_grid_against_the_conic_solver(arm, eps2):
    # the built-in arm's 200-waypoint walk of 0.05 rad steps: a grid refined at its sharp
    # turns (intervals from 1e-6 to 1e-2), the whole grid as where shooting starts from
    # the direct solution
    w = np.cumsum(np.random.default_rng(2).uniform(-1, 1, (200, 2)) * 0.05, axis=0)
    path = JointPath(w)
    pd = compute_path_dynamics(arm, path, path.grid(1000))
    assert len(pd.s) > 2000
    _check(pd, eps2, np.arange(len(pd.s)))


def test_energy_weights(panda):
    names = panda.joint_names[:7]
    sub = panda.subset(names)
    path = JointPath(random_walk_waypoints(panda, names, 8, 5))
    pd = compute_path_dynamics(sub, path, path.grid(1000)).weighted(
        np.array([1.0, 4.0, 0.25, 1.0, 10.0, 0.1, 1.0]))
    _check(pd, 1e-3, seed_nodes(pd, SEED_INTERVALS))


def test_without_a_strictly_feasible_start_the_conic_solver_answers(arm):
    # the holding torque on a limit at a grid point: no interior point exists, so the
    # interior-point method declines and solve_on_nodes gives what the conic solver gives
    path = JointPath(np.array([[0.0, 0.0], [1.0, 0.5]]))
    pd = compute_path_dynamics(arm, path, path.grid(200))
    pd.g = pd.g.copy()
    pd.g[50, 0] = pd.tau_hi[0]
    nodes = seed_nodes(pd, SEED_INTERVALS)
    assert 50 in nodes
    assert grid_ipm.solve_x(pd, 0.01, nodes) is None
    try:
        ref = solve_direct(pd, 0.1, nodes=nodes)
    except DirectFailure as exc:
        with pytest.raises(DirectFailure, match=str(exc)[:20]):
            grid_ipm.solve_on_nodes(pd, 0.1, nodes=nodes)
        return
    np.testing.assert_array_equal(grid_ipm.solve_on_nodes(pd, 0.1, nodes=nodes).x, ref.x)


def test_where_it_does_not_converge_the_conic_solver_answers(arm, monkeypatch):
    path = JointPath(np.array([[0.0, 0.0], [1.0, 0.5], [0.3, 1.2]]))
    pd = compute_path_dynamics(arm, path, path.grid(400))
    nodes = seed_nodes(pd, SEED_INTERVALS)
    monkeypatch.setattr(grid_ipm, 'MAX_ITERATIONS', 3)
    assert grid_ipm.solve_x(pd, 0.01, nodes) is None
    np.testing.assert_array_equal(grid_ipm.solve_on_nodes(pd, 0.1, nodes=nodes).x,
                                  solve_direct(pd, 0.1, nodes=nodes).x)
