"""
Paths that turn straight back (A, B, A; a there-and-back list; collinear waypoints that
reverse): the arm stops at the reversal waypoint and the pieces between are planned from
rest to rest. pmp answers them, at the optimum of the same pieces by an independent
converged direct solve, and the published samples are the motion: at rest at the
reversal, effort = inverse dynamics, accelerations = the derivative of the velocities.

Paths that nearly turn back (a sharp turn; a random walk's waypoints) are not split: the
spline's tangent |q'(s)| nearly vanishes there, and pmp plans through them.
"""

import time

import numpy as np
import pytest

from te_planner.examples import random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.path import JointPath, reversals
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.planner import Planner, PlannerSettings
from te_planner.pmp import multiple
from te_planner.pmp.ladder import (FINE_SEED_INTERVALS, SEED_INTERVALS, SEED_TURN_SPAN,
                                   Problem, seed_nodes)

from conftest import ARM_PATHS, direct_converged

A, B, C = [0.0, 0.0], [1.0, 0.5], [0.5, 0.2]
CASES = {
    'A, B, A': [A, B, A],
    'there and back': [A, C, B, C, A],
    'collinear, back half way': [A, B, [0.5, 0.25]],
    'two reversals': [A, B, [0.5, 0.25], [1.5, 0.75]],
}
PERIOD = 0.001


def test_reversals_are_found():
    assert reversals(CASES['A, B, A']) == [1]
    assert reversals(CASES['there and back']) == [2]
    assert reversals(CASES['collinear, back half way']) == [1]
    assert reversals([A, B, [2.0, 0.9]]) == []           # a bend, not a reversal
    assert reversals([A, B, [2.0, 1.0]]) == []           # straight on


def _check_smooth_samples(model, r, away=slice(None)):
    """Effort = inverse dynamics, torques within the limits, accelerations = the central
    difference of the velocities (within 5 % of the largest) at the inner samples where
    away holds (default: all)."""
    tr = r.trajectory
    ref = np.array([model.rnea(*x) for x in zip(tr.q, tr.qd, tr.qdd)])
    np.testing.assert_allclose(tr.tau, ref, atol=1e-8)
    assert np.all(np.abs(tr.tau) <= model.torque_limits * (1 + 1e-6))
    diff = (tr.qd[2:] - tr.qd[:-2]) / (tr.t[2:] - tr.t[:-2])[:, None]
    err = np.max(np.abs(diff - tr.qdd[1:-1])[away]) / np.max(np.abs(tr.qdd))
    assert err < 0.05, err


def _check_samples(model, r, waypoints):
    tr = r.trajectory
    assert tr.t[0] == 0.0 and np.all(np.diff(tr.t) > 0)
    np.testing.assert_allclose(np.diff(tr.t)[:-1], PERIOD, atol=1e-12)
    np.testing.assert_allclose(tr.q[0], waypoints[0], atol=1e-12)
    np.testing.assert_allclose(tr.q[-1], waypoints[-1], atol=1e-12)
    # accelerations: the central difference of the velocities, except across a reversal,
    # where the acceleration jumps (two pieces from rest)
    t_stop = r.motion.starts[1:-1]
    mid = 0.5 * (tr.t[2:] + tr.t[:-2])
    _check_smooth_samples(model, r,
                          np.all(np.abs(mid[:, None] - t_stop[None, :]) > 2 * PERIOD, axis=1))
    # at rest at each reversal waypoint
    s, sd, _ = r.motion.state(t_stop)
    np.testing.assert_array_equal(sd, 0.0)
    w = np.asarray(waypoints, dtype=float)
    for k, sk in zip(reversals(w), s):
        np.testing.assert_allclose(r.path(sk), w[k], atol=1e-12)


@pytest.mark.parametrize('name', sorted(CASES))
@pytest.mark.parametrize('eps2', [0.01, 1e-4])
def test_reversal_planned_by_pmp_against_direct(arm, name, eps2):
    w = CASES[name]
    r = Planner(arm).plan(arm.joint_names, w, eps2 ** 0.5, 'pmp',
                          PlannerSettings(sample_period=PERIOD))
    assert r.success and r.method == 'pmp', r.message
    assert 'turns straight back' in r.message
    cuts = [0] + reversals(w) + [len(w) - 1]
    limit = sum(direct_converged(arm, w[a:b + 1], eps2)[1] for a, b in zip(cuts, cuts[1:]))
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, limit)
    _check_samples(arm, r, w)
    d = Planner(arm).plan(arm.joint_names, w, eps2 ** 0.5, 'direct')
    assert d.success and d.method == 'direct'
    assert abs(d.cost / limit - 1) < 1e-3


