"""
The check every answer's samples pass (te_planner.sampling.check_samples): its cost from
the samples' efforts against an independent, much finer sampling of the same motion, and
that it fails a reported cost that is not the motion's.
"""

import numpy as np
import pytest

from te_planner.examples import panda_sine_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.planner import Planner
from te_planner.sampling import (COST_TOLERANCE, RESOLVED, check_samples,
                                 sample_trajectory)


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
