"""
The PMP shooting solution checked against independent computations.

- a closed-form optimum (one joint, constant inertia);
- the direct convex solution on refined grids (Richardson limit with the observed order),
  which no feasible motion can beat;
- TOPP-RA as eps -> 0;
- inverse dynamics of the returned samples, and the Hamiltonian along the solution.
"""

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from te_planner.baseline import solve_time_optimal
from te_planner.direct import solve_direct
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.planner import Planner, PlannerSettings
from te_planner.sampling import GridMotion
from te_planner import pmp
from te_planner.pmp import multiple, single

from conftest import ARM_PATHS, direct_converged, one_joint_model, one_joint_optimum

NAMES = ['joint1', 'joint2']


@pytest.mark.parametrize('inertia', [0.5, 2.5])
@pytest.mark.parametrize('eps2', [1.0, 0.1, 0.01, 1e-3])
def test_one_joint_closed_form(inertia, eps2):
    model = one_joint_model(inertia)
    path = JointPath([[0.0], [1.0]])
    pd = compute_path_dynamics(model, path, path.grid(200))
    t_ref, J_ref = one_joint_optimum(inertia, eps2)
    sol = pmp.solve(pmp.Problem(pd, eps2, t_ref=0.5))
    J = sol.duration + eps2 * sol.energy
    assert abs(J / J_ref - 1) < 1e-6
    assert abs(sol.duration / t_ref - 1) < 1e-6
    motion = solve_direct(compute_path_dynamics(model, path, path.grid(800)), eps2 ** 0.5)
    J_direct = motion.duration + eps2 * motion.energy(pd)
    assert 0 <= J_direct / J_ref - 1 < 1e-5


@pytest.fixture(scope='module')
def planner(arm):
    return Planner(arm)


@pytest.mark.parametrize('name', sorted(ARM_PATHS))
@pytest.mark.parametrize('eps2', [0.1, 0.005, 0.001, 1e-4])
def test_pmp_cost_matches_refined_direct_optimum(planner, arm, name, eps2):
    r = planner.plan(NAMES, ARM_PATHS[name], eps2 ** 0.5, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    costs, limit, order = direct_converged(arm, ARM_PATHS[name], eps2)
    # no feasible motion beats the optimum: every direct grid lies above pmp
    assert np.all(costs >= r.cost * (1 - 1e-6)), (costs, r.cost)
    assert np.all(np.diff(costs) < 0)           # and they converge from above
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, limit, order)


def test_some_case_has_an_active_torque_limit(planner):
    r = planner.plan(NAMES, ARM_PATHS['bend'], 1e-2, 'pmp')
    arcs = [a for a, *_ in r.diagnostics['arcs']]
    assert 'upper' in arcs and 'lower' in arcs and 'interior' in arcs
    assert abs(r.diagnostics['max_torque_ratio'] - 1) < 1e-6


@pytest.mark.parametrize('name', sorted(ARM_PATHS))
@pytest.mark.parametrize('eps2', [0.005, 1e-4])
def test_samples_respect_limits_and_inverse_dynamics(planner, arm, name, eps2):
    settings = PlannerSettings(sample_period=0.002)
    r = planner.plan(NAMES, ARM_PATHS[name], eps2 ** 0.5, 'pmp', settings)
    tr = r.trajectory
    assert np.max(np.abs(tr.tau) / arm.torque_limits) <= 1 + 1e-6
    tau = np.array([arm.rnea(q, qd, qdd) for q, qd, qdd in zip(tr.q, tr.qd, tr.qdd)])
    np.testing.assert_allclose(tr.tau, tau, atol=1e-9)
    # the samples are one motion: finite differences of q and qd give back qd and qdd
    dt = np.diff(tr.t)[:, None]
    np.testing.assert_allclose(np.diff(tr.q, axis=0) / dt, 0.5 * (tr.qd[1:] + tr.qd[:-1]),
                               atol=2e-3 * np.max(np.abs(tr.qd)))
    np.testing.assert_allclose(np.diff(tr.qd, axis=0) / dt, 0.5 * (tr.qdd[1:] + tr.qdd[:-1]),
                               atol=2e-2 * np.max(np.abs(tr.qdd)))
    # and the path-dynamics form of the torque agrees with inverse dynamics
    m, b, g = r.path_dynamics.evaluate(tr.s)
    np.testing.assert_allclose(m * tr.sdd[:, None] + b * tr.sd[:, None] ** 2 + g, tr.tau,
                               atol=1e-6 * np.max(arm.torque_limits))