def test_reversal_on_the_panda():
    model = RobotModel.from_urdf_file(example_robot_urdf('panda_description/urdf/panda.urdf'))
    names = model.joint_names[:7]
    sub = model.subset(names)
    go = random_walk_waypoints(model, names, 4, seed=4)
    w = np.vstack([go, go[-2::-1]])                        # there and back
    assert reversals(w) == [3]
    r = Planner(model).plan(names, w, 0.1, 'pmp', PlannerSettings(sample_period=PERIOD))
    assert r.success and r.method == 'pmp', r.message
    limit = sum(direct_converged(sub, piece, 0.01)[1] for piece in (w[:4], w[3:]))
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, limit)
    _check_samples(sub, r, w)


@pytest.mark.parametrize('name', ['A, B, A', 'two reversals'])
def test_time_factor_with_reversals(arm, name):
    """One eps for every piece (the least energy in a given total time has one
    multiplier), found so that the pieces together take f x their time-optimal time."""
    w = CASES[name]
    planner = Planner(arm)
    for f in (1.05, 1.5):
        r = planner.plan(arm.joint_names, w, -1.0, 'pmp', time_factor=f)
        assert r.success and r.method == 'pmp', r.message
        assert abs(r.motion_time / (f * r.time_optimal_time) - 1) < 1e-3
        again = planner.plan(arm.joint_names, w, r.epsilon, 'pmp')
        assert again.cost == pytest.approx(r.cost, rel=1e-6)


def test_a_straight_reversal_loses_nothing(arm):
    """On A, B, A the single spline through all three is the straight line there and back,
    with a cusp at B: its direct optimum (converged, unsplit) is the split one's."""
    w = CASES['A, B, A']
    for eps2 in (0.01, 1e-4):
        r = Planner(arm).plan(arm.joint_names, w, eps2 ** 0.5, 'pmp')
        costs, whole, _ = direct_converged(arm, w, eps2)
        assert abs(r.cost / whole - 1) < 1e-4, (eps2, r.cost, costs, whole)


def _turn(angle):
    """A, B, C: from B the path turns back by angle degrees (180: straight back to A)."""
    a, b = np.array(A), np.array([0.5, 0.3])
    th = np.deg2rad(180.0 - angle)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return np.array([a, b, b + rot @ (a - b)])


def _walk(k, seed, step=0.05):
    """k waypoints of the built-in arm, a random walk of steps up to step rad per joint."""
    return np.cumsum(np.random.default_rng(seed).uniform(-step, step, (k, 2)), axis=0)


@pytest.mark.parametrize('angle', [175.0, 179.0])
@pytest.mark.parametrize('eps2', [0.01, 1e-4])
def test_sharp_turn_planned_by_pmp_against_direct(arm, angle, eps2):
    """|q'(s)| down to 0.044 (175 degrees) and 0.0087 (179): m(s) nearly vanishes, the
    costates there grow fast (multiple.growth), and the junctions follow that growth."""
    w = _turn(angle)
    path = JointPath(w)
    assert np.min(np.linalg.norm(path(np.linspace(0, path.length, 20001), 1), axis=1)) < 0.05
    r = Planner(arm).plan(arm.joint_names, w, eps2 ** 0.5, 'pmp',
                          PlannerSettings(sample_period=PERIOD))
    assert r.success and r.method == 'pmp', r.message
    # at 0.01 the conic solver loses accuracy on 2000 intervals; at 1e-4 direct converges
    # at first order only
    grids = (250, 500, 1000) if eps2 >= 0.01 else (500, 1000, 2000)
    costs, limit, _ = direct_converged(arm, w, eps2, grids=grids)
    assert abs(r.cost / limit - 1) < 1e-5, (r.cost, costs, limit)
    _check_smooth_samples(arm, r)


def test_random_walk_planned_by_pmp_against_direct(arm):
    """30 waypoints 0.05 rad apart (|q'(s)| down to 0.016 at its sharpest turn): before
    the junctions followed the costates' growth, every shooting strategy failed here. Its
    optimum rides a torque limit for 1 ms, where the acceleration changes by half its
    range within a millisecond: the samples are 0.1 ms apart, so that the central
    difference of the velocities follows it."""
    w = _walk(30, 0)
    r = Planner(arm).plan(arm.joint_names, w, 0.1, 'pmp', PlannerSettings(sample_period=1e-4))
    assert r.success and r.method == 'pmp', r.message
    # direct converges slowly here (about second order from 750 intervals)
    costs, limit, order = direct_converged(arm, w, 0.01, grids=(750, 1500, 3000))
    assert order > 1.5 and np.all(np.diff(costs) < 0), (costs, order)
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, costs, limit)
    _check_smooth_samples(arm, r)


