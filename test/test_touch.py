"""
The maximum velocity curve of the torque limits, touched near the time optimum.

Where u_mvc - x_mvc' / 2 changes sign from + to - along that curve (x = sd^2 = x_mvc(s),
where the torque limits leave one sdd, u_mvc), a motion below the curve can reach it, and
near the time optimum the optimum does: the built-in arm's 20-waypoint walk of seed 1 at
eps = 0.03 touches it at s = 3.074. Multiple shooting past that point put its iterates
above the curve (no admissible control there) and failed, and direct answered; cut there
(multiple.touch_points), the pieces to and from the point converge.
"""

import numpy as np
import pytest

from te_planner.examples import random_walk_waypoints
from te_planner.grid_ipm import solve_on_nodes
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.planner import Planner, PlannerSettings
from te_planner.pmp import multiple

from conftest import direct_converged

EPS = 0.03


@pytest.fixture(scope='module')
def walk(arm):
    return random_walk_waypoints(arm, arm.joint_names, 20, 1)


def _slope_gap(pd, s, d=1e-6):
    """u_mvc - x_mvc' / 2 at s, by central differences of the curve."""
    x = pd.max_velocity_at(np.array([s - d, s, s + d]), velocity_limits=False) ** 2
    lo, hi = pd.u_bounds(*pd.evaluate(np.array([s])), x[1:2])
    return 0.5 * (lo[0] + hi[0]) - (x[2] - x[0]) / (4.0 * d)


def test_the_optimum_touches_the_curve_at_its_tangent_point(arm, walk):
    """
    touch_points finds the tangent point next to where the iterates left the curve; the
    direct solutions on refined grids (limits at their grid points, first order) come
    closer to the curve there in proportion to their intervals: the optimum touches it.
    """
    path = JointPath(walk)
    pds = {n: compute_path_dynamics(arm, path, path.grid(n)) for n in (2000, 8000)}
    pd = pds[2000]
    (s_c, x_c, u_c, joint, before, after), = multiple.touch_points(pd, [3.07], 0.01)
    assert joint == -1 and not before and not after
    assert abs(s_c - 3.074) < 1e-3
    # a tangent: the slope of the curve and twice its one sdd agree there, and their
    # difference changes sign from + to - (differences of the curve, not the root finder)
    assert _slope_gap(pd, s_c - 1e-4) > 0 > _slope_gap(pd, s_c + 1e-4)
    assert abs(_slope_gap(pd, s_c)) < 1e-3 * abs(_slope_gap(pd, s_c - 1e-4))
    # the point is a hair below the curve (an sdd is left there), u_c its one sdd
    x_mvc = float(pd.max_velocity_at(np.array([s_c]), velocity_limits=False)[0] ** 2)
    assert 0.0 < 1.0 - x_c / x_mvc < 1e-8
    lo, hi = pd.u_bounds(*pd.evaluate(np.array([s_c])), np.array([x_c]))
    assert lo[0] <= u_c <= hi[0] and hi[0] - lo[0] < 1e-5 * abs(u_c)
    gaps = {n: 1.0 - float(np.interp(s_c, g.s, g.x)) / x_c
            for n, g in ((n, solve_on_nodes(p, EPS, None)) for n, p in pds.items())}
    # 6.7e-2 and 1.5e-2
    assert 0.0 < gaps[8000] < gaps[2000] / 3.0 and gaps[8000] < 0.03, gaps


def test_a_walk_that_touches_the_curve_is_planned_by_pmp(arm, walk):
    """The same walk by pmp, cut at the touch point, at the converged direct optimum (a
    budget of 60 s: the shooting's share of the default one depends on the machine)."""
    r = Planner(arm).plan(arm.joint_names, walk, EPS, 'pmp', PlannerSettings(planning_timeout=60))
    assert r.success and r.method == 'pmp', r.message
    assert '1 touches of the maximum velocity curve' in r.diagnostics['shooting'], r.message
    # the shot's pieces meet at the point, at its speed
    y = r.motion.y
    k = int(np.argmin(np.abs(y[:, 0] - 3.074)))
    assert abs(y[k, 0] - 3.074) < 1e-3 and y[k, 1] ** 2 > 44.0
    # direct converges from above on torque-limited walks (5.34629, 5.34391, 5.34288;
    # Richardson 5.34210, order 1.2): pmp 5.34200
    costs, limit, _ = direct_converged(arm, walk, EPS ** 2, (2000, 4000, 8000))
    assert r.cost < costs[-1], (r.cost, costs)
    assert abs(r.cost / limit - 1.0) < 1e-4, (r.cost, costs, limit)
    # the samples keep the torque limits (the planner's own sample check, strict in the
    # tests, has compared them with the motion)
    assert np.all(np.abs(r.trajectory.tau) <= 1.001 * arm.torque_limits), \
        np.max(np.abs(r.trajectory.tau) / arm.torque_limits)


def test_without_the_cut_the_walk_is_direct(arm, walk, monkeypatch):
    """What the cut changes: without touch points every rung fails."""
    monkeypatch.setattr(multiple, 'touch_points', lambda pd, near, h: [])
    r = Planner(arm).plan(arm.joint_names, walk, EPS, 'pmp', PlannerSettings(planning_timeout=60))
    assert r.success and r.method == 'direct', r.message
