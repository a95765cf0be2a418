"""
The published trajectory is the motion it reports, on real arms through the service: the
Panda (7 arm joints; its velocity limits bind, so the optimum rides boundary arcs) and
the UR5 (torque-bound arcs near the time optimum), paths of 5 to 200 waypoints, eps^2
from 1e-2 to 1e-5, 1 ms samples. Per sample: efforts are inverse dynamics of (q, qd, qdd);
accelerations are the derivative of the velocities; the cost from the samples is the
reported cost; torques and velocities within the limits. Where pmp answers, its cost is
the converged direct optimum. The time-optimal answer (TOPP-RA) likewise.
"""

import numpy as np
import pytest

from te_planner.client import PlanClient
from te_planner.examples import panda_sine_waypoints, random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf

from conftest import direct_converged
from ros_helpers import node_fixture
from test_node import check_contract

PERIOD = 0.001
PANDA_URDF = example_robot_urdf('panda_description/urdf/panda.urdf')
UR5_URDF = example_robot_urdf('ur_description/urdf/ur5_robot.urdf')
PANDA = RobotModel.from_urdf_file(PANDA_URDF)
UR5 = RobotModel.from_urdf_file(UR5_URDF)
PANDA_ARM = PANDA.joint_names[:7]

panda_node = node_fixture('-p', f'urdf_file:={PANDA_URDF}', '-p', f'sample_period:={PERIOD}',
                          '-p', 'planning_timeout:=60.0')
# a second node in the same domain: its own name, so its own service
ur5_node = node_fixture('-r', '__node:=te_planner_ur5', '-p', f'urdf_file:={UR5_URDF}',
                        '-p', f'sample_period:={PERIOD}', '-p', 'planning_timeout:=60.0')

PATHS = {
    ('panda', 'walk 5'): random_walk_waypoints(PANDA, PANDA_ARM, 5, 5),
    ('panda', 'walk 20'): random_walk_waypoints(PANDA, PANDA_ARM, 20, 20),
    ('panda', 'sine 200'): panda_sine_waypoints(PANDA.subset(PANDA_ARM), 200),
    ('ur5', 'walk 10'): random_walk_waypoints(UR5, UR5.joint_names, 10, 10),
    ('ur5', 'walk 20'): random_walk_waypoints(UR5, UR5.joint_names, 20, 20),
}
EPS2 = (1e-2, 1e-3, 1e-4, 1e-5)
# the converged direct optimum is computed for these (a few seconds each)
REFERENCE_EPS2 = (1e-2, 1e-4)


def _interval_hull_error(t, v, a):
    """
    Per sample, how far a (K, n) lies outside the hull of the mean derivatives of v over the
    two sample intervals next to it: no error for a smooth derivative or a jump between two
    samples (a grid motion's acceleration is piecewise constant), the size of the error for
    a sample whose acceleration is not the motion's.
    """
    m = np.diff(v, axis=0) / np.diff(t)[:, None]
    lo, hi = np.empty_like(a), np.empty_like(a)
    lo[1:-1], hi[1:-1] = np.minimum(m[:-1], m[1:]), np.maximum(m[:-1], m[1:])
    lo[0] = hi[0] = m[0]
    lo[-1] = hi[-1] = m[-1]
    return np.maximum(0.0, np.maximum(lo - a, a - hi))


def _trapezoid_error(f, t):
    """The planner's bound on the trapezoidal rule's error (sampling._trapezoid_error)."""
    from te_planner.sampling import _trapezoid_error as bound
    return bound(f, t)


