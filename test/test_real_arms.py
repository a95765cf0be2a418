"""
Real arms from URDF (example-robot-data's Panda and UR5) with gravity; zero-inertia points,
velocity limits and infeasible problems.
"""

from dataclasses import replace

import numpy as np
import pytest

from te_planner.examples import panda_sine_waypoints, random_walk_waypoints
from te_planner.model import ModelError, RobotModel, example_robot_urdf
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.planner import Planner, PlannerSettings
from te_planner.direct import solve_direct
from te_planner.pmp import kernel as pmp_kernel, ladder, multiple, phases
from te_planner.pmp.common import ShotMotion, seed_arcs, velocity_excess, velocity_excesses
from te_planner.pmp.ladder import SEED_INTERVALS, seed_nodes

from conftest import ARM_PATHS, direct_converged


@pytest.fixture(scope='module')
def panda():
    return RobotModel.from_urdf_file(example_robot_urdf('panda_description/urdf/panda.urdf'))


@pytest.fixture(scope='module')
def ur5():
    return RobotModel.from_urdf_file(example_robot_urdf('ur_description/urdf/ur5_robot.urdf'))


def test_urdf_joints_limits_and_gravity(panda, ur5):
    assert panda.joint_names[:7] == [f'panda_joint{i}' for i in range(1, 8)]
    assert panda.n == 9 and panda.gravity
    np.testing.assert_allclose(panda.torque_limits[:7], [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(panda.velocity_limits[:4], 2.175)
    assert ur5.n == 6 and ur5.torque_limits[0] == 150
    # gravity acts: holding the UR5 arm out needs shoulder torque
    assert abs(ur5.rnea(np.array([0, -1.2, 0.5, 0, 0, 0]), np.zeros(6), np.zeros(6))[1]) > 10


def test_a_request_names_a_subset(panda):
    names = panda.joint_names[:7]
    held = RobotModel(panda.pin_model, hold_positions={'panda_finger_joint1': 0.03,
                                                        'panda_finger_joint2': 0.03})
    r = Planner(held).plan(names, random_walk_waypoints(panda, names, 5, 0), 0.1, 'pmp')
    assert r.success, r.message
    assert r.joint_names == names and r.trajectory.q.shape[1] == 7
    sub = held.subset(names)
    assert sub.hold_positions == {'panda_finger_joint1': 0.03, 'panda_finger_joint2': 0.03}


CASES = [('panda', k, e2) for k in (5, 10, 20) for e2 in (0.01, 0.001)] + \
        [('ur5', k, e2) for k in (5, 10, 20) for e2 in (0.01, 0.001)]


@pytest.mark.parametrize('robot, k, eps2', CASES)
def test_real_arm_optimum_and_limits(request, robot, k, eps2):
    model = request.getfixturevalue(robot)
    names = model.joint_names[:7] if robot == 'panda' else model.joint_names
    w = random_walk_waypoints(model, names, k, seed=k)
    r = Planner(model).plan(names, w, eps2 ** 0.5, 'pmp')
    assert r.success, r.message
    assert r.method == 'pmp' or 'answered by direct' in r.message
    sub = model.subset(names)
    costs, limit, order = direct_converged(sub, w, eps2)
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, costs, limit, r.message)
    tr = r.trajectory
    tau = np.array([sub.rnea(*x) for x in zip(tr.q, tr.qd, tr.qdd)])
    np.testing.assert_allclose(tr.tau, tau, atol=1e-8)
    assert np.max(np.abs(tau) / sub.torque_limits) <= 1 + 1e-3
    assert np.max(np.abs(tr.qd) / sub.velocity_limits) <= 1 + 1e-3


def _zero_inertia_path(arm):
    """A built-in-arm path along which m_1(s) changes sign."""
    path = JointPath([[0.0, -1.0], [0.3, 0.2], [-0.2, 1.2]])
    pd = compute_path_dynamics(arm, path, path.grid(400))
    return path, pd


def test_zero_inertia_point_against_direct(arm):
    """
    m_1(s) crosses zero, and there the maximum velocity curve dips (joint 1's limit bounds
    sd, not sdd). At eps^2 >= 1e-3 the optimum stays below the dip, with few arcs and no
    chattering; at smaller eps^2 it rides joint 1's torque limit through the bottom of the
    dip, the singular point, which pmp solves by cutting the path there. Every answer is
    pmp's, and the optimum.
    """
    path, pd = _zero_inertia_path(arm)
    m1 = pd.m[:, 0]
    assert m1.min() < 0 < m1.max()           # the path really has a zero-inertia point
    s_zero = pd.s[np.argmin(np.abs(m1))]
    mvc = pd.max_velocity_curve(velocity_limits=False)
    k_dip = 50 + int(np.argmin(mvc[50:-50]))
    assert abs(pd.s[k_dip] - s_zero) < 0.01 and mvc[k_dip] < 0.5 * np.median(mvc)
    for eps2 in (0.01, 0.001, 3e-4, 1e-4):
        r = Planner(arm).plan(['joint1', 'joint2'], path.waypoints, eps2 ** 0.5, 'pmp')
        assert r.success, r.message
        assert r.method == 'pmp', r.message
        m = r.motion
        if eps2 >= 1e-3:
            assert 'singular' not in r.diagnostics['shooting'], r.message
            assert len(r.diagnostics['arcs']) <= 3, r.diagnostics['arcs']
            step = np.max(np.abs(np.diff(r.trajectory.tau, axis=0)) / arm.torque_limits)
            assert step < 0.1          # per 10 ms sample: no chattering
        else:
            assert '1 singular points' in r.diagnostics['shooting'], r.message
            # on the plan's own grid: the speed reaches the bottom of the dip
            own = r.path_dynamics.max_velocity_curve(velocity_limits=False)
            k = 50 + int(np.argmin(own[50:-50]))
            sd = np.interp(r.path_dynamics.s[k], m.y[:, 0], m.y[:, 1])
            assert 0.99 < sd / own[k] <= 1 + 1e-6
        # first order near the dip: grids fine enough for its extrapolation to hold to 2e-5
        costs, limit, _ = direct_converged(arm, path.waypoints, eps2, (800, 1600, 3200))
        assert abs(r.cost / limit - 1) < 2e-5, (r.cost, costs, limit)
        assert np.max(np.abs(r.trajectory.tau) / arm.torque_limits) <= 1 + 1e-6


# near the time optimum the direct costs converge at first order, unevenly on coarse grids:
# on the UR5's 5-waypoint walk at 1e-5 these extrapolate to within 3e-7 of pmp, where
# 1000/2000/4000 intervals were 1e-5 off
FINE_GRIDS = (1500, 3000, 6000)


@pytest.mark.parametrize('robot, eps2', [('ur5', 1e-4), ('ur5', 1e-5), ('panda', 1e-5)])
def test_singular_point_on_a_real_arm(request, robot, eps2):
    """
    The 5-waypoint walks of the real-arm set ride a joint's torque limit (the UR5's
    shoulder lift, the Panda's first joint) through a zero of its inertia term: pmp cuts
    the path at that singular point and is the converged direct optimum within 2e-5; the
    motion passes the point at the singular speed, within the limits.
    """
    model = request.getfixturevalue(robot)
    names = model.joint_names[:7] if robot == 'panda' else model.joint_names
    w = random_walk_waypoints(model, names, 5, seed=5)
    r = Planner(model).plan(names, w, eps2 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    assert '1 singular points' in r.diagnostics['shooting'], r.message
    pd = r.path_dynamics
    (s, x, _, j, _, _), = multiple.singular_points(pd, _seed(pd, eps2))
    assert abs(pd.evaluate(np.array([s]))[0][0, j]) < 1e-9          # m_j(s) = 0 there
    sd = np.interp(s, r.motion.y[:, 0], r.motion.y[:, 1])
    assert abs(sd / np.sqrt(x) - 1) < 1e-3
    # the motion through the point (the bridge between the two pieces and next to it),
    # sampled every 10 us: its accelerations are the derivative of its velocities (the
    # motion between the bridge's nodes was the interior law integrated from them, and
    # drifted off the singular slope: 1.5 % of the largest acceleration)
    t_star = np.interp(s, r.motion.y[:, 0], r.motion.t)
    t = t_star + np.arange(-2000, 2001) * 1e-5
    s_t, sd_t, u_t = r.motion.state(t)
    qd = r.path(s_t, 1) * sd_t[:, None]
    qdd = r.path(s_t, 2) * (sd_t ** 2)[:, None] + r.path(s_t, 1) * u_t[:, None]
    err = np.max(np.abs(np.gradient(qd, t, axis=0) - qdd)[1:-1]) / np.max(np.abs(qdd))
    assert err < 1e-3, err
    sub = model.subset(names)
    costs, limit, _ = direct_converged(sub, w, eps2, FINE_GRIDS)
    assert abs(r.cost / limit - 1) < 2e-5, (r.cost, costs, limit)
    tr = r.trajectory
    assert np.max(np.abs(tr.tau) / sub.torque_limits) <= 1 + 1e-6
    assert np.max(np.abs(tr.qd) / sub.velocity_limits) <= 1 + 1e-6


def test_a_singular_newton_system_is_no_step(ur5):
    """
    On this UR5 walk at eps^2 = 1e-5 one rung's Newton system is structurally singular, and
    SuperLU raises RuntimeError('failed to factorize matrix ...') instead of warning: that
    is no step (the rung fails with its reason), not an internal error. A later rung
    answers, the converged direct optimum within 2e-5.
    """
    names = ur5.joint_names
    w = random_walk_waypoints(ur5, names, 6, seed=31)
    r = Planner(ur5).plan(names, w, 1e-5 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    costs, limit, _ = direct_converged(ur5, w, 1e-5, FINE_GRIDS)
    assert abs(r.cost / limit - 1) < 2e-5, (r.cost, costs, limit)


def test_an_entry_arrived_at_on_a_torque_limit(panda):
    """
    The Panda's 10-waypoint walk at eps^2 = 1e-5 starts on joint 3's upper torque limit and
    enters its velocity boundary at s = 0.065. Newton's iterates have the segment before the
    entry arrive on that torque limit, where the arriving control does not depend on the
    costates: written on it, the entry's conditions left lam1(0) without effect (its step
    -8.6e6), the arc was removed and every seed failed (multiple._arriving_control). By pmp,
    the converged direct optimum within 2e-5.
    """
    names = panda.joint_names[:7]
    w = random_walk_waypoints(panda, names, 10, seed=10)
    r = Planner(panda).plan(names, w, 1e-5 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    costs, limit, _ = direct_converged(panda.subset(names), w, 1e-5, FINE_GRIDS)
    assert abs(r.cost / limit - 1) < 2e-5, (r.cost, costs, limit)


def test_torque_limit_arcs_forced_near_the_time_optimum(ur5):
    """
    The UR5's 20-waypoint walk at eps^2 = 1e-5 rides torque limits over much of its length,
    through 7 zero-inertia points. With the junctions inside a torque-limit arc free, every
    seed failed: there the arrival does not depend on a junction's lam2 (the bound fixes
    the state) while the interior control is so sensitive to it that Newton's iterates put
    neighbouring segments on opposite limits. From the direct solution with those segments
    forced onto its limit (multiple.solve, torque; a velocity arc whose end is on such an
    arc exits onto that limit), pmp answers: within 2e-5 of the converged direct optimum
    (exact limits on 2000/4000/8000 intervals, first order here: 3.05771, 3.05733,
    3.05714), its samples' cost within 2e-5 of the reported one, the limits kept.
    """
    names = ur5.joint_names
    w = random_walk_waypoints(ur5, names, 20, seed=20)
    r = Planner(ur5).plan(names, w, 1e-5 ** 0.5, 'pmp',
                          PlannerSettings(sample_period=0.001, planning_timeout=60))
    assert r.success and r.method == 'pmp', r.message
    assert 'singular points' in r.diagnostics['shooting'], r.message
    tr = r.trajectory
    np.testing.assert_allclose(tr.tau, ur5.rnea_many(tr.q, tr.qd, tr.qdd), atol=1e-9)
    samples = tr.t[-1] + 1e-5 * np.trapezoid(np.sum(tr.tau ** 2, axis=1), tr.t)
    assert abs(samples / r.cost - 1) < 2e-5, (samples, r.cost)
    # on a torque arc the control is at the bound of the path dynamics' splines; the
    # samples' efforts are the URDF's inverse dynamics, 1.2e-6 from them there
    assert np.max(np.abs(tr.tau) / ur5.torque_limits) <= 1 + 2e-6
    assert np.max(np.abs(tr.qd) / ur5.velocity_limits) <= 1 + 1e-6
    costs, limit, _ = direct_converged(ur5, w, 1e-5, (2000, 4000, 8000), exact_limits=True)
    assert abs(r.cost / limit - 1) < 2e-5, (r.cost, costs, limit)


def test_an_exit_onto_a_torque_limit_from_the_seed_is_only_a_guess(panda):
    """
    With the torque-limit arcs forced, a velocity arc whose last seed node is on a torque-
    limit run exits onto that limit. On the Panda's 10-waypoint walk at 1e-5 from the
    150-interval seed, joint 1's arc ending at s = 4.677 has such a run (4.677, 4.729) after
    it, but the optimum leaves the boundary onto an interior arc of 0.004 first: with that
    exit Newton found no descent in the piece (a review found it). Where a piece fails with
    such exits, it is solved again with plain exits: the same optimum as without forcing.
    """
    names = panda.joint_names[:7]
    w = random_walk_waypoints(panda, names, 10, seed=10)
    path = JointPath(w)
    pd = compute_path_dynamics(panda.subset(names), path, path.grid(1000))
    eps2 = 1e-5
    guess = _seed(pd, eps2)
    arcs = seed_arcs(pd, guess)
    points = multiple.singular_points(pd, guess)
    costs = [multiple.solve(pd, eps2, guess, arcs, 64, torque=torque, singular=points)
             for torque in (False, True)]
    plain, forced = (s.duration + eps2 * s.energy for s in costs)
    assert abs(forced / plain - 1) < 1e-8, (plain, forced)


def _walk_by_pmp(urdf, n_joints, k, seed, eps2):
    """(model of the first n_joints joints, waypoints, result) of the k-waypoint walk
    (random_walk_waypoints, seed) of that example-robot-data arm at eps2, 1 ms samples,
    strict checks, answered by pmp."""
    model = RobotModel.from_urdf_file(example_robot_urdf(urdf))
    names = model.joint_names[:n_joints]
    w = random_walk_waypoints(model, names, k, seed)
    r = Planner(model).plan(names, w, eps2 ** 0.5, 'pmp',
                            PlannerSettings(sample_period=0.001, strict_checks=True))
    assert r.success and r.method == 'pmp', r.message
    return model.subset(names), w, r


def test_an_entry_that_moves_past_a_junction():
    """
    The Kinova arm (6 joints; not among the arms of the other tests): on its 8-waypoint walk
    at eps^2 = 1e-3, Newton moved the entry of a velocity arc of joint 4 past the fixed
    junction before it, and converged there. That segment then ran backwards in time to its
    target (the motion's time went back 8 ms at the entry), and its samples missed the
    reported cost by 2.8e-4 and broke the velocity limit by 4e-5. Now a junction that an
    entry heads for is removed (multiple._newton), and arcs that still converge past one are
    placed where they converged and solved again: pmp answers, time runs forwards, the
    samples keep the strict check (cost and accelerations), and the cost is direct
    converged's.
    """
    sub, w, r = _walk_by_pmp('kinova_description/robots/kinova.urdf', 6, 8, 0, 1e-3)
    assert np.all(np.diff(r.motion.t) >= 0.0)
    costs, limit, _ = direct_converged(sub, w, 1e-3, (500, 1000, 2000))
    assert abs(r.cost / limit - 1) < 2e-6, (r.cost, costs, limit)
    tr = r.trajectory
    assert np.max(np.abs(tr.qd) / sub.velocity_limits) <= 1 + 1e-6


def test_a_corner_closer_than_the_seed_resolves():
    """
    The SO-100 (5 joints, example-robot-data; in no other test) on its 4-waypoint walk at
    eps^2 = 1e-4: its torque limits are large against its inertia, so the plan is near the
    time optimum and rides one joint's velocity limit after another, with corners between
    them 2e-7 to 1e-6 long (the 150-interval seed's interval: 0.028). From any exit the
    interior control runs to a torque limit within that sliver and brakes to rest before
    the first of the corner search's evenly spaced points, so no corner was placed, the
    seed's segments stopped, and direct answered. With points close to the exit
    (multiple._corners) pmp answers, within the scatter of the direct costs on 500, 1000
    and 2000 intervals (7e-7 apart: the grid cuts the corners differently), its corners
    as short as the optimum's, and the samples keep the strict check.
    """
    sub, w, r = _walk_by_pmp('so_arm_description/urdf/so100.urdf', 5, 4, 0, 1e-4)
    arcs = r.diagnostics['arcs']
    corners = [b - a for (k0, _, _, j0), (k, a, b, _), (k1, _, _, j1)
               in zip(arcs, arcs[1:], arcs[2:])
               if k0 == k1 == 'velocity' and k == 'interior' and j0 != j1]
    assert len(corners) == 3 and max(corners) < 1e-5, arcs
    costs, _, _ = direct_converged(sub, w, 1e-4, (500, 1000, 2000))
    assert np.all(np.abs(r.cost / costs - 1) < 1e-6), (r.cost, costs)


def _two_nodes(panda, sd, u, h, ride):
    """
    A motion of two nodes h apart at eps^2 = 1e-4 on a 5-waypoint Panda walk, starting in
    the middle of the path on the lowest velocity boundary there (joint j): sd(V, V1) and
    u(V, dV, V1, dV1) give the nodes' speeds and controls from the boundary at the two
    nodes, both nodes' lam2 the one whose interior control is the first node's; torque
    limits wide; both nodes on joint j's boundary arc if ride, on an interior arc if not.
    Returns (motion, j, s0, s1).
    """
    names = panda.joint_names[:7]
    path = JointPath(random_walk_waypoints(panda, names, 5, 0))
    pd = compute_path_dynamics(panda.subset(names), path, path.grid(400))
    vst = pd.velocity_state()
    eps2, s0 = 1e-4, 0.5 * pd.length
    j = int(np.argmin([pmp_kernel.boundary(pd.s, pd.coef, vst, k, s0)[0] for k in range(pd.n)]))
    V, dV = pmp_kernel.boundary(pd.s, pd.coef, vst, j, s0)
    sd0 = sd(V, V)[0]
    s1 = s0 + sd0 * h
    V1, dV1 = pmp_kernel.boundary(pd.s, pd.coef, vst, j, s1)
    (sd0, sd1), (u0, u1) = sd(V, V1), u(V, dV, V1, dV1)
    lam2 = multiple.lam2_of_control(pd, eps2, s0, sd0, u0)
    wide = replace(pd, tau_lo=np.full(pd.n, -1e5), tau_hi=np.full(pd.n, 1e5))
    motion = ShotMotion(t=np.array([0.0, h]),
                        y=np.array([[s0, sd0, 0.0, lam2, 0.0], [s1, sd1, 0.0, lam2, 0.0]]),
                        dy=np.zeros((2, 5)), u=np.array([u0, u1]),
                        arc=np.full(2, pmp_kernel.VELOCITY if ride else pmp_kernel.INTERIOR),
                        H=np.zeros(2), pd=wide, eps2=eps2,
                        bjoint=np.array([j, j]) if ride else None)
    return motion, j, s0, s1


def test_a_velocity_limit_passed_between_nodes_is_found(panda):
    """
    The check of a shooting answer's velocity limits looks between its nodes too: on the
    Kinova arm's 15-waypoint walk at eps^2 = 1e-2 a short interior arc between two
    velocity arcs grazed joint 1's limit by 3.2e-5 between two nodes that both kept it.
    Here two nodes below joint j's boundary, the control 200 rad/s^2 above the boundary's
    at the first and as far below it at the second: the motion between them passes the
    limit, and the check says where.
    """
    motion, j, s0, s1 = _two_nodes(panda, lambda V, V1: (V * (1 - 1e-3), 0.999 * V1),
                                   lambda V, dV, V1, dV1: (dV * V + 200.0, dV1 * V1 - 200.0),
                                   2e-3, ride=False)
    assert not velocity_excesses(motion.pd, motion.y, 1e-6)       # the nodes keep the limits
    over = velocity_excess(motion.pd, motion, 1e-6)
    assert over is not None and over[1] == j and s0 < over[0] < s1


def test_the_motion_between_nodes_rides_the_boundary_its_nodes_ride(panda):
    """
    Between two nodes on one ridden velocity boundary the motion is on it, as the shot
    was: multiple shooting rides a boundary from an entry to an exit whatever the interior
    control and, by RIDE_SLACK, past a torque limit (where an entry comes from one). The
    motion between nodes (kernel.dense, what the samples are) rode it only while the
    interior control was above the boundary's and the torque limits allowed it, and left
    it otherwise: it flew 4.7 % over the Panda's joint-3 limit within 1 ms after an entry
    from its lower torque limit (the 20-waypoint walk at eps^2 = 1e-5, from a fine seed).
    Here the interior control is 50 rad/s^2 below the boundary's.
    """
    motion, j, _, _ = _two_nodes(panda, lambda V, V1: (V, V1),
                                 lambda V, dV, V1, dV1: (dV * V - 50.0, 0.0), 1e-3,
                                 ride=True)
    pd = motion.pd
    s, sd, _ = motion.state(1e-3 * np.array([0.25, 0.5, 0.75]))
    on = [pmp_kernel.boundary(pd.s, pd.coef, pd.velocity_state(), j, x)[0] for x in s]
    np.testing.assert_allclose(sd, on, rtol=1e-9)


def _seed(pd, eps2):
    """The seed of multiple shooting at eps2 on pd's grid."""
    return solve_direct(pd, eps2 ** 0.5, nodes=seed_nodes(pd, SEED_INTERVALS))


def _finer_seed_cost(pd, eps2):
    """The cost the ladder's finer-seed rung (multiple shooting from a 400-interval direct
    solution) finds at eps2."""
    sol = ladder._finer(ladder.Problem(pd, eps2, 1.0))
    return sol.duration + eps2 * sol.energy


def test_a_cut_the_optimum_does_not_pass_is_dropped(panda):
    """
    At eps^2 = 1e-4 the Panda's 5-waypoint walk passes 2.8 % below the singular point of
    its first joint. Forced to cut there, multiple shooting finds a negative costate jump
    across it (a lower speed there would cost less), drops the cut and reaches the same
    optimum as without it, the converged direct one.
    """
    names = panda.joint_names[:7]
    w = random_walk_waypoints(panda, names, 5, seed=5)
    eps2 = 1e-4
    sub = panda.subset(names)
    path = JointPath(w)
    pd = compute_path_dynamics(sub, path, path.grid(1000))
    guess = _seed(pd, eps2)
    arcs = seed_arcs(pd, guess)
    assert multiple.singular_points(pd, guess) == []        # the seed does not ride it
    # the zero-inertia point the seed's speed comes within 5 % of, forced as a cut
    points = [(s, x, u, j, True, True) for s, x, u, j in multiple.zero_inertia_points(pd)
              if np.interp(s, guess.s, guess.x) > 0.95 * x]
    assert len(points) == 1
    kept = [a for a in arcs if a[1] > a[0]]
    uncut = multiple._solve_cut(pd, eps2, guess, kept, 64, 2000, None, 1e-6, 6, [])
    with pytest.raises(multiple._NotThrough):
        multiple._solve_cut(pd, eps2, guess, kept, 64, 2000, None, 1e-6, 6, points)
    sol = multiple.solve(pd, eps2, guess, arcs, singular=points)
    assert 'singular' not in sol.method
    J = sol.duration + eps2 * sol.energy
    assert J == pytest.approx(uncut.duration + eps2 * uncut.energy, rel=1e-12)
    costs, limit, _ = direct_converged(sub, w, eps2, (1000, 2000, 4000))
    assert abs(J / limit - 1) < 2e-6, (J, costs, limit)


def test_a_piece_between_unchanged_cuts_is_solved_once(panda, monkeypatch):
    """
    The Panda's 20-waypoint walk (seed 0) at eps^2 = 1e-4 is cut at singular points, and
    some cuts are dropped or changed on the way, each time solving the path again: a
    piece between the same two cuts is then the same problem, taken from the earlier
    solve, not solved again. The plan is the same, bit for bit, as the one that solves
    every piece anew each time, with fewer pieces solved.
    """
    names = panda.joint_names[:7]
    w = random_walk_waypoints(panda, names, 20, seed=0)
    solved, rounds = [], []
    piece, solve_cut = multiple._piece, multiple._solve_cut

    def counted(*a):
        solved.append((a[10], a[11], tuple(a[3]), a[5]))     # start, end, arcs, segments
        return piece(*a)

    def round_(*a):
        rounds.append(len(a[9]))
        return solve_cut(*a)

    monkeypatch.setattr(multiple, '_piece', counted)
    monkeypatch.setattr(multiple, '_solve_cut', round_)
    r = Planner(panda).plan(names, w, 1e-4 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    assert len(rounds) > 1 and 'singular points' in r.diagnostics['shooting'], rounds
    assert len(set(solved)) == len(solved)
    once = len(solved)
    solved.clear()
    # every round with pieces of its own
    monkeypatch.setattr(multiple, '_solve_cut', lambda *a: round_(*a[:-1], {}))
    again = Planner(panda).plan(names, w, 1e-4 ** 0.5, 'pmp')
    assert len(solved) > once
    assert (again.cost, again.motion_time) == (r.cost, r.motion_time)
    np.testing.assert_array_equal(again.trajectory.q, r.trajectory.q)
    np.testing.assert_array_equal(again.trajectory.tau, r.trajectory.tau)


def test_a_coarse_pass_stalled_on_its_noise_hands_over_to_the_fine_pass(monkeypatch):
    """
    The Baxter's left arm, a 4-waypoint walk (seed 1) at eps^2 = 1e-5: the coarse pass of
    multiple shooting (4x the fine pass's steps) on a piece cut at a touch point stalls at
    17 times the tolerance, on the noise of its steps, whose RK4 error is up to 4^4 times the fine pass's; below
    COARSE_NOISE times the tolerance it hands its iterate over to the fine pass, which
    converges. pmp answers within 1e-5 of the converged direct optimum, its samples' cost
    the reported one; where the coarse pass must reach the tolerance itself, every rung
    fails and direct answers.
    """
    baxter = RobotModel.from_urdf_file(example_robot_urdf('baxter_description/urdf/baxter.urdf'))
    names = ['left_s0', 'left_s1', 'left_e0', 'left_e1', 'left_w0', 'left_w1', 'left_w2']
    w = random_walk_waypoints(baxter, names, 4, seed=1)
    settings = PlannerSettings(sample_period=0.001)
    r = Planner(baxter).plan(names, w, 1e-5 ** 0.5, 'pmp', settings)
    assert r.success and r.method == 'pmp', r.message
    assert r.diagnostics['sample_check'].cost_error < 1e-5
    costs, limit, _ = direct_converged(baxter.subset(names), w, 1e-5, (1000, 2000, 4000))
    assert np.all(costs > r.cost) and abs(r.cost / limit - 1) < 1e-5, (r.cost, costs, limit)
    monkeypatch.setattr(multiple, 'COARSE_NOISE', 1.0)
    again = Planner(baxter).plan(names, w, 1e-5 ** 0.5, 'pmp', settings)
    assert again.success and again.method == 'direct', again.message


def test_an_end_segment_on_a_torque_limit_leaves_its_lam1_to_newton(ur5, monkeypatch):
    """
    At eps^2 = 1e-5 the UR5's 5-waypoint sine path ends on a torque limit: the segment
    from rest at the end arrives at its junction at the same speed, 0.2 % below the
    150-interval seed's, whatever its lam1. Multiple shooting on that seed takes the
    first lam1 tried and lets Newton find it (it used to fail there and go to the
    400-interval seed): the optimum the finer seed gives, and the converged direct one.
    """
    sub = ur5.subset(ur5.joint_names)
    w = panda_sine_waypoints(sub, 5)
    path = JointPath(w)
    pd = compute_path_dynamics(sub, path, path.grid(1000))
    eps2 = 1e-5
    guess = _seed(pd, eps2)
    arcs = seed_arcs(pd, guess)
    flat = []
    end_lam1 = multiple._end_lam1

    def recorded(prob, Z, col, seg, sd_target):
        one = tuple(v[seg:seg + 1].copy() for v in prob.arrays(Z))
        speeds = set()
        for x in (0.5, 1.0, 4.0):
            one[6][0] = x * 2.0 * prob.lam2_T / (prob.dt * prob.max_steps / 3.0)
            speeds.add(float(prob.shoot(one, soft=False)[0][2]))
        if seg and len(speeds) == 1:
            flat.append(speeds.pop() / sd_target - 1.0)
        return end_lam1(prob, Z, col, seg, sd_target)
    monkeypatch.setattr(multiple, '_end_lam1', recorded)
    sol = multiple.solve(pd, eps2, guess, arcs, singular=multiple.singular_points(pd, guess))
    assert flat and -5e-3 < flat[0] < 0.0, flat
    J = sol.duration + eps2 * sol.energy
    # 7e-9 apart: the torque-limit arc from rest ends at s = 0.0261 and 0.0255, where the
    # interior control leaves the limit nearly tangentially (the cost barely depends on it)
    assert J == pytest.approx(_finer_seed_cost(pd, eps2), rel=1e-7)
    costs, limit, _ = direct_converged(sub, w, eps2, (1000, 2000, 4000))
    assert abs(J / limit - 1) < 2e-5, (J, costs, limit)


def test_the_coarse_pass_goes_on_from_its_noise_floor(ur5):
    """
    On the UR5's 1000-waypoint sine path at eps^2 = 1e-3 the coarse pass of multiple
    shooting (a quarter of the steps) stalls at a junction residual of 6e-8 against its
    1e-8: its steps' noise (a step is cut at each of 998 waypoints). Below the final
    tolerance that is a start for the fine pass, which converges from there: the plan's
    first strategy answers (it used to fail, and the 400-interval seed answered), with
    the optimum that seed gives.
    """
    w = panda_sine_waypoints(ur5.subset(ur5.joint_names), 1000)
    r = Planner(ur5).plan(ur5.joint_names, w, 1e-3 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp' and 'before it' not in r.message, r.message
    # 3.6e-9 apart: their junctions differ, and with them the RK4 steps
    assert r.cost == pytest.approx(_finer_seed_cost(r.path_dynamics, r.epsilon ** 2), rel=1e-8)


def test_a_touch_of_the_seed_is_ridden_from_the_first_solve(panda, monkeypatch):
    """
    At eps^2 = 1e-2 the 150-interval seed of the Panda's sine path touches the sixth
    joint's velocity limit at one grid point (s = 5.17); the optimum rides it for 0.09.
    Multiple shooting takes the touch as an arc from the start: one Newton solve, the
    same optimum as with the arc added after a solve without it broke the limit.
    """
    names = panda.joint_names[:7]
    sub = panda.subset(names)
    path = JointPath(panda_sine_waypoints(sub))
    pd = compute_path_dynamics(sub, path, path.grid(1000))
    eps2 = 1e-2
    guess = _seed(pd, eps2)
    arcs = seed_arcs(pd, guess)
    touches = [(a, j) for a, b, j in arcs if b == a]
    assert [j for _, j in touches] == [5] and abs(touches[0][0] - 5.167) < 0.01
    solves = []
    solve_arcs = multiple._solve_arcs
    monkeypatch.setattr(multiple, '_solve_arcs',
                        lambda *a, **k: solves.append(a[3]) or solve_arcs(*a, **k))
    sol = multiple.solve(pd, eps2, guess, arcs)
    assert len(solves) == 1 and any(j == 5 and a < 5.167 < b for a, b, j in solves[0])
    ridden = [(a, b) for name, a, b, j in sol.arcs() if name == 'velocity' and j == 5]
    assert len(ridden) == 1 and 0.05 < ridden[0][1] - ridden[0][0] < 0.2, sol.arcs()
    assert velocity_excess(pd, sol.motion, 1e-6) is None
    # without the touch: a first solve breaks that limit there, and the second, with the
    # arc added, reaches the same optimum
    solves.clear()
    again = multiple.solve(pd, eps2, guess, [a for a in arcs if a[1] > a[0]])
    assert len(solves) == 2
    assert again.duration + eps2 * again.energy == pytest.approx(
        sol.duration + eps2 * sol.energy, rel=1e-9)


@pytest.mark.parametrize('name, eps2', [('bend', 1e-3), ('bend', 1e-4), ('s_curve', 1e-2),
                                         ('s_curve', 1e-3)])
def test_active_velocity_limit_against_direct(arm, name, eps2):
    """
    Velocity boundary arcs in the shooting: the optimum rides the limit, as direct's does,
    and the two shooting formulations (multiple shooting on the arcs of a coarse direct
    seed; phase-by-phase single shooting) reach the same cost.
    """
    slow = RobotModel.builtin(velocity_limits=[2.0, 2.0])
    w = ARM_PATHS[name]
    r = Planner(slow).plan(['joint1', 'joint2'], w, eps2 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    assert 'velocity arcs' in r.diagnostics['shooting'] and 'velocity (joint' in r.message
    qd = np.abs(r.trajectory.qd)
    assert np.max(qd) <= 2.0 * (1 + 1e-6) and np.max(qd) > 1.999     # active, and kept
    assert r.diagnostics['max_abs_H'] < 1e-4
    costs, limit, _ = direct_converged(slow, w, eps2)
    # direct holds the velocity limit at its grid points only, so it converges from below
    # here
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, costs, limit)
    assert abs(r.cost / costs[-1] - 1) < 1e-4
    by_phase = phases.solve(r.path_dynamics, eps2, r.time_optimal_time)
    assert abs((by_phase.duration + eps2 * by_phase.energy) / r.cost - 1) < 1e-6
    # without the limit the optimum is faster
    assert Planner(arm).plan(['joint1', 'joint2'], w, eps2 ** 0.5, 'pmp').motion_time < \
        r.motion_time


def test_panda_velocity_arcs_by_multiple_shooting(panda):
    """
    The benchmark's Panda path (10 waypoints, eps^2 = 0.005) rides joint velocity limits
    on several arcs: pmp solves it by multiple shooting with boundary arcs, at the
    optimum the refined direct solutions converge to (from below: they hold the limits at
    their grid points only).
    """
    names = panda.joint_names[:7]
    sub = panda.subset(names)
    w = panda_sine_waypoints(sub)
    eps2 = 0.005
    r = Planner(panda).plan(names, w, eps2 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    assert 'velocity arcs' in r.diagnostics['shooting'], r.message
    arcs = [a for a in r.diagnostics['arcs'] if a[0] == 'velocity']
    assert len(arcs) >= 5
    costs, limit, order = direct_converged(sub, w, eps2, grids=(500, 1000, 2000))
    assert costs[0] < costs[1] < costs[2] < r.cost and 1.5 < order < 2.5, (costs, order)
    assert abs(r.cost / limit - 1) < 1e-6, (r.cost, costs, limit)
    # the shot's nodes: on the limits where riding them, never above
    m = r.motion
    ratio = np.abs(r.path(m.y[:, 0], 1)) * m.y[:, 1:2] / sub.velocity_limits
    assert np.max(ratio) <= 1 + 1e-6
    riding = m.arc == pmp_kernel.VELOCITY
    assert riding.sum() > 100 and np.all(np.abs(np.max(ratio[riding], axis=1) - 1) < 1e-6)
    assert r.diagnostics['max_abs_H'] < 1e-5
    tr = r.trajectory
    tau = np.array([sub.rnea(*x) for x in zip(tr.q, tr.qd, tr.qdd)])
    assert np.max(np.abs(tau) / sub.torque_limits) <= 1 + 1e-6
    # between the shot's nodes the samples interpolate (cubic Hermite): 1.3e-6 measured
    assert np.max(np.abs(tr.qd) / sub.velocity_limits) <= 1 + 1e-5


def test_gravity_beyond_a_torque_limit_is_a_result(panda):
    names = panda.joint_names[:7]
    weak = RobotModel(panda.pin_model, torque_limits=[87, 5, 87, 87, 12, 12, 12, 100, 100])
    w = [[0, 0, 0, -1.5, 0, 1.5, 0], [0, 0.8, 0, -1.5, 0, 1.5, 0], [0, 1.2, 0, -1.0, 0, 1.5, 0]]
    r = Planner(weak).plan(names, w, 0.1, 'pmp')
    assert not r.success
    assert "gravity alone needs" in r.message and "joint 'panda_joint2'" in r.message
    assert 'between waypoints 0 and 1' in r.message and 'beyond its torque limit 5 N m' in \
        r.message


def test_curve_leaving_position_limits_names_joint_and_place(limited_arm):
    planner = Planner(limited_arm)
    r = planner.plan(['joint1', 'joint2'], [[0, 0], [3.1, 0.0], [3.1, 1.0]], 0.1, 'pmp')
    assert not r.success
    assert "leaves the limits of joint 'joint1'" in r.message
    assert 'between waypoints 1 and 2' in r.message and 'outside [-3.14159, 3.14159]' in \
        r.message
    r = planner.plan(['joint1', 'joint2'], [[0, 0], [4.0, 1]], 0.1, 'pmp')
    assert not r.success
    assert "path.points[1].positions[0] (joint 'joint1') = 4 is outside the joint limits" in \
        r.message
    with pytest.raises(ModelError, match=r"hold_positions\['joint2'\] = 9.0 is outside the "
                                         'joint limits'):
        RobotModel(limited_arm.pin_model, joint_names=['joint1'], hold_positions={'joint2': 9.0})


def test_builtin_arm_plans_beyond_pi(arm):
    """
    The built-in arm's joints are continuous (the paper's direct-drive arm has no position
    limits): a straight tip line whose elbow-down solution takes joint1 beyond pi plans, and
    its samples put the tip on the line.
    """
    p0, p1 = (1.6 * np.array([np.cos(a), np.sin(a)]) for a in (2.26, 2.86))
    tip = p0 + np.linspace(0, 1, 9)[:, None] * (p1 - p0)
    r2 = np.sum(tip ** 2, axis=1)
    q2 = -np.arccos((r2 - 2.0) / 2.0)                 # elbow down, links of 1 m
    q1 = np.unwrap(np.arctan2(tip[:, 1], tip[:, 0]) - np.arctan2(np.sin(q2), 1 + np.cos(q2)))
    w = np.column_stack([q1, q2])
    assert w[:, 0].max() > 3.22 > np.pi > w[:, 0].min()
    r = Planner(arm).plan(['joint1', 'joint2'], w, 0.1, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    ends = np.array([arm.tip_position(q)[:2] for q in (r.trajectory.q[0], r.trajectory.q[-1])])
    np.testing.assert_allclose(ends, [p0, p1], atol=1e-9)
    assert r.trajectory.q[:, 0].max() > 3.22


def test_an_added_arc_stays_clear_of_another_joints_arc(panda):
    """
    The converged motion breaks joint 4's limit just after the seed's arc of joint 6 ends
    (the Panda's sine path of 50 waypoints, eps^2 = 1e-4): the arc added there starts
    after that one, not inside it (which entered joint 4's boundary while the motion still
    rode joint 6's, and multiple shooting failed), and pmp answers at the optimum.
    """
    assert multiple._new_arc([(0.1, 0.9, 6)], 1.0, 4, 0.12) == (pytest.approx(0.95), 1.12, 4)
    assert multiple._new_arc([(1.05, 2.0, 6)], 1.0, 4, 0.12) == (0.88, pytest.approx(1.025), 4)
    assert multiple._new_arc([(0.1, 0.9, 4)], 1.0, 4, 0.12) == (0.88, 1.12, 4)   # same joint
    names = panda.joint_names[:7]
    w = panda_sine_waypoints(panda.subset(names), 50)
    r = Planner(panda).plan(names, w, 1e-2, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    _, limit, _ = direct_converged(panda.subset(names), w, 1e-4, grids=(400, 800, 1600))
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, limit)


def test_the_largest_eps_on_the_panda(panda):
    """
    eps = 100 (eps^2 = 1e4, the largest a request may ask for): a slow motion whose torque
    is mostly gravity. The direct method's energy cones are scaled by the gravity torque
    there (by the inertial torque alone, Clarabel failed: InsufficientProgress), t_f grows
    with eps up to it, and pmp answers at direct's cost.
    """
    names = panda.joint_names[:7]
    w = random_walk_waypoints(panda, names, 5, seed=5)
    planner = Planner(panda)
    times = [planner.plan(names, w, e, 'direct').motion_time for e in (0.3, 1.0, 3.0, 100.0)]
    assert np.all(np.diff(times) > 0), times
    r = planner.plan(names, w, 100.0, 'pmp')
    d = planner.plan(names, w, 100.0, 'direct')
    assert r.success and r.method == 'pmp', r.message
    assert d.success and abs(r.cost / d.cost - 1) < 1e-3, (r.cost, d.cost)


@pytest.mark.parametrize('method', ['direct', 'toppra'])
@pytest.mark.parametrize('robot, k, seed, passes', [('panda', 20, 20, True), ('ur5', 20, 20, True),
                                                   ('ur5', 7, 3, False)])
def test_answers_keep_the_limits_between_grid_points(panda, ur5, robot, k, seed, passes, method):
    """
    Near the time optimum (eps^2 = 1e-5, where direct answers on real arms) and at eps = 0
    (TOPP-RA). Both motions have a constant sdd per grid interval; between the grid points
    a torque (nonlinear in s) or a speed (the velocity limit curve bends and has kinks) can
    pass a limit. Both answers hold the limits inside every interval too (docs/method.md):
    the motion, sampled every 0.2 ms and its efforts from inverse dynamics, keeps them
    within 2e-4 (relative; the checks' tolerance is 1e-4). On the two 20-waypoint walks
    (passes) the same solvers holding the limits at the grid points only (solve_direct as
    the seeds use it; the time-optimal baseline of the plan) pass a limit by more than
    1e-3: the interior limits are what keeps them.
    """
    from te_planner.baseline import solve_time_optimal
    from te_planner.direct import solve_direct
    from te_planner.sampling import sample_trajectory
    model = panda if robot == 'panda' else ur5
    names = model.joint_names[:7] if robot == 'panda' else model.joint_names
    sub = model.subset(names)
    w = random_walk_waypoints(model, names, k, seed)
    eps = 1e-5 ** 0.5 if method == 'direct' else 0.0
    r = Planner(model).plan(names, w, eps, method)
    assert r.success and r.method == method, r.message

    def excess(motion):
        tr = sample_trajectory(sub, r.path, motion, 2e-4)
        return max(np.max(np.abs(tr.tau) / sub.torque_limits),
                   np.max(np.abs(tr.qd) / sub.velocity_limits)) - 1.0
    assert excess(r.motion) < 2e-4, (excess(r.motion), r.message)
    if passes:
        at_nodes = (solve_direct(r.path_dynamics, eps) if method == 'direct' else
                    solve_time_optimal(r.path, r.path_dynamics))
        assert excess(at_nodes) > 1e-3


def test_the_sparse_jacobian_is_column_by_column_finite_differences(panda, monkeypatch):
    """
    Multiple shooting's Jacobian (each column perturbs only the segments its unknown
    moves, and only the rows of the junctions those segments arrive at and its own are
    formed, all at once) against finite differences of the whole residual, one unknown at
    a time, at every Jacobian of a solve whose junctions include velocity-arc entries,
    exits and boundary ones: the same numbers (the segments not moved arrive where they
    did, so the other rows differ by exactly zero).
    """
    names = panda.joint_names[:7]
    w = panda_sine_waypoints(panda.subset(names))
    seen, jacobian = [], multiple._Problem.jacobian

    def checked(prob, Z, out, R, zscale):
        J = jacobian(prob, Z, out, R, zscale)
        dense = np.zeros((prob.nz, prob.nz))
        for c in range(prob.nz):
            for sign in (1.0, -1.0):
                Zc = Z.copy()
                Zc[c] += sign * multiple._FD_STEP * zscale[c]
                Rc, _ = prob.residual(Zc)
                if Rc is not None:
                    dense[:, c] = (Rc - R) / (sign * multiple._FD_STEP * zscale[c])
                    break
        seen.append((prob, np.max(np.abs(J.toarray() - dense)), np.max(np.abs(dense))))
        return J
    monkeypatch.setattr(multiple._Problem, 'jacobian', checked)
    r = Planner(panda).plan(names, w, 0.005 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp' and 'velocity arcs' in r.diagnostics['shooting']
    kinds = {kind for prob, _, _ in seen for _, kind, _ in prob.nodes}
    assert {multiple.FIXED, multiple.ENTRY, multiple.EXIT, multiple.BOUNDARY} <= kinds, kinds
    assert len(seen) >= 2
    for prob, diff, scale in seen:
        assert diff == 0.0 and scale > 0, (prob.M, diff, scale)


def test_a_toppra_answer_keeps_the_speed_at_its_check_points():
    """
    The Kinova arm on example-robot-data's ANYmal, a 25-waypoint walk (found by a sweep of
    arms the other tests do not use): the speed limit curve of the TOPP-RA answer bends
    between the eighths of its intervals, where its velocity rows were (the check rounds
    added the worst check points for the torques only), and the answer passed joint 3's
    velocity limit by 2.8e-4 after its last round while its message said the limits were
    kept. With the speed held at the added points too it keeps them within 1e-4.
    """
    from te_planner.sampling import sample_trajectory
    model = RobotModel.from_urdf_file(
        example_robot_urdf('anymal_b_simple_description/robots/anymal-kinova.urdf'))
    names = [f'j2s6s200_joint_{i}' for i in range(1, 7)]
    sub = model.subset(names)
    r = Planner(model).plan(names, random_walk_waypoints(model, names, 25, 1441), 0.0,
                            'toppra')
    assert r.success and r.method == 'toppra', r.message
    tr = sample_trajectory(sub, r.path, r.motion, 2e-4)
    excess = max(np.max(np.abs(tr.tau) / sub.torque_limits),
                 np.max(np.abs(tr.qd) / sub.velocity_limits)) - 1.0
    assert excess < 1e-4 and r.diagnostics['toppra_limit_excess'] < 1e-4, (excess, r.message)


@pytest.mark.parametrize('method', ['toppra', 'direct'])
def test_limits_left_passed_by_the_last_check_round_slow_the_answer(panda, method,
                                                                     monkeypatch):
    """
    Where the last check round of a TOPP-RA or direct answer leaves a limit passed inside
    a grid interval by more than the checks' tolerance, the answer is slowed uniformly
    until it keeps them at the check points (GridMotion.slowed_to_limits), and the message
    says by how much: no check round after the first here. Its samples keep the limits;
    with the rounds it is not slowed.
    """
    from te_planner import baseline, direct
    from te_planner.sampling import sample_trajectory
    monkeypatch.setattr(baseline if method == 'toppra' else direct, 'CHECK_ROUNDS', 0)
    names = panda.joint_names[:7]
    w = random_walk_waypoints(panda, names, 20, 20)
    eps = 0.0 if method == 'toppra' else 1e-5 ** 0.5
    r = Planner(panda).plan(names, w, eps, method)
    assert r.success and r.method == method, r.message
    left, slowed = (r.diagnostics[f'{method}_{k}'] for k in ('limit_excess', 'slowed'))
    assert left <= 1e-4 and slowed < 1.0, r.diagnostics
    assert f'slowed by {100 * (1 / slowed ** 0.5 - 1):.2g} %' in r.message, r.message
    assert 'to within' not in r.message, r.message
    sub = panda.subset(names)
    tr = sample_trajectory(sub, r.path, r.motion, 2e-4)
    excess = max(np.max(np.abs(tr.tau) / sub.torque_limits),
                 np.max(np.abs(tr.qd) / sub.velocity_limits)) - 1.0
    assert excess < 1e-4, excess
    monkeypatch.undo()
    s = Planner(panda).plan(names, w, eps, method)
    assert s.diagnostics[f'{method}_slowed'] == 1.0 and 'slowed' not in s.message, s.message
    assert s.diagnostics[f'{method}_limit_excess'] <= 1e-4 and 'to within' not in s.message
    assert s.motion_time < r.motion_time


def test_a_light_arm_is_not_called_not_controllable():
    """
    example-robot-data's finger_edu (inertia along the path down to 1e-7, sd^2 about 300 at
    its torque limits of 2 N m) on a 3-waypoint walk: toppra's LP tolerances are absolute,
    and every controllable set collapsed to sd = 0 ('not controllable') on every grid.
    TOPP-RA runs again in a scaled time unit where that happens: the path is planned, by
    pmp at the default grid, at most at direct's cost on the same grid, and its time is
    the TOPP-RA time within 0.1 %.
    """
    model = RobotModel.from_urdf_file(
        example_robot_urdf('finger_edu_description/robots/finger_edu.urdf'),
        torque_limits=[2.0] * 3)
    w = random_walk_waypoints(model, model.joint_names, 3, 2)
    planner = Planner(model)
    t = planner.plan(model.joint_names, w, 0.0, 'toppra')
    r = planner.plan(model.joint_names, w, 0.05, 'pmp')
    d = planner.plan(model.joint_names, w, 0.05, 'direct')
    assert t.success and r.success and d.success, (t.message, r.message, d.message)
    assert r.method == 'pmp' and r.cost <= d.cost * (1 + 1e-6), (r.cost, d.cost)
    assert abs(r.motion_time / t.motion_time - 1) < 1e-3, (t.motion_time, r.message)
    tr = r.trajectory
    tau = np.array([model.rnea(*x) for x in zip(tr.q, tr.qd, tr.qdd)])
    assert np.max(np.abs(tau - tr.tau)) < 1e-9 * 2.0


def test_a_coarse_grid_says_its_cost_is_the_splines(panda):
    """
    On 50 grid_points the path-dynamics splines' cost (the one reported) is 2.1e-4 from
    the inverse dynamics' of the published samples (the Panda's 8-waypoint walk, found by
    a sweep: the sample check failed as an internal error). The check measures that
    difference over the same samples and counts it in its tolerance; the message says
    it; a wrong reported cost is still found; on the default grid the two agree to 1e-8.
    """
    from te_planner.sampling import check_samples
    names = panda.joint_names[:7]
    w = random_walk_waypoints(panda, names, 8, 13)
    r = Planner(panda).plan(names, w, 0.2, 'pmp', PlannerSettings(grid_points=50))
    assert r.success and r.method == 'pmp', r.message
    check = r.diagnostics['sample_check']
    assert check.ok and 1e-4 < check.spline_error and \
        abs(check.cost_error / check.spline_error - 1) < 0.05, check
    assert 'the cost is that of the path-dynamics splines on' in r.message
    sub = panda.subset(names)
    for sign in (1.0, -1.0):
        wrong = r.cost * (1 + sign * 3 * check.cost_tolerance)
        bad = check_samples(r.path, r.motion, r.trajectory, 0.04, wrong, None, sub,
                            [r.path_dynamics])
        assert not bad.ok, bad
    fine = Planner(panda).plan(names, w, 0.2, 'pmp')
    assert fine.diagnostics['sample_check'].spline_error < 1e-8
    assert 'path-dynamics splines on' not in fine.message


def test_a_waypoint_on_a_position_limit_is_planned(panda, ur5):
    """A waypoint exactly on a joint's position limit: the spline through it rounded one
    ulp past it (4.4e-16) and the path was refused as leaving the limits. Planned, the
    published positions on the limit, never past it."""
    names = panda.joint_names[:7]
    w = random_walk_waypoints(panda, names, 5, 708)
    w[-1, 6] = panda.position_upper[6]
    r = Planner(panda).plan(names, w, 0.2, 'pmp')
    assert r.success, r.message
    assert np.max(r.trajectory.q[:, 6]) == panda.position_upper[6]
    w = random_walk_waypoints(ur5, ur5.joint_names, 2, 710)
    w[-1, 2] = ur5.position_upper[2]
    r = Planner(ur5).plan(ur5.joint_names, w, 0.2, 'pmp')
    assert r.success and np.max(r.trajectory.q[:, 2]) <= ur5.position_upper[2], r.message


def test_an_inaccurate_conic_solution_that_passes_a_limit_says_so(ur5):
    """
    The UR5 with torque limits just above gravity (a sweep's case): Clarabel ends
    AlmostSolved, and the direct answer passed the shoulder's torque limit by 0.87 % at
    its last grid point. The status and the message say that the solver's answer passes a
    limit (not that the grid is too coarse); the answer is now slowed until it keeps the
    limits (by 0.44 %, GridMotion.slowed_to_limits), and says so; pmp plans the same
    request within the limits, below direct's cost. The budget is 60 s: Clarabel's settings
    in turn take 7-9 s here, and with 10 s the answer depended on the machine's load
    (passing by 2.6 % instead of 0.87 % where the deadline cut its check rounds; the two
    processes of the suite and a third job on two cores).
    """
    tl = [3.0, 52.515030443490055, 16.893326563423695, 0.56, 0.56, 0.56]
    model = RobotModel.from_urdf_file(
        example_robot_urdf('ur_description/urdf/ur5_robot.urdf'), torque_limits=tl)
    w0 = random_walk_waypoints(ur5, ur5.joint_names, 4, 31)
    w = w0[0] + 0.02 * (w0 - w0[0])
    settings = PlannerSettings(planning_timeout=60.0)
    r = Planner(model).plan(ur5.joint_names, w, 0.2, 'direct', settings)
    assert r.success and r.method == 'direct', r.message
    over = np.max(np.abs(r.trajectory.tau) / tl) - 1
    status = r.diagnostics['direct_solver_status']
    assert "the solver's answer passes a limit at its grid points" in status, status
    assert f'conic solver status {status}' in r.message
    assert over < 1e-6 and r.diagnostics['direct_slowed'] < 1, (over, r.message)
    assert 'slowed by' in r.message, r.message
    p = Planner(model).plan(ur5.joint_names, w, 0.2, 'pmp', settings)
    assert p.success and p.method == 'pmp', p.message
    assert np.max(np.abs(p.trajectory.tau) / tl) < 1 + 1e-6
    assert p.cost < r.cost