def _max_jump(tr):
    return np.max(np.abs(np.diff(tr.tau, axis=0)) / np.max(np.abs(tr.tau), axis=0))


def test_torque_is_continuous_and_toppra_is_not(planner, arm):
    fine = PlannerSettings(sample_period=0.001)
    finer = PlannerSettings(sample_period=0.0005)
    te = planner.plan(NAMES, ARM_PATHS['bend'], 0.005 ** 0.5, 'pmp', fine)
    te2 = planner.plan(NAMES, ARM_PATHS['bend'], 0.005 ** 0.5, 'pmp', finer)
    to = planner.plan(NAMES, ARM_PATHS['bend'], 0.0, 'toppra', fine)
    jump_te = np.max(np.abs(np.diff(te.trajectory.tau, axis=0)) / arm.torque_limits)
    jump_te2 = np.max(np.abs(np.diff(te2.trajectory.tau, axis=0)) / arm.torque_limits)
    jump_to = np.max(np.abs(np.diff(to.trajectory.tau, axis=0)) / arm.torque_limits)
    assert jump_te < 0.02          # a small fraction of the limit per 1 ms
    assert jump_to > 1.0           # TOPP-RA switches between limits
    assert 0.4 < jump_te2 / jump_te < 0.6   # and the change halves with the period


def _toppra_converged(arm, waypoints):
    """TOPP-RA's time on refined grids, Richardson-extrapolated; and its finest motion."""
    path = JointPath(waypoints)
    motions = [solve_time_optimal(path, compute_path_dynamics(arm, path, path.grid(n)))
               for n in (1000, 2000, 4000)]
    t = [m.duration for m in motions]
    order = np.log2((t[0] - t[1]) / (t[1] - t[2]))
    return t[2] - (t[1] - t[2]) / (2 ** order - 1), motions[-1]


@pytest.mark.parametrize('name', ['bend', 's_curve'])
def test_motion_time_decreases_to_toppra(planner, arm, name):
    t_opt, topp = _toppra_converged(arm, ARM_PATHS[name])
    eps2s = [1.0, 0.1, 0.01, 0.005, 0.001, 1e-4, 1e-5]
    results = [planner.plan(NAMES, ARM_PATHS[name], e ** 0.5, 'pmp') for e in eps2s]
    assert all(r.success and r.method == 'pmp' for r in results), [r.message for r in results]
    t = np.array([r.motion_time for r in results])
    assert np.all(np.diff(t) < 0)
    assert np.all(t > t_opt)
    assert t[-1] / t_opt - 1 < 0.01
    # the Hamiltonian stays at 0 (the problem is autonomous with free final time)
    assert max(r.diagnostics["max_abs_H"] for r in results) < 1e-4
    # the phase-plane curves lie below the time-optimal one (TOPP-RA on 4000 intervals,
    # whose own first-order discretisation error is a few 1e-4 near switching points)
    for r in results:
        s, sd, _ = r.motion.state(r.motion.t)
        assert np.all(sd <= np.sqrt(np.interp(s, topp.s, topp.x)) * (1 + 1e-3))


