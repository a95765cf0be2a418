"""
The banded interior-point method (te_planner.grid_ipm) against the conic solver on the
same convex problem: the seeds of multiple shooting, the coarse solves of a time_factor
search and the whole-grid solution shooting starts from are its answers.
"""

import numpy as np
import pytest

from te_planner import grid_ipm
from te_planner.baseline import solve_time_optimal
from te_planner.direct import AT_NODES, DirectFailure, solve_direct
from te_planner.examples import panda_sine_waypoints, random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.pmp.ladder import FINE_SEED_INTERVALS, SEED_INTERVALS, seed_nodes
from te_planner.sampling import CHECK_POINTS, LIMIT_TOLERANCE, GridMotion


@pytest.fixture(scope='module')
def panda():
    return RobotModel.from_urdf_file(example_robot_urdf('panda_description/urdf/panda.urdf'))


def _objective(pd, nodes, x, eps2):
    """The convex problem's cost of x (direct.py's transcription): sum over the intervals
    of h (1 + eps^2 |tau_mid|^2) / ((sqrt(x_k) + sqrt(x_k+1)) / 2)."""
    s = pd.s[nodes]
    h = np.diff(s)
    m, b, g = pd.evaluate(0.5 * (s[:-1] + s[1:]))
    tau = m * (np.diff(x) / (2 * h))[:, None] + b * (0.5 * (x[:-1] + x[1:]))[:, None] + g
    v = 0.5 * (np.sqrt(x[:-1]) + np.sqrt(x[1:]))
    return float(np.sum(h * (1.0 + eps2 * np.sum(tau ** 2, axis=1)) / v))


def _check(pd, eps2, nodes):
    x = grid_ipm.solve_x(pd, eps2, nodes)
    assert x is not None, 'the interior-point method did not converge'
    ref = solve_direct(pd, eps2 ** 0.5, nodes=nodes)
    f, f_ref = _objective(pd, nodes, x, eps2), _objective(pd, nodes, ref.x, eps2)
    # both stop at a relative duality gap of 1e-8: the same optimum to within that, and
    # this one's answer keeps the limits at the nodes (strictly: it is an interior point)
    assert abs(f - f_ref) <= 3e-8 * f_ref, (f, f_ref)
    assert float(np.max(GridMotion(pd.s[nodes], x).limit_excess(pd, AT_NODES))) <= 0.0
    # the motions' costs (exact times, Gauss quadrature of the torque) agree too
    J = [m.duration + eps2 * m.energy(pd) for m in (GridMotion(pd.s[nodes], x), ref)]
    assert abs(J[0] - J[1]) <= 1e-5 * J[1], J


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


@pytest.mark.parametrize('case', ['panda 1e-4', 'panda 1e-5', 'arm walk', 'arm walk 150'])
def test_within_limits_against_the_conic_solver(panda, arm, case):
    """
    solve_within_limits (pmp's fallback answer, from the TOPP-RA motion as the planner
    starts it) against solve_direct with exact_limits (method direct's): the same problem
    and check rounds, so the same motion to the solvers' tolerances, and it keeps the
    limits inside every interval (checked here at CHECK_POINTS, independently of the
    rounds' own record). The cases need 1-3 check rounds (a Panda walk near the time
    optimum; the built-in arm's walks refined at their sharp turns). On the 150-waypoint
    walk the method does not converge from the TOPP-RA motion and does from the maximum
    velocity curve.
    """
    if case.startswith('panda'):
        names = panda.joint_names[:7]
        model, w, eps = (panda.subset(names), random_walk_waypoints(panda, names, 40, 1),
                         float(case.split()[1]) ** 0.5)
    else:
        k, seed = (150, 2) if case.endswith('150') else (200, 3)
        model, eps = arm, 0.03
        w = np.cumsum(np.random.default_rng(seed).uniform(-0.05, 0.05, (k, 2)), axis=0)
    path = JointPath(w)
    pd = compute_path_dynamics(model, path, path.grid(1000))
    topp = solve_time_optimal(path, pd)
    ref = solve_direct(pd, eps, exact_limits=True)
    m = grid_ipm.solve_within_limits(pd, eps, start=topp)
    assert m.check_rounds >= 1 and ref.check_rounds >= 1, (m.check_rounds, ref.check_rounds)
    # the rounds' rows alone keep the limits (rows wrong inside the intervals leave the
    # last round beyond one, and the motion slowed uniformly to keep it)
    assert m.slowed == 1.0 and ref.slowed == 1.0, (m.slowed, ref.slowed)
    J = [x.duration + eps ** 2 * x.energy(pd) for x in (m, ref)]
    assert abs(J[0] - J[1]) <= 1e-6 * J[1], J
    # (limit_excess is also the attribute the rounds set: the method called on the class)
    assert float(np.max(GridMotion.limit_excess(m, pd, CHECK_POINTS))) <= LIMIT_TOLERANCE
    # with the rounds' points held back, the limits at the grid points alone give a
    # faster motion (the rounds bind)
    x0 = grid_ipm.solve_x(pd, eps ** 2, np.arange(len(pd.s)))
    assert GridMotion(pd.s, x0).duration < m.duration


def test_the_fallback_answer(arm, monkeypatch):
    """Where every pmp strategy fails, direct answers by the banded method (the same
    motion as method direct's, the conic solver's); where the banded method does not
    converge either, by the conic solver (bit for bit method direct's)."""
    import te_planner.pmp
    from te_planner.planner import Planner, PlannerSettings

    def fails(*args, **kwargs):
        raise te_planner.pmp.PmpFailure('failed (the test)')
    monkeypatch.setattr(te_planner.pmp, 'solve', fails)
    monkeypatch.setattr(te_planner.pmp.ladder, 'from_direct', fails)
    w = np.cumsum(np.random.default_rng(1).uniform(-0.05, 0.05, (40, 2)), axis=0)
    settings = PlannerSettings(planning_timeout=60.0)
    direct = Planner(arm).plan(arm.joint_names, w, 0.1, 'direct', settings)
    assert direct.success and direct.diagnostics['direct_solver'] == 'conic solver'
    r = Planner(arm).plan(arm.joint_names, w, 0.1, 'pmp', settings)
    assert r.success and r.method == 'direct', r.message
    assert 'answered by direct (banded interior-point method)' in r.message, r.message
    assert r.diagnostics['direct_solver'] == 'banded interior-point method'
    assert r.cost == pytest.approx(direct.cost, rel=1e-6)
    monkeypatch.setattr(grid_ipm, 'WITHIN_LIMITS_ITERATIONS', 3)
    r = Planner(arm).plan(arm.joint_names, w, 0.1, 'pmp', settings)
    assert r.success and 'answered by direct (conic solver)' in r.message, r.message
    assert r.cost == direct.cost