@pytest.mark.parametrize('robot, label', sorted(PATHS))
def test_published_samples_are_the_reported_motion(panda_node, ur5_node, robot, label):
    model = PANDA if robot == 'panda' else UR5
    names = PANDA_ARM if robot == 'panda' else UR5.joint_names
    sub = model.subset(names)
    w = PATHS[(robot, label)]
    answered = []
    with PlanClient('te_planner' if robot == 'panda' else 'te_planner_ur5') as client:
        for eps2 in EPS2:
            r = client.plan(names, w, eps2 ** 0.5, 'pmp', timeout=180)
            assert r.success, r.message
            assert r.method in ('pmp', 'direct') and not r.message.startswith('internal'), \
                r.message
            answered.append(r.method)
            t, q, qd, qdd = check_contract(r.trajectory, w, period=PERIOD, model=_Full(sub),
                                           effort=False)
            tau = np.array([p.effort for p in r.trajectory.points])
            np.testing.assert_allclose(tau, sub.rnea_many(q, qd, qdd), atol=1e-8)
            scale = np.max(np.abs(qdd))
            f = np.sum(tau ** 2, axis=1)
            J = t[-1] + eps2 * np.trapezoid(f, t)
            # no sample's acceleration outside the mean derivatives of the velocity over the
            # two sample intervals next to it (a sample that is not the motion's)
            assert np.max(_interval_hull_error(t, qd, qdd)) < 0.05 * scale
            if r.method == 'pmp':
                # a continuous control: the central difference of qd is qdd, where it changes
                # slowly on the scale of the samples. At 1e-5 the optimum goes from one
                # velocity boundary to the next within a few ms (the Panda's 20-waypoint
                # walk: 11 % at 1 ms samples, 2 % at 0.1 ms, 0.2 % at 10 us)
                central = np.max(np.abs(np.gradient(qd, t, axis=0) - qdd)) / scale
                assert central < 0.05 or eps2 < 1e-4, (eps2, central)
                assert abs(J / r.cost - 1) < 2e-5, (eps2, J, r.cost)
                # on a torque-limit arc the control is at the limit of the path dynamics'
                # splines and the efforts are the URDF's inverse dynamics of the samples:
                # they differ by the splines' error (1.1e-6 of the limits at the grid
                # intervals' midpoints along the UR5's 20-waypoint walk at 1e-5, where the
                # samples reach 1 + 1.24e-6)
                assert np.max(np.abs(tau) / sub.torque_limits) <= 1 + 2e-6
                assert np.max(np.abs(qd) / sub.velocity_limits) <= 1 + 1e-6
                if eps2 in REFERENCE_EPS2:
                    costs, limit, _ = direct_converged(sub, w, eps2, grids=(500, 1000, 2000))
                    assert abs(J / limit - 1) < 2e-5, (eps2, J, costs, limit)
            else:
                # direct's motion has a constant sdd per grid interval: its acceleration jumps
                # between samples (the hull check above); its limits are checked inside its
                # intervals too (within 1e-4; without the checks up to 0.5 % was measured
                # here between grid points)
                quadrature = 3.0 * eps2 * _trapezoid_error(f, t) / r.cost
                assert abs(J / r.cost - 1) < 2e-5 + quadrature, (eps2, J, r.cost, quadrature)
                assert np.max(np.abs(tau) / sub.torque_limits) <= 1 + 2e-4
                assert np.max(np.abs(qd) / sub.velocity_limits) <= 1 + 2e-4
        # and the time-optimal answer (TOPP-RA, eps = 0): its limits are held inside its
        # grid intervals too; its sdd jumps at grid points like direct's
        r = client.plan(names, w, 0.0, 'toppra', timeout=180)
        assert r.success and r.method == 'toppra', r.message
        assert r.motion_time == r.time_optimal_time and r.cost == r.motion_time
        t, q, qd, qdd = check_contract(r.trajectory, w, period=PERIOD, model=_Full(sub),
                                       effort=False)
        tau = np.array([p.effort for p in r.trajectory.points])
        np.testing.assert_allclose(tau, sub.rnea_many(q, qd, qdd), atol=1e-8)
        assert np.max(_interval_hull_error(t, qd, qdd)) < 0.05 * np.max(np.abs(qdd))
        assert np.max(np.abs(tau) / sub.torque_limits) <= 1 + 2e-4
        assert np.max(np.abs(qd) / sub.velocity_limits) <= 1 + 2e-4
    # the paths where pmp answers above eps^2 = 1e-4 (README: where it does not)
    if (robot, label) != ('panda', 'walk 20'):
        assert answered[:2] == ['pmp', 'pmp'], answered


class _Full:
    """The planned joints of a subset model, as check_contract expects a model."""

    def __init__(self, sub):
        self.joint_names = sub.joint_names
        self.torque_limits = sub.torque_limits
        self.rnea = sub.rnea