@pytest.mark.parametrize('eps2', [0.1, 1e-3, 1e-4])
def test_multiple_shooting_and_continuation_agree_with_single_shooting(arm, eps2):
    """The shooting strategies of the ladder reach the same optimum."""
    path = JointPath(ARM_PATHS['s_curve'])
    pd = compute_path_dynamics(arm, path, path.grid(1000))
    t_ref = solve_time_optimal(path, pd).duration
    problem = pmp.Problem(pd, eps2, t_ref)
    one = single.shoot(pd, eps2, problem.t_guess, 2000, None, 1e-6)
    guess, arcs = problem.seed()
    multi = multiple.solve(pd, eps2, guess, arcs, n_seg=16)
    cont = single.continuation(pd, eps2, t_ref, 2000, None, 1e-6)
    J = [s.duration + eps2 * s.energy for s in (one, multi, cont)]
    assert abs(J[1] / J[0] - 1) < 1e-7 and abs(J[2] / J[0] - 1) < 1e-7, J
    assert len(cont.continuation) >= 2 and multi.max_abs_H < 1e-4


@pytest.mark.parametrize('k, step, seed', [(6, 0.2, 11), (12, 0.1, 12), (25, 0.05, 13)])
def test_single_shooting_is_tried_last_where_one_shot_cannot_be_steered(planner, arm, k,
                                                                         step, seed):
    """
    Along a random walk the costate growth of the TOPP-RA motion passes ALONE_GROWTH
    e-folds and single shooting fails (tried here on its own), so the ladder tries it
    after multiple shooting, which answers with no failed rung before it; on a smooth path
    the growth is small and single shooting answers first.
    """
    walk = np.cumsum(np.random.default_rng(seed).uniform(-1.0, 1.0, (k, 2)) * step, axis=0)
    for waypoints, steerable in ((walk, False), (ARM_PATHS['s_curve'], True)):
        path = JointPath(waypoints)
        pd = compute_path_dynamics(arm, path, path.grid(1000))
        topp = solve_time_optimal(path, pd)
        problem = pmp.Problem(pd, 0.01, topp.duration, profile=topp)
        assert problem.steerable_alone is steerable
        r = planner.plan(NAMES, waypoints, 0.1, 'pmp')
        assert r.success and r.method == 'pmp', r.message
        if steerable:
            assert r.diagnostics['shooting'] == 'single shooting', r.message
            continue
        with pytest.raises(pmp.PmpFailure):
            single.shoot(pd, 0.01, problem.t_guess, 2000, None, 1e-6)
        assert r.diagnostics['shooting'].startswith('multiple shooting'), r.message
        assert 'single shooting' not in r.message, r.message


@pytest.mark.parametrize('name, weights, eps2', [('bend', (1.0, 4.0), 0.005),
                                                 ('s_curve', (0.25, 1.0), 0.001),
                                                 ('bend', (1.0, 0.0), 0.01)])
def test_energy_weights_against_direct(planner, arm, name, weights, eps2):
    """
    J = t_f + eps^2 * integral(tau^T W tau) dt: pmp at the converged direct optimum of the
    same weighted cost, and the reported energy is the weighted one of the samples.
    """
    settings = PlannerSettings(energy_weights=weights, sample_period=0.001)
    r = planner.plan(NAMES, ARM_PATHS[name], eps2 ** 0.5, 'pmp', settings)
    assert r.success and r.method == 'pmp', r.message
    w = np.maximum(np.array(weights), 1e-12 * max(weights))
    costs, limit, order = direct_converged(arm, ARM_PATHS[name], eps2, weights=w)
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, costs, limit)
    tr = r.trajectory
    E_w = np.trapezoid(np.sum(w * tr.tau ** 2, axis=1), tr.t)
    E_1 = np.trapezoid(np.sum(tr.tau ** 2, axis=1), tr.t)
    assert abs(E_w / r.energy - 1) < 1e-4 and abs(E_1 / r.energy - 1) > 1e-2
    # a different optimum from the unweighted one
    plain = planner.plan(NAMES, ARM_PATHS[name], eps2 ** 0.5, 'pmp')
    assert abs(plain.motion_time / r.motion_time - 1) > 1e-3


