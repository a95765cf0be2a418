"""
Paths that turn straight back (A, B, A; a there-and-back list; collinear waypoints that
reverse): the arm stops at the reversal waypoint and the pieces between are planned from
rest to rest. pmp answers them, at the optimum of the same pieces by an independent
converged direct solve, and the published samples are the motion: at rest at the
reversal, effort = inverse dynamics, accelerations = the derivative of the velocities.
"""

import numpy as np
import pytest

from te_planner.examples import random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.path import reversals
from te_planner.planner import Planner, PlannerSettings

from conftest import direct_converged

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


def _check_samples(model, r, waypoints):
    tr = r.trajectory
    assert tr.t[0] == 0.0 and np.all(np.diff(tr.t) > 0)
    np.testing.assert_allclose(np.diff(tr.t)[:-1], PERIOD, atol=1e-12)
    np.testing.assert_allclose(tr.q[0], waypoints[0], atol=1e-12)
    np.testing.assert_allclose(tr.q[-1], waypoints[-1], atol=1e-12)
    ref = np.array([model.rnea(*x) for x in zip(tr.q, tr.qd, tr.qdd)])
    np.testing.assert_allclose(tr.tau, ref, atol=1e-8)
    assert np.all(np.abs(tr.tau) <= model.torque_limits * (1 + 1e-6))
    # accelerations: the central difference of the velocities, except across a reversal,
    # where the acceleration jumps (two pieces from rest)
    t_stop = r.motion.starts[1:-1]
    mid = 0.5 * (tr.t[2:] + tr.t[:-2])
    away = np.all(np.abs(mid[:, None] - t_stop[None, :]) > 2 * PERIOD, axis=1)
    diff = (tr.qd[2:] - tr.qd[:-2]) / (tr.t[2:] - tr.t[:-2])[:, None]
    err = np.max(np.abs(diff - tr.qdd[1:-1])[away]) / np.max(np.abs(tr.qdd))
    assert err < 0.05, err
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