def test_a_walk_whose_turns_the_grid_resolves_is_planned_by_pmp(arm):
    """
    The 60-waypoint walk (seed 2) at eps = 0.3, whose sharpest turn has |q'| down to 0.008:
    on the planner's grid without the turn refinement (JointPath.grid; 1021 intervals)
    every strategy failed and direct answered 0.6 % above the optimum (18.963, against
    18.850). On the refined grid (1184) multiple shooting converges, to the optimum of
    direct (on grids without the refinement: 2.3e-5 above their Richardson limit; the
    limits of refined grids of 750-4000 intervals lie within 7e-5 of it).
    """
    w = np.cumsum(np.random.default_rng(2).uniform(-1.0, 1.0, (60, 2)) * 0.05, axis=0)
    r = Planner(arm).plan(arm.joint_names, w, 0.3, 'pmp',
                          PlannerSettings(planning_timeout=60, sample_period=1e-3))
    assert r.success and r.method == 'pmp', r.message
    costs, limit, order = direct_converged(arm, w, 0.09, grids=(1000, 2000, 4000))
    assert order > 1.5 and np.all(np.diff(costs) < 0), (costs, order)
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, costs, limit, r.message)
    _check_smooth_samples(arm, r)
    # direct on the refined grid of 4000 grid_points (4503 intervals): the conic solver
    # stopped with InsufficientProgress in every setting of its ladder but the last; its
    # answer lies between the optimum and direct's on 1000 unrefined grid points
    fine = Planner(arm).plan(arm.joint_names, w, 0.3, 'direct',
                             PlannerSettings(planning_timeout=60, grid_points=4000))
    assert fine.success, fine.message
    assert r.cost < fine.cost < costs[0], (r.cost, fine.cost, costs)


@pytest.mark.parametrize('k, seed, eps', [(60, 1, 0.1), (30, 3, 0.03)])
def test_a_singular_point_passed_on_interior_arcs_is_not_cut(arm, k, seed, eps):
    """A zero-inertia point the 150-interval seed passes near its speed there, but which
    the optimum passes below: the pieces shot to and from it on its singular slope, with
    interior arcs on both sides, met every condition the cut was checked by (the costate
    jump was positive) and were planned 1.1e-3 (60 waypoints) and 1.2e-5 (30) above the
    optimum. A cut holds only where the motion rides a torque limit next to the point."""
    w = np.cumsum(np.random.default_rng(seed).uniform(-1.0, 1.0, (k, 2)) * 0.05, axis=0)
    r = Planner(arm).plan(arm.joint_names, w, eps, 'pmp', PlannerSettings(planning_timeout=60))
    assert r.success and r.method == 'pmp', r.message
    costs, limit, order = direct_converged(arm, w, eps ** 2, grids=(1000, 2000, 4000))
    assert order > 1.5, (costs, order)
    assert abs(r.cost / limit - 1) < 5e-6, (r.cost, costs, limit, r.message)


def test_a_failing_shooting_leaves_time_for_the_direct_answer(arm):
    """
    The built-in arm's 200-waypoint random walk of 0.02 rad steps at eps^2 = 0.005, where
    every strategy from the seed fails and only the shot from the direct solution converges,
    after about 5 s (docs/limitations.md, sharp turns), with a 2 s budget: the strategies
    ran the budget out and the request failed ('planning_timeout ran out in the direct
    method'), although direct alone answers in about 0.5 s. The shooting now stops
    DIRECT_RESERVE times the TOPP-RA baseline's solve time (at most DIRECT_RESERVE_SHARE of
    the budget) before the deadline: the direct answer arrives within the budget and says
    why it is direct's.
    """
    w = np.cumsum(np.random.default_rng(7).uniform(-1, 1, (200, 2)) * 0.02, axis=0)
    settings = PlannerSettings(planning_timeout=2.0)
    t0 = time.monotonic()
    r = Planner(arm).plan(arm.joint_names, w, 0.005 ** 0.5, 'pmp', settings)
    assert r.success and r.method == 'direct', r.message
    assert time.monotonic() - t0 < settings.planning_timeout
    assert 'kept for the direct answer' in r.message or 'pmp failed' in r.message, r.message
    # the fallback is the banded interior-point method's answer; method direct's, the
    # conic solver's, the same problem's to the solvers' tolerances
    assert 'answered by direct (banded interior-point method)' in r.message, r.message
    alone = Planner(arm).plan(arm.joint_names, w, 0.005 ** 0.5, 'direct', settings)
    assert r.cost == pytest.approx(alone.cost, rel=1e-6)


