"""Shared fixtures and independent reference computations for the tests."""

import os

# every plan in the tests (in-process, and in the nodes they start) fails loudly, as an
# internal error, if its published samples fail their check (te_planner.sampling)
os.environ['TE_PLANNER_STRICT_CHECKS'] = '1'
# the suite runs in two processes on the two cores: each plans on one numba thread (and so
# do the nodes it starts); with one per core in each, their threads contended, and the 2 s
# budget of test_a_failing_shooting_leaves_time_for_the_direct_answer ran out in a fresh
# clone's run (a user's planner has the cores to itself: README)
os.environ.setdefault('NUMBA_NUM_THREADS', '1')
# the run's base ROS domain, set before pytest-xdist starts its workers, which inherit it
# (test/ros_helpers.isolate_ros: 4 domains from it for every worker)
if 'PYTEST_XDIST_WORKER' not in os.environ:
    os.environ.setdefault('TE_PLANNER_TEST_DOMAIN', str(10 + os.getpid() % 51))

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from te_planner.direct import solve_direct  # noqa: E402
from te_planner.model import BUILTIN_URDF, RobotModel  # noqa: E402
from te_planner.path import JointPath  # noqa: E402
from te_planner.path_dynamics import compute_path_dynamics  # noqa: E402

# Paths on the built-in Table 1 arm: a bend, a straight line, an S through five waypoints.
ARM_PATHS = {
    'bend': [[0.0, 0.0], [1.0, 0.5], [1.5, 1.5]],
    'line': [[-1.0, -0.5], [1.2, 1.0]],
    's_curve': [[0.0, 0.0], [0.6, -0.4], [1.2, 0.3], [1.6, 1.2], [2.2, 1.0]],
}

ONE_JOINT_URDF = """<robot name="one_joint">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0 0 0"/><mass value="1"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="{inertia}"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="1000" velocity="1000"/></joint>
</robot>"""


@pytest.fixture(scope='session')
def arm():
    return RobotModel.builtin()


# the built-in arm with position limits of +-pi (its joints are continuous), for the
# position-limit checks
LIMITED_ARM_URDF = BUILTIN_URDF.replace('type="continuous"', 'type="revolute"').replace(
    '<limit effort=', '<limit lower="-3.14159265" upper="3.14159265" effort=')


@pytest.fixture(scope='session')
def limited_arm():
    return RobotModel.from_urdf(LIMITED_ARM_URDF, gravity=False, tip_frame='tool')


def one_joint_model(inertia):
    """One revolute joint about a vertical axis: constant inertia, no velocity terms."""
    return RobotModel.from_urdf(ONE_JOINT_URDF.format(inertia=inertia), gravity=False)


def one_joint_optimum(inertia, eps2, distance=1.0):
    """Closed form: t_f = (36 eps^2 m^2 L^2)^(1/4), J = t_f + 12 eps^2 m^2 L^2 / t_f^3."""
    t_f = (36.0 * eps2 * inertia ** 2 * distance ** 2) ** 0.25
    return t_f, t_f + 12.0 * eps2 * inertia ** 2 * distance ** 2 / t_f ** 3


def direct_cost(model, path, eps2, n, weights=None, exact_limits=False):
    """The direct method's cost on about n grid intervals (energy weights: diag(weights);
    exact_limits: solve_direct's). The grids are JointPath.grid's without its refinement
    at sharp turns, so that the reference shares no code with that refinement."""
    pd = compute_path_dynamics(model, path, path.grid(n, per_turn=0))
    if weights is not None:
        pd = pd.weighted(weights)
    motion = solve_direct(pd, eps2 ** 0.5, exact_limits=exact_limits)
    return motion.duration + eps2 * motion.energy(pd)


def direct_converged(model, waypoints, eps2, grids=(200, 400, 800), weights=None,
                     exact_limits=False):
    """
    Direct costs on refined grids and their Richardson limit with the observed order.

    Returns (costs, limit, order).
    """
    path = JointPath(waypoints)
    J = np.array([direct_cost(model, path, eps2, n, weights, exact_limits) for n in grids])
    return _richardson(J)


def direct_converged_fine(model, waypoints, eps2, grids=(8000, 16000, 32000)):
    """
    direct_converged on grids too fine for the conic solver (which stops with
    InsufficientProgress at 16,000 intervals on the built-in arm's 100-waypoint walk):
    the banded interior-point method (grid_ipm, the seeds' solver: the same discretisation,
    limits at the grid points), uniform grids.
    """
    from te_planner.grid_ipm import solve_on_nodes
    path = JointPath(waypoints)
    J = []
    for n in grids:
        pd = compute_path_dynamics(model, path, path.grid(n, per_turn=0))
        motion = solve_on_nodes(pd, eps2 ** 0.5, conic=False)
        J.append(motion.duration + eps2 * motion.energy(pd))
    return _richardson(np.array(J))


def _richardson(J):
    """(J, the Richardson limit of its last three, the observed order)."""
    d1, d2 = J[0] - J[1], J[1] - J[2]
    # from above (torque limits only) or from below (velocity limits, held at the grid
    # nodes only): the observed order either way
    order = np.log2(d1 / d2) if d1 * d2 > 0 else 1.0
    order = float(np.clip(order, 0.5, 4.0))
    return J, J[2] - d2 / (2.0 ** order - 1.0), order
