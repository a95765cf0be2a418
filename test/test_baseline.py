"""The TOPP-RA baseline against toppra's own torque constraint with pinocchio inverse dynamics."""

import numpy as np
import pytest
import toppra
from toppra.constraint import DiscretizationType, JointTorqueConstraint

from te_planner.baseline import solve_time_optimal
from te_planner.direct import solve_direct
from te_planner.examples import panda_sine_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics

from conftest import ARM_PATHS


def _toppra_reference(model, path, grid):
    """toppra end to end: its SplineInterpolator, its JointTorqueConstraint calling pinocchio."""
    spline = toppra.SplineInterpolator(path.knots, path.waypoints, bc_type='natural')
    lim = np.column_stack([-model.torque_limits, model.torque_limits])
    cons = JointTorqueConstraint(model.rnea, lim, np.zeros(model.n),
                                 discretization_scheme=DiscretizationType.Interpolation)
    algo = toppra.algorithm.TOPPRA([cons], spline, gridpoints=grid, solver_wrapper='seidel')
    _, sd, _ = algo.compute_parameterization(0, 0)
    h = np.diff(grid)
    return float(np.sum(2 * h / (sd[:-1] + sd[1:])))


@pytest.mark.parametrize('name', sorted(ARM_PATHS))
def test_matches_toppra_with_pinocchio_inverse_dynamics(arm, name):
    path = JointPath(ARM_PATHS[name])
    pd = compute_path_dynamics(arm, path, path.grid(500))
    ours = solve_time_optimal(path, pd).duration
    ref = _toppra_reference(arm, path, pd.s)
    assert abs(ours / ref - 1) < 1e-6


def test_default_grid_is_within_0p1_percent_of_converged(arm):
    path = JointPath(ARM_PATHS['bend'])
    t = [solve_time_optimal(path, compute_path_dynamics(arm, path, path.grid(n))).duration
         for n in (1000, 2000, 4000)]
    assert t[0] > t[1] > t[2]             # converges from above
    order = np.log2((t[0] - t[1]) / (t[1] - t[2]))
    limit = t[2] - (t[1] - t[2]) / (2 ** order - 1)
    assert abs(t[0] / limit - 1) < 1e-3


@pytest.mark.parametrize('robot', ['builtin', 'builtin slow', 'panda'])
def test_direct_at_eps_zero_is_the_time_optimal_motion(robot):
    """
    At eps = 0 the direct method's cone program is the time-optimal problem TOPP-RA solves
    on the same grid (limits at both ends of each interval): an independent check of its
    torque and velocity rows, here with the 2 rad/s limits of 'builtin slow' and the
    Panda's gravity and velocity limits.
    """
    if robot == 'panda':
        panda = RobotModel.from_urdf_file(example_robot_urdf('panda_description/urdf/panda.urdf'))
        model = panda.subset(panda.joint_names[:7])
        path = JointPath(panda_sine_waypoints(model))
    else:
        model = RobotModel.builtin(velocity_limits=[2.0, 2.0] if robot.endswith('slow') else None)
        path = JointPath(ARM_PATHS['s_curve'])
    pd = compute_path_dynamics(model, path, path.grid(300))
    topp = solve_time_optimal(path, pd)
    direct = solve_direct(pd, 0.0)
    assert abs(direct.duration / topp.duration - 1) < 1e-6
    sd_topp = np.sqrt(topp.x)
    assert np.max(np.abs(np.sqrt(direct.x) - sd_topp)) < 1e-6 * np.max(sd_topp)
    if robot != 'builtin':   # a velocity limit is active
        assert np.any(topp.x >= (1 - 1e-9) * pd.x_max_velocity())