def test_the_direct_answers_check_rounds_leave_time_for_the_sampling(arm, monkeypatch):
    """
    The direct answer's check rounds (limits between the grid points) end
    SAMPLING_RESERVE_SHARE of the budget before the deadline: on the Baxter's and TIAGo's
    40-waypoint walks at eps^2 = 1e-5 the rounds took direct (and its sampling) to 61-77x
    its TOPP-RA baseline, and two pmp requests whose shooting failed ran out of time after
    sampling (10.06 s of 10) where direct alone answers in 3.8 s. Where the rounds stop
    with a limit still passed (here: none run), the motion is slowed until it keeps them
    (GridMotion.slowed_to_limits). The built-in arm's 30-waypoint walk, whose direct
    answer needs one check round: with all the budget kept for the sampling that round is
    not run, and the answer is the motion before it, slowed by 1.7 % (it passed a torque
    limit by 3.4 % at a check point between grid points, 1.5 % at the 1 ms samples),
    within the limits at every sample.
    """
    import te_planner.planner as planner
    w = np.cumsum(np.random.default_rng(0).uniform(-1, 1, (30, 2)) * 0.05, axis=0)
    settings = PlannerSettings(sample_period=0.001)
    r = Planner(arm).plan(arm.joint_names, w, 0.1, 'direct', settings)
    assert r.success and r.diagnostics['direct_check_rounds'] == 1, r.message
    assert r.diagnostics['direct_slowed'] == 1.0, r.message
    monkeypatch.setattr(planner, 'SAMPLING_RESERVE_SHARE', 1.0)
    cut = Planner(arm).plan(arm.joint_names, w, 0.1, 'direct', settings)
    d = cut.diagnostics
    assert cut.success and d['direct_check_rounds'] == 0, cut.message
    assert d['direct_slowed'] < 1.0 and 'slowed by' in cut.message, cut.message
    for res in (r, cut):
        tr = res.trajectory
        assert np.max(np.abs(tr.qd) / arm.velocity_limits) < 1 + 1e-4, res.message
        assert np.max(np.abs(tr.tau) / arm.torque_limits) < 1 + 1e-4, res.message
    # the same path, slower than the checked answer (and about as costly: at eps = 0.1
    # the slower motion spends less energy)
    assert cut.motion_time > r.motion_time
    assert cut.cost == pytest.approx(r.cost, rel=1e-3)


def test_a_sharp_turn_walk_is_shot_from_the_whole_grid_solution(arm, monkeypatch):
    """
    The 200-waypoint walk of 0.02 rad steps at eps^2 = 0.005 with every rung of the ladder
    failing (as they all did from seeds that did not resolve its turns): the shot from the
    interior-point solution on the whole grid (refined at the walk's sharp turns)
    converges. With that solution at a duality gap of 1e-9 instead of 1e-8 it did not ('a
    segment fails on both sides of the current iterate', and direct answered). The optimum
    is below direct's answer on the same grid (which converges from above) by about 1 %
    (docs/limitations.md, sharp turns).
    """
    import te_planner.pmp

    def every_rung_fails(problem):
        raise te_planner.pmp.PmpFailure('every rung failed (the test)')
    monkeypatch.setattr(te_planner.pmp, 'solve', every_rung_fails)
    w = np.cumsum(np.random.default_rng(7).uniform(-1, 1, (200, 2)) * 0.02, axis=0)
    settings = PlannerSettings(planning_timeout=60.0)
    r = Planner(arm).plan(arm.joint_names, w, 0.005 ** 0.5, 'pmp', settings)
    assert r.success and r.method == 'pmp', r.message
    assert r.message.split('; ')[1].startswith('multiple shooting (') and \
        'before it: every rung failed (the test)' in r.message, r.message
    direct = Planner(arm).plan(arm.joint_names, w, 0.005 ** 0.5, 'direct', settings)
    assert 0.97 * direct.cost < r.cost < direct.cost, (r.cost, direct.cost)


