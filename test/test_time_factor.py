"""
time_factor requests in the core (Planner.plan): the motion takes factor x the
time-optimal time, the eps found reproduces the plan, its cost is the converged direct
optimum at that eps, and a factor beyond the slowest optimum (gravity) is refused only
where the slowest direct motion is indeed faster than asked for.
"""

import numpy as np
import pytest

from te_planner.direct import solve_direct
from te_planner.examples import panda_sine_waypoints, random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.planner import MAX_EPSILON, Planner

from conftest import ARM_PATHS, direct_converged

FACTORS = (1.05, 1.15, 1.5)
# eps where t_f(eps) has levelled off on the Panda's paths (0.3 % apart), up to the largest
# a request may ask for
SLOW_EPS = (1.0, 10.0, MAX_EPSILON)


@pytest.fixture(scope='module')
def panda():
    model = RobotModel.from_urdf_file(example_robot_urdf('panda_description/urdf/panda.urdf'))
    return model.subset(model.joint_names[:7])


def _cases(panda):
    yield 'arm bend', RobotModel.builtin(), ARM_PATHS['bend']
    yield 'arm s-curve', RobotModel.builtin(), ARM_PATHS['s_curve']
    for k in (5, 10):
        yield f'panda {k} wp', panda, random_walk_waypoints(panda, panda.joint_names, k, seed=k)
    yield 'panda sine', panda, panda_sine_waypoints(panda)


def test_time_factor_plans(panda):
    answered, refused = [], []
    for label, model, w in _cases(panda):
        planner = Planner(model)
        names = model.joint_names
        for f in FACTORS:
            r = planner.plan(names, w, -1.0, 'pmp', time_factor=f)
            assert 'internal error' not in r.message, (label, f, r.message)
            if not r.success:
                # refused: the slowest optima (large eps, where t_f(eps) levels off) are
                # faster than asked for
                assert 'beyond the slowest optimum' in r.message, (label, f, r.message)
                path = JointPath(w)
                pd = compute_path_dynamics(model, path, path.grid(1000))
                slowest = max(solve_direct(pd, e).duration for e in SLOW_EPS)
                topp = planner.plan(names, w, 0.0, 'toppra')
                assert slowest < f * topp.motion_time, (label, f)
                refused.append((label, f))
                continue
            assert abs(r.motion_time / (f * r.time_optimal_time) - 1) < 1e-3, (label, f)
            again = planner.plan(names, w, r.epsilon, r.method)
            assert again.method == r.method
            assert again.motion_time == pytest.approx(r.motion_time, rel=1e-6), (label, f)
            assert again.cost == pytest.approx(r.cost, rel=1e-6), (label, f)
            if r.method == 'pmp':
                _, limit, _ = direct_converged(model, w, r.epsilon ** 2)
                assert abs(r.cost / limit - 1) < 1e-4, (label, f, r.cost, limit)
            answered.append((label, f, r.method))
    # the built-in arm has no gravity: every factor is reachable there
    assert all(label.startswith('panda') for label, _ in refused), refused
    assert sum(m == 'pmp' for _, _, m in answered) >= 8, answered


def test_time_factor_one_is_time_optimal(arm):
    w = ARM_PATHS['bend']
    r = Planner(arm).plan(arm.joint_names, w, 0.3, 'pmp', time_factor=1.0)
    assert r.success and r.method == 'toppra' and r.epsilon == 0.0, r.message
    assert r.motion_time == r.time_optimal_time
    np.testing.assert_allclose(r.cost, r.motion_time)


def test_the_search_ends_on_the_whole_grid_before_its_plans():
    """
    Before the plans (pmp or direct solves, 1-5 s each on a 40-waypoint walk) the search
    ends on direct solutions of the whole grid with the limits at its grid points (the
    banded IPM, TIME_FACTOR_FINE): the seed grid's root was 2 % off the plans' on the
    UR3's 40-waypoint walk at f = 1.02, which took 3 plans and ran out of the default
    budget. On its 15-waypoint walk (seed 1) at f = 1.02 the search took 3 plans, now at
    most 2, and the answer is pmp's, within the factor's tolerance.
    """
    from te_planner.planner import TIME_FACTOR_TOLERANCE, PlannerSettings
    ur3 = RobotModel.from_urdf_file(example_robot_urdf('ur_description/urdf/ur3_robot.urdf'))
    w = random_walk_waypoints(ur3, ur3.joint_names, 15, 1)
    settings = PlannerSettings(planning_timeout=60.0, time_factor=1.02)
    r = Planner(ur3).plan(ur3.joint_names, w, -1.0, 'pmp', settings)
    assert r.success and r.method == 'pmp', r.message
    assert abs(r.motion_time / (1.02 * r.time_optimal_time) - 1) <= TIME_FACTOR_TOLERANCE
    assert r.diagnostics['time_factor_solves'] <= 2, r.message


