"""
The check every answer's samples pass (te_planner.sampling.check_samples): its cost from
the samples' efforts against an independent, much finer sampling of the same motion, and
that it fails a reported cost that is not the motion's.
"""

import numpy as np
import pytest

from te_planner.examples import panda_sine_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.planner import Planner, PlannerSettings
from te_planner.sampling import (COST_TOLERANCE, RESOLVED, check_samples,
                                 sample_trajectory)

from conftest import direct_converged


@pytest.fixture(scope='module')
def ur5():
    return RobotModel.from_urdf_file(example_robot_urdf('ur_description/urdf/ur5_robot.urdf'))


@pytest.mark.parametrize('eps2', [1e-2, 1e-4])
def test_the_cost_check_resolves_the_torques_and_catches_a_wrong_cost(ur5, eps2):
    """
    The UR5's 200-waypoint sine path at the default 10 ms samples: too sparse for the
    trapezoidal rule of the torques at the check's tolerance, so the check samples the
    same motion finer (the published samples among them), to an error bound within
    RESOLVED. Its cost is then the reported cost within its tolerance, as is the
    cost of the motion sampled at 0.1 ms (an independent quadrature, within
    COST_TOLERANCE); the same samples with a reported cost off by three times the check's
    tolerance, either way, fail it.
    """
    names = ur5.joint_names
    r = Planner(ur5).plan(names, panda_sine_waypoints(ur5.subset(names), 200),
                          eps2 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    check = r.diagnostics['sample_check']
    assert check.ok, check.describe(names)
    period = float(np.max(np.diff(r.trajectory.t)))
    assert check.cost_period < period
    assert check.cost_tolerance <= COST_TOLERANCE + RESOLVED
    fine = sample_trajectory(ur5, r.path, r.motion, 1e-4)
    J = fine.t[-1] + eps2 * np.trapezoid(np.sum(fine.tau ** 2, axis=1), fine.t)
    assert abs(J / r.cost - 1) < COST_TOLERANCE, (J, r.cost)
    for sign in (1.0, -1.0):
        bad = check_samples(r.path, r.motion, r.trajectory, eps2,
                            r.cost * (1 + sign * 3 * check.cost_tolerance), None, ur5)
        assert not bad.ok, bad.describe(names)


def test_a_motion_that_stops_in_a_tenth_of_a_millisecond_keeps_its_check():
    """
    The SO-100 (example-robot-data) on a 30-waypoint sine path at eps^2 = 1e-3, 2 ms
    samples: the optimum rides a velocity limit to 5e-5 before the path's end and brakes
    from sd = 1.06 to rest in 0.1 ms, its sdd near -3e4 and changing fast. At the last
    sample the check's first-order difference over delta (1e-7 t_f) is off by half the jerk
    times delta, 4e-3 of the largest acceleration, beyond its 1e-3: the plan, with strict
    checks, was an internal error although its last sample is the motion's. The check now
    also takes a second-order one-sided difference at the first and last samples: the plan
    passes, its last sample within 1e-6 of that, and its cost is the converged direct
    optimum's (500/1000/2000 intervals).
    """
    model = RobotModel.from_urdf_file(example_robot_urdf('so_arm_description/urdf/so100.urdf'))
    names = model.joint_names[:5]
    sub = model.subset(names)
    w = panda_sine_waypoints(sub, 30)
    r = Planner(model).plan(names, w, 1e-3 ** 0.5, 'pmp',
                            PlannerSettings(sample_period=0.002, strict_checks=True))
    assert r.success and r.method == 'pmp', r.message
    check = r.diagnostics['sample_check']
    assert check.acceleration_error < 1e-6, check.describe(names)
    # the first-order difference at the last sample, which the check used alone before
    tr, T = r.trajectory, r.motion.duration
    delta = 1e-7 * T
    s, sd, _ = r.motion.state(np.array([T - delta]))
    first = (tr.qd[-1] - r.path(s, 1)[0] * sd[0]) / delta
    scale = np.max(np.abs(tr.qdd), axis=0)
    assert np.max(np.abs(first - tr.qdd[-1]) / scale) > 1e-3
    _, limit, _ = direct_converged(sub, w, 1e-3, (500, 1000, 2000))
    assert abs(r.cost / limit - 1) < 1e-5, (r.cost, limit)