def test_energy_weights_are_validated(planner):
    for weights, text in [((1.0,), 'energy_weights has 1 entries; the model has 2 joints'),
                          ((1.0, -1.0), "energy_weights of joint 'joint2' is -1.0"),
                          ((1.0, math.nan), "energy_weights of joint 'joint2' is nan"),
                          ((0.0, 0.0), 'energy_weights are all 0')]:
        r = planner.plan(NAMES, ARM_PATHS['bend'], 0.1, 'pmp',
                         PlannerSettings(energy_weights=weights))
        assert not r.success and text in r.message, r.message


def test_near_duplicate_waypoint_in_a_smooth_path(planner, arm):
    """Two waypoints 1e-10 apart inside a 40-waypoint path: the second is dropped (the
    message says so) and pmp plans the rest, at the converged direct optimum."""
    path = JointPath(ARM_PATHS['s_curve'])
    w = path(np.linspace(0.0, path.length, 40))
    dup = np.insert(w, 21, w[20] + 1e-10, axis=0)
    r = planner.plan(arm.joint_names, dup, 0.1, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    assert 'dropped 1 repeated waypoint(s)' in r.message
    # 39 segments: the extrapolation needs the finer grids to be in its asymptotic range
    _, limit, _ = direct_converged(arm, w, 0.01, grids=(400, 800, 1600))
    assert abs(r.cost / limit - 1) < 1e-4, (r.cost, limit)


def test_the_motion_ends_at_rest_without_a_jump(arm):
    """
    The last node of a shot is its rest point, found from the shot's own last step (one
    RK4 step); the motion between nodes takes four steps there, which can still be moving
    a few 1e-9 rad/s at that time. The rest point is then moved to where that motion comes
    to rest. Found by the fuzz test (coarse steps, near the time optimum): the last sample's
    acceleration missed the derivative of the velocity by 3.3e-3, and the strict check
    made the answer an internal error.
    """
    s = PlannerSettings(pmp_steps=100, sample_period=0.0625, planning_timeout=30.0,
                        strict_checks=True)
    r = Planner(arm).plan(arm.joint_names, [[0.0, 0.0], [0.5, 0.0], [0.5, -0.5]], 1e-4, 'pmp', s)
    assert r.success and r.method == 'pmp', r.message
    t_f = r.motion.duration
    for dt in (1e-7 * t_f, 1e-5 * t_f):
        _, sd, sdd = r.motion.state(np.array([t_f - dt]))
        assert sd[0] / dt == pytest.approx(-sdd[0], rel=1e-4)


def test_forced_torque_arcs_and_a_warm_start_from_them(arm):
    """
    Multiple shooting with the seed's torque-limit arcs forced (multiple.solve, torque) finds
    the same optimum as without, its forced intervals sampled on their bound; its warm
    start at other eps starts unforced: at 2 eps^2 the torque arcs are shorter, and from
    the forced junctions resolve stopped on a negative multiplier (a review found it).
    """
    from te_planner.pmp.common import seed_arcs
    from te_planner.pmp import kernel
    path = JointPath(ARM_PATHS['s_curve'])
    pd = compute_path_dynamics(arm, path, path.grid(400))
    eps2 = 1e-4
    guess = solve_direct(pd, eps2 ** 0.5)
    arcs = seed_arcs(pd, guess)
    sols = [multiple.solve(pd, eps2, guess, arcs, 64, torque=t,
                           singular=multiple.singular_points(pd, guess)) for t in (False, True)]
    plain, forced = (s.duration + eps2 * s.energy for s in sols)
    assert abs(forced / plain - 1) < 1e-9, (plain, forced)
    motion = sols[1].motion
    on = np.flatnonzero(motion.bjoint == kernel.FORCED_HI)
    assert on.size > 10
    # every forced interval's samples on the upper bound of sdd
    k = on[np.isin(on + 1, on)]
    t = 0.5 * (motion.t[k] + motion.t[k + 1])
    s, sd, u = motion.state(t)
    m, b, g = pd.evaluate(s)
    hi = pd.u_bounds(m, b, g, sd ** 2)[1]
    np.testing.assert_allclose(u, hi, rtol=1e-12, atol=1e-12)
    assert all(kind in (multiple.FIXED, multiple.ENTRY, multiple.BOUNDARY) + multiple.EXITS
               for _, kind, _ in sols[1].restart.nodes)
    for f in (1.3, 2.0):
        again = [multiple.resolve(pd, f * eps2, s.restart) for s in sols]
        a, b2 = (x.duration + f * eps2 * x.energy for x in again)
        assert abs(b2 / a - 1) < 1e-9, (f, a, b2)


def test_the_seed_between_its_grid_points_never_falls_to_rest():
    """Multiple shooting's junctions between the seed's grid points take sd from a cubic
    spline through the grid motion's x = sd^2; where x changes fast (a random walk's sharp
    turns) that spline went below zero, and a junction there started at rest (sd 1e-6):
    its segment stopped at once, and every refinement failed. There the seed is the grid
    motion's own (x linear in s, u its interval's); elsewhere the spline is kept."""
    s = np.linspace(0.0, 1.0, 11)
    x = np.array([0.0, 0.4, 0.5, 0.6, 2.0, 0.3, 0.02, 0.5, 0.6, 0.5, 0.0])
    seed = multiple._Seed(GridMotion(s, x), [])
    spline = CubicSpline(s, x)
    fine = np.linspace(0.0, 1.0, 2001)[1:-1]
    assert np.min(spline(fine)) < 0.0               # the spline alone dips below rest
    k = np.clip(np.searchsorted(s, fine, side='right') - 1, 0, len(s) - 2)
    low = np.minimum(x[k], x[k + 1])
    assert np.all(seed.sd(fine) ** 2 >= 0.5 * low - 1e-12)
    # the intervals where the spline keeps above half the lower node are the spline's
    kept = ~seed.linear[k]
    assert np.any(kept) and np.any(~kept)
    np.testing.assert_array_equal(seed.sd(fine[kept]), np.sqrt(spline(fine[kept])))
    np.testing.assert_array_equal(seed.u(fine[kept]), 0.5 * spline(fine[kept], 1))
    np.testing.assert_array_equal(seed.u(fine[~kept]), GridMotion(s, x).a[k[~kept]])


def test_segments_shot_in_one_parallel_call_equal_each_shot_alone(arm):
    """
    kernel.segments shoots the segments of one residual in parallel (numba prange): each
    arrival row must be the one that segment gives when shot alone (no state shared
    between the iterations), bit for bit, forward and backward, in both modes; and
    kernel.record_segments, which records them in parallel once converged, each segment's
    nodes and end as one recorded shot of it alone. The built-in arm's 30-waypoint random
    walk at eps = 0.1, from its seed's junctions. (The suite runs it on one thread,
    conftest; with NUMBA_NUM_THREADS unset, on all cores.)
    """
    from te_planner.grid_ipm import solve_on_nodes
    from te_planner.pmp.common import seed_arcs
    walk = np.cumsum(np.random.default_rng(3).uniform(-1.0, 1.0, (30, 2)) * 0.05, axis=0)
    path = JointPath(walk)
    pd = compute_path_dynamics(arm, path, path.grid(1000))
    eps2 = 0.01
    guess = solve_on_nodes(pd, eps2 ** 0.5, nodes=pmp.ladder.seed_nodes(pd, 150))
    seed = multiple._Seed(guess, seed_arcs(pd, guess))
    prob = multiple._Problem(pd, pd.reversed(), eps2, multiple._place(pd, seed, 64),
                             guess.duration / 500, 6100, None)
    Z, _, _ = multiple._initial(prob, seed)
    arrays = prob.arrays(Z)
    assert prob.M > 100 and arrays[1][-1] and not arrays[1][0]
    for soft in (True, False):
        together = prob.shoot(arrays, soft)
        alone = np.concatenate([prob.shoot(tuple(a[i:i + 1] for a in arrays), soft)
                                for i in range(prob.M)])
        np.testing.assert_array_equal(together, alone)
        assert np.sum(prob.reached(together)) > 0.9 * prob.M
    # recorded in one parallel call (kernel.record_segments), each segment's nodes are the
    # ones one compiled shot of it alone records (common.integrate), and end where it ends
    from te_planner.pmp import kernel as K
    from te_planner.pmp.common import integrate, recorded
    strict = prob.shoot(arrays, soft=False, nodes=True)
    np.testing.assert_array_equal(strict[:, :6], prob.shoot(arrays, soft=False))
    ok = np.flatnonzero(prob.reached(strict))
    sub = tuple(a[ok] for a in arrays)
    recs, ends = prob.record(sub, strict[ok, 6].astype(np.int64))
    for k, i in enumerate(ok):
        kind, back, joint, s0, a, lam2, lam1, target = (x[i] for x in arrays)
        p = prob.rpd if back else pd
        v, ss, sd, l1, l2 = K.segment_start(p.s, p.coef, p.tau_lo, p.tau_hi, prob.vst, eps2,
                                            kind, joint, s0, a, lam2, lam1, False)
        res, rec = integrate(p, eps2, target, (ss, sd, l1, l2), prob.dt, prob.max_steps, None,
                             True, v)
        np.testing.assert_array_equal(ends[k], list(res) + [ss, l2])
        for got, want in zip(recs[k], recorded(res, rec)):
            np.testing.assert_array_equal(got, want)


def test_motion_between_nodes_without_velocity_limits(arm):
    """Path dynamics without velocity limits (v_max None): the motion between nodes is the
    nodes alone, also where the nodes are marked as riding a boundary (the speed of a
    ridden interval comes from its joint's limit, and there is none)."""
    path = JointPath(ARM_PATHS['bend'])
    pd = compute_path_dynamics(arm, path, path.grid(50), velocity_limits=False)
    assert pd.v_max is None
    y = np.column_stack([np.linspace(0.0, pd.length, 5), np.full(5, 0.3), np.zeros((5, 3))])
    motion = pmp.common.ShotMotion(t=np.arange(5.0), y=y, dy=np.zeros((5, 5)), u=np.zeros(5),
                                   arc=np.zeros(5, dtype=int), H=np.zeros(5), pd=pd,
                                   eps2=0.01, bjoint=np.zeros(5, dtype=int))
    np.testing.assert_array_equal(pmp.common.between_nodes(motion, pd), y[:, :2])


def test_warm_up_compiles_every_kernel_entry_point():
    """
    warm_up (run by scripts/setup) compiles, or loads from numba's cache, every compiled
    function the planner calls from Python, so that none compiles inside a plan, in its
    time budget (one that did made a fuzz plan overrun its 0.5 s budget by 2 s). In a
    fresh interpreter: warm_up only, then each `K.name(` called in te_planner's sources.
    """
    import pathlib
    import re
    import subprocess
    import sys
    root = pathlib.Path(pmp.__file__).parent.parent
    called = sorted({m for f in root.rglob('*.py')
                     for m in re.findall(r'\bK\.([a-z_0-9]+)\(', f.read_text())})
    assert {'segments', 'shoot', 'dense', 'torque_bounds_at'} <= set(called), called
    code = ('from te_planner.pmp import warm_up, kernel as K\n'
            'warm_up()\n'
            f'print([n for n in {called!r} if not getattr(K, n).signatures])\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == '[]', out.stdout
