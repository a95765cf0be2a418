"""m, b, g from RNEA checked against other pinocchio algorithms (CRBA, Coriolis, gravity)."""

import numpy as np
import pinocchio as pin

from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics

from conftest import ARM_PATHS


def test_against_crba_and_coriolis(arm):
    path = JointPath(ARM_PATHS['s_curve'])
    pd = compute_path_dynamics(arm, path, path.grid(100))
    model, data = arm.pin_model, arm.pin_model.createData()
    for k in range(0, len(pd.s), 17):
        q = arm.configuration(pd.q[k])
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, pd.dq[k])
        np.testing.assert_allclose(pd.m[k], M @ pd.dq[k], atol=1e-12)
        np.testing.assert_allclose(pd.b[k], M @ pd.ddq[k] + C @ pd.dq[k], atol=1e-12)
        np.testing.assert_allclose(pd.g[k], pin.computeGeneralizedGravity(model, data, q),
                                   atol=1e-12)


def test_splines_match_rnea_between_grid_points(arm):
    """The per-segment splines against RNEA at points that are not on the grid."""
    path = JointPath(ARM_PATHS['s_curve'])
    pd = compute_path_dynamics(arm, path, path.grid(1000))
    s = np.random.default_rng(0).uniform(0, path.length, 200)
    m, b, g = pd.evaluate(s)
    zero = np.zeros(2)
    scale = np.max(np.abs(pd.m))
    for k in range(len(s)):
        q, dq, ddq = path(s[k]), path(s[k], 1), path(s[k], 2)
        g_ref = arm.rnea(q, zero, zero)
        np.testing.assert_allclose(m[k], arm.rnea(q, zero, dq) - g_ref, atol=1e-9 * scale)
        np.testing.assert_allclose(b[k], arm.rnea(q, dq, ddq) - g_ref, atol=1e-8 * scale)


def test_max_velocity_curve_is_the_admissibility_boundary(arm):
    path = JointPath(ARM_PATHS['bend'])
    pd = compute_path_dynamics(arm, path, path.grid(200), velocity_limits=False)
    sd_max = pd.max_velocity_curve()
    bounded = sd_max < 0.99e6  # elsewhere b is parallel to m: no torque-limited speed
    assert bounded.mean() > 0.9
    below = pd._admissible((sd_max * (1 - 1e-6)) ** 2)
    above = pd._admissible((sd_max * (1 + 1e-6)) ** 2)
    assert below.all() and not above[bounded].any()


def test_u_bounds_skip_a_joint_with_zero_inertia(arm):
    """At a zero-inertia point the joint bounds sd, not sdd: no division by zero."""
    path = JointPath(ARM_PATHS['bend'])
    pd = compute_path_dynamics(arm, path, path.grid(50))
    m = np.array([[0.0, 1.0]])
    lo, hi = pd.u_bounds(m, np.zeros((1, 2)), np.zeros((1, 2)), np.array([1.0]))
    assert (lo[0], hi[0]) == (pd.tau_lo[1], pd.tau_hi[1])