@pytest.mark.parametrize('fails', ['always', 'at first'])
def test_where_pmp_fails_in_the_search_its_plans_go_on_by_direct(arm, monkeypatch, fails):
    """
    A time_factor search whose first pmp plan is answered by direct (every rung failing:
    both the ladder and the shot from the direct solution patched to fail) goes on by
    direct alone, then from the eps it found by pmp once more: the ladder runs twice
    in all where it always fails (and the direct plan found answers), and where it fails
    only the first time, pmp answers at the factor asked for.
    """
    import te_planner.pmp
    from te_planner.pmp import ladder
    from te_planner.planner import TIME_FACTOR_TOLERANCE
    real, calls = te_planner.pmp.solve, []

    def solve(problem):
        calls.append(problem.eps2)
        if fails == 'always' or len(calls) == 1:
            raise te_planner.pmp.PmpFailure('failed (the test)')
        return real(problem)

    def from_direct(problem, seed):
        raise te_planner.pmp.PmpFailure('failed too (the test)')
    monkeypatch.setattr(te_planner.pmp, 'solve', solve)
    monkeypatch.setattr(ladder, 'from_direct', from_direct)
    f = 1.5
    r = Planner(arm).plan(arm.joint_names, ARM_PATHS['s_curve'], -1.0, 'pmp', time_factor=f)
    assert r.success, r.message
    assert abs(r.motion_time / (f * r.time_optimal_time) - 1) <= TIME_FACTOR_TOLERANCE
    assert 'in this time_factor search' in r.message, r.message
    assert r.diagnostics['time_factor_solves'] >= 3
    if fails == 'always':
        assert len(calls) == 2 and r.method == 'direct', (calls, r.message)
        assert 'and again from the eps found' in r.message, r.message
        alone = Planner(arm).plan(arm.joint_names, ARM_PATHS['s_curve'], r.epsilon, 'direct')
        assert r.cost == pytest.approx(alone.cost, rel=1e-6)
    else:
        assert len(calls) >= 2 and r.method == 'pmp', (calls, r.message)
        assert 'its plans went on by direct, then by pmp from the eps found' in r.message
        assert calls[1] == pytest.approx(calls[-1], rel=0.2)


def test_a_coarse_stage_that_fails_hands_on_to_the_whole_grid():
    """
    The TALOS arm's 15-waypoint walk: its 30-interval grid's motions take 1.086 x the
    time-optimal time at every eps (that grid is 9 % off), so the first stage of the
    search can find no eps for a factor of 1.01, which the path reaches (direct's slowest
    motion on the whole grid takes 1.013 x). The search goes on from its guess on the
    whole grid: f = 1.01 is planned, and f = 1.05 is refused with the slowest factor of
    the whole grid (not of a coarse one), checked against direct plans at large eps.
    """
    from te_planner.planner import TIME_FACTOR_TOLERANCE
    model = RobotModel.from_urdf_file(example_robot_urdf('talos_data/robots/'
                                                          'talos_left_arm.urdf'))
    names = [f'arm_left_{i}_joint' for i in range(2, 8)]
    w = random_walk_waypoints(model, names, 15, 0)
    planner = Planner(model)
    r = planner.plan(names, w, -1.0, 'direct', time_factor=1.01)
    assert r.success, r.message
    assert abs(r.motion_time / (1.01 * r.time_optimal_time) - 1) <= TIME_FACTOR_TOLERANCE
    refused = planner.plan(names, w, -1.0, 'direct', time_factor=1.05)
    assert not refused.success and 'beyond the slowest optimum' in refused.message
    said = float(refused.message.split(' the motion takes ')[1].split(' x ')[0])
    slowest = max(planner.plan(names, w, e, 'direct').motion_time for e in (1.0, 10.0))
    assert said == pytest.approx(slowest / r.time_optimal_time, abs=2e-3), (said, slowest)
