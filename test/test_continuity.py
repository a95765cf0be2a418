"""
A shot motion is continuous: each node is where the motion from the node before arrives
(ShotMotion.state integrates it there with that node's control law, as the samples are).

On TALOS's left arm (an arm no other test uses), a 4-waypoint walk at eps^2 = 1e-4, a
segment of multiple shooting ends on the entry of a velocity boundary arc just after it
leaves the upper torque limit: its last, partial step (by Newton onto the entry) was one
RK4 step across that switch of the control law, and its end, the next segment's start,
was 1.5e-4 (3.6e-5 of the largest sd) off the motion arriving there: a jump of the
published velocity. Such a step is now taken in sub-steps, as a full step with a switch
is (kernel._substeps_to).
"""

import numpy as np
import pytest

from te_planner.examples import random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.planner import Planner, PlannerSettings

CASES = {
    'talos left arm, 4-waypoint walk': ('talos_data/robots/talos_left_arm.urdf',
                                        [f'arm_left_{i}_joint' for i in range(2, 8)], 4, 1,
                                        1e-4),
    'ur5, 10-waypoint walk': ('ur_description/urdf/ur5_robot.urdf', None, 10, 10, 1e-4),
}


@pytest.mark.parametrize('case', sorted(CASES))
def test_each_node_is_where_the_motion_before_it_arrives(case):
    urdf, names, k, seed, eps2 = CASES[case]
    model = RobotModel.from_urdf_file(example_robot_urdf(urdf))
    names = names or model.joint_names
    w = random_walk_waypoints(model, names, k, seed)
    # a budget of 60 s: the TALOS walk's shooting takes 5-7 s of the default 10, whose
    # share for it (less 40 times the TOPP-RA baseline's solve time) depends on the machine
    r = Planner(model).plan(names, w, eps2 ** 0.5, 'pmp', PlannerSettings(planning_timeout=60))
    assert r.success and r.method == 'pmp', r.message
    m = r.motion
    if case.startswith('talos'):
        assert 'velocity arcs' in r.diagnostics['shooting'], r.message
    t, y = m.t, m.y
    later = np.flatnonzero(np.diff(t) > 0) + 1          # (a junction's two nodes share t)
    dt = 1e-10 * t[-1]
    _, sd, u = m.state(t[later] - dt)
    gap = np.abs(sd - y[later, 1]) - np.abs(u) * dt
    # junctions meet to Newton's residual, relative to the speed there (6e-10 and 1.4e-9
    # of the largest speed here; on 152 plans of 7 other arms up to 1.1e-6, at a piece's
    # end at a singular point, where the motion integrated forwards towards the point
    # departs from the segment shot backwards from it)
    tol = PlannerSettings().tolerance
    assert np.max(gap) < tol * np.max(y[:, 1]), (np.max(gap), t[later][np.argmax(gap)])


def test_samples_evaluated_in_parallel_equal_each_evaluated_alone():
    """
    ShotMotion.state evaluates the sample times in parallel runs (kernel.dense, numba
    prange): each sample's (s, sd, sdd) must be the one it gets evaluated alone, bit for
    bit, on the interior, on velocity boundary arcs and at the junctions; with fewer
    samples than runs too. The UR5's 10-waypoint walk at eps^2 = 1e-4 (6 velocity arcs).
    (The suite runs it on one thread, conftest; with NUMBA_NUM_THREADS unset, on all
    cores.)
    """
    model = RobotModel.from_urdf_file(example_robot_urdf('ur_description/urdf/ur5_robot.urdf'))
    w = random_walk_waypoints(model, model.joint_names, 10, 10)
    r = Planner(model).plan(model.joint_names, w, 1e-2, 'pmp',
                            PlannerSettings(planning_timeout=60))
    assert r.success and r.method == 'pmp', r.message
    m = r.motion
    assert np.sum(m.bjoint >= 0) > 100           # nodes on velocity boundaries
    t = np.concatenate([np.linspace(0.0, m.duration, 2001), m.t])   # the nodes too
    together = m.state(t)
    alone = np.array([[v[0] for v in m.state(t[i:i + 1])] for i in range(len(t))]).T
    for a, b in zip(together, alone):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(m.state(t[::700]), together):
        np.testing.assert_array_equal(a, b[::700])