def test_the_seed_grid_resolves_sharp_turns(arm):
    """
    seed_nodes: the intervals spaced like JointPath.grid, and at sharp turns none spanning
    more than SEED_TURN_SPAN turning lengths on the SEED_INTERVALS seed (proportionally
    fewer on a finer one), down to the plan's own grid intervals. The turning length here
    is JointPath's, from the spline at the grid points, not from the path dynamics' tables
    that seed_nodes reads.
    """
    for w in (ARM_PATHS['s_curve'], _walk(30, 0), _walk(200, 7, 0.02)):
        path = JointPath(w)
        pd = compute_path_dynamics(arm, path, path.grid(1000))
        rho = path.turning_length(pd.s)
        for n in (SEED_INTERVALS, FINE_SEED_INTERVALS):
            nodes = seed_nodes(pd, n)
            xi = np.linspace(0.0, 1.0, n + 1)
            spaced = np.unique(np.searchsorted(pd.s, 0.5 * pd.length * (1 - np.cos(np.pi * xi))))
            assert np.all(np.isin(spaced, nodes)) and nodes[0] == 0 and \
                nodes[-1] == len(pd.s) - 1
            allowed = SEED_TURN_SPAN * SEED_INTERVALS / n

            def too_long(grid):
                # an interval split evenly ends on the first grid point past its share
                return [(a, b) for a, b in zip(grid[:-1], grid[1:])
                        if pd.s[b] - pd.s[a] > allowed * np.min(rho[a:b + 1])
                        + np.max(np.diff(pd.s[a:b + 1])) + 1e-12]
            assert not too_long(nodes)
            if w is ARM_PATHS['s_curve']:          # a smooth path: nothing added
                assert np.array_equal(nodes, spaced)
            else:                                  # the walks: spaced alone spans too much
                assert too_long(spaced) and len(nodes) > len(spaced)


@pytest.mark.parametrize('eps2', [0.1, 0.005])
def test_a_sharp_turn_walk_is_shot_from_a_seed_that_resolves_its_turns(arm, eps2, monkeypatch):
    """
    The same walk at eps^2 = 0.1 and 0.005. At 0.005 every rung from the seeds failed (and
    only the shot from the whole-grid solution converged, at a duality gap of 1e-8 but not
    at 1e-9) while the seeds' intervals spanned up to 42 turning lengths (the 400-interval
    seed's); with the seeds refined at the turns (seed_nodes), multiple shooting from the
    first seed converges. At
    0.1 its fine pass then stalled at a junction residual of 1e-7, below the tolerance
    (1e-6) but above its own target (1e-9), and the finer seed answered after it; then
    (an iterate below the tolerance from which no step descends being the answer) it took
    eight Jacobians more from 2.2e-7 to 1.03e-7, its steps' noise. Now the fine pass stops
    as the coarse one does, at the first step below the tolerance that does not halve the
    junction residual: it reuses the coarse pass's Jacobian and needs no new one. Both
    below direct's answer on the same grid (which converges from above) by 1-1.5 %.
    """
    w = np.cumsum(np.random.default_rng(7).uniform(-1, 1, (200, 2)) * 0.02, axis=0)
    settings = PlannerSettings(planning_timeout=60.0)
    # the whole-path rungs (the ladder solves a path this long, 2,800 e-folds of costate
    # growth, in pieces first: the same optimum within 2e-10, test_pieces)
    monkeypatch.setattr(Problem, 'long', property(lambda p: False))
    jacobians = []                          # (the pass's step, per Jacobian)
    jacobian = multiple._Problem.jacobian
    monkeypatch.setattr(multiple._Problem, 'jacobian',
                        lambda prob, *a: jacobians.append(prob.dt) or jacobian(prob, *a))
    r = Planner(arm).plan(arm.joint_names, w, eps2 ** 0.5, 'pmp', settings)
    assert r.success and r.method == 'pmp', r.message
    # the fine pass's Jacobians: those at its step, a quarter of the coarse pass's
    assert sum(dt < max(jacobians) for dt in jacobians) <= 1, jacobians
    # answered by the first seed's rung: no multiple shooting failed before it
    assert r.message.split('; ')[1].startswith('multiple shooting ('), r.message
    assert 'multiple shooting: ' not in r.message, r.message
    residual = float(r.message.split('residual ')[1].split(',')[0])
    assert residual < settings.tolerance, r.message
    direct = Planner(arm).plan(arm.joint_names, w, eps2 ** 0.5, 'direct', settings)
    assert 0.97 * direct.cost < r.cost < direct.cost, (r.cost, direct.cost)
