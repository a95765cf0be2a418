"""
Multiple shooting in pieces (te_planner.pmp.pieces): the path cut at points whose speeds
Newton finds, each piece solved alone, against the whole-path solve and the planner's
other answers.
"""

import numpy as np
import pytest

from te_planner.grid_ipm import solve_on_nodes
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.planner import Planner, PlannerSettings
from te_planner.pmp import multiple, pieces
from te_planner.pmp.common import seed_arcs

from conftest import direct_converged_fine
from test_reversal import _check_smooth_samples, _walk


def _not_joined(*args):
    raise pieces.PmpFailure('not joined (the test)')


def _walk_problem(arm, k, seed, eps):
    """The path dynamics of the built-in arm's walk on the planner's grid and its direct
    solution on that whole grid (the seed the planner's last shot starts from)."""
    path = JointPath(_walk(k, seed))
    pd = compute_path_dynamics(arm, path, path.grid(1000))
    return pd, solve_on_nodes(pd, eps, None)


@pytest.fixture(scope='module')
def walk60(arm):
    """The 60-waypoint walk of seed 1 at eps = 0.1: 794 e-folds of costate growth, which
    multiple shooting solves whole (431 segments) and pieces cuts into 4."""
    return _walk_problem(arm, 60, 1, 0.1)


def test_pieces_agree_with_the_whole_path_solve(walk60, monkeypatch):
    """Two formulations of one optimum: the whole path's junctions solved at once, and the
    pieces' speeds at the cuts found by Newton on their total cost, each piece solved
    alone. The costs agree to 1e-9 (both converge to 1e-6 in lam2, the cost's error is
    second order in it), and the times at which they pass each point of the path to 1e-6;
    the pieces' motion is continuous at the cuts."""
    pd, seed = walk60
    eps2 = 0.01
    arcs = seed_arcs(pd, seed)
    singular = multiple.singular_points(pd, seed)
    whole = multiple.solve(pd, eps2, seed, arcs, 64, singular=singular)
    monkeypatch.setattr(pieces, '_joined', _not_joined)     # Newton on the cuts
    cut = pieces.solve(pd, eps2, seed, arcs, 64, singular=singular)
    assert cut.method.startswith('multiple shooting in ') and ' pieces (' in cut.method
    assert int(cut.method.split()[3]) >= 2, cut.method
    J_whole = whole.duration + eps2 * whole.energy
    J_cut = cut.duration + eps2 * cut.energy
    assert abs(J_cut / J_whole - 1) < 1e-9, (J_cut, J_whole)
    # the time is not stationary at the optimum as the cost is: first order in the lam2
    # jumps the cuts leave (within 1e-6 of lam2's scale)
    assert abs(cut.duration / whole.duration - 1) < 1e-6
    assert cut.residual < 1e-6
    # the same motion: the time at which it passes each s (smooth where sd rises and falls
    # steeply at a sharp turn, which interpolating sd between the two node sets is not)
    s = np.linspace(0.0, pd.length, 2001)
    t_whole = np.interp(s, whole.motion.y[:, 0], whole.motion.t)
    t_cut = np.interp(s, cut.motion.y[:, 0], cut.motion.t)
    assert np.max(np.abs(t_cut - t_whole)) < 1e-6 * whole.duration
    # time runs forwards through every cut, and the state does not jump at one
    t, y = cut.motion.t, cut.motion.y
    assert np.all(np.diff(t) >= 0) and np.all(np.diff(y[:, 0]) >= -1e-12)
    same_time = np.flatnonzero(np.diff(t) == 0)
    assert np.max(np.abs(y[same_time + 1, 1] - y[same_time, 1])) < 1e-9 * np.max(y[:, 1])


def test_a_piece_cut_at_a_junction_is_its_two_halves(walk60):
    """multiple.split_warm: a converged piece cut at a fixed junction in its middle gives
    two converged pieces, from and to that junction's state, whose costs add up to the
    piece's and whose costates meet there (no jump): Newton on each half starts converged
    but for the segment before the cut, now shot backwards (RK4's error)."""
    pd, seed = walk60
    eps2 = 0.01
    arcs = multiple.solved_arcs(seed, seed_arcs(pd, seed))
    solver = pieces._Pieces(pd, eps2, seed, arcs, 64, 2000, None, 1e-6, 6)
    s_a, s_b = 0.3 * pd.length, 0.6 * pd.length
    start, end = ((s, float(np.sqrt(np.interp(s, seed.s, seed.x)))) for s in (s_a, s_b))
    whole = solver.cold(start, end)
    i = pieces._middle(whole)
    assert i is not None
    left, right, mid = multiple.split_warm(whole.warm, i)
    assert s_a < mid[0] < s_b
    shots = solver.shots
    a, b = solver.again(left, start, mid), solver.again(right, mid, end)
    assert abs((a.cost + b.cost) / whole.cost - 1) < 1e-9, (a.cost, b.cost, whole.cost)
    ls = multiple.lam2_scale(pd, eps2, float(np.max(np.abs(seed.a))) + 1e-9)
    assert abs(b.lo - a.hi) < 1e-6 * ls, (a.hi, b.lo, ls)
    # far fewer shots than the piece's own solve: a Jacobian and a step or two
    assert solver.shots - shots < 0.5 * shots


def test_a_walk_no_whole_path_solve_converges_on_is_planned_in_pieces(arm):
    """
    The 100-waypoint walk of seed 3 at eps = 0.1 (1,400 e-folds of costate growth): multiple
    shooting over the whole path fails from both seeds of the ladder and from the
    whole-grid direct solution (measured; direct answered, 1 % above the optimum); in
    pieces (from that solution), the ladder's first rung on a path this long, it converges,
    within 1e-5 of the direct optimum converged on grids of 8,000-32,000 intervals (second
    order there; the conic solver's grids of 1000-4000 are still 0.1-1 % above it). The
    answer keeps the trajectory contract (efforts the inverse dynamics of the samples'
    states, the samples' cost the reported one).
    """
    w = _walk(100, 3)
    # it rides torque limits for about a millisecond at the sharpest turns (s = 2.458): the
    # samples 0.1 ms apart follow the acceleration there (as in test_reversal's walk)
    settings = PlannerSettings(planning_timeout=60.0, sample_period=1e-4, max_points=200000)
    r = Planner(arm).plan(arm.joint_names, w, 0.1, 'pmp', settings)
    assert r.success and r.method == 'pmp', r.message
    assert ' pieces' in r.diagnostics['shooting'], r.message
    assert 'before it' not in r.message, r.message
    costs, limit, order = direct_converged_fine(arm, w, 0.01)
    assert order > 1.5 and np.all(np.diff(costs) < 0), (costs, order)
    assert abs(r.cost / limit - 1) < 1e-5, (r.cost, costs, limit)
    assert r.diagnostics['sample_check'].cost_error < 1e-5
    _check_smooth_samples(arm, r)


@pytest.fixture(scope='module')
def walk60_whole(walk60):
    """The whole-path solve of walk60 (the reference of the tests below) and its cost."""
    pd, seed = walk60
    sol = multiple.solve(pd, 0.01, seed, seed_arcs(pd, seed), 64,
                         singular=multiple.singular_points(pd, seed))
    return sol.duration + 0.01 * sol.energy


def _cost(sol):
    return sol.duration + 0.01 * sol.energy


@pytest.mark.parametrize('where', ['from the seed', 'on the way'])
def test_a_failing_piece_is_cut_and_the_optimum_is_the_same(walk60, walk60_whole, where,
                                                             monkeypatch):
    """A piece that fails from the seed is cut at its thirds and solved again (_first); one
    that fails on the way, in its end slopes or a trial step, is cut at a junction in
    the middle of its last solution (_cut_failing, multiple.split_warm). Either way the
    answer is the optimum (the whole-path solve's, to 1e-9), in more pieces."""
    pd, seed = walk60
    monkeypatch.setattr(pieces, '_joined', _not_joined)     # Newton on the cuts
    plain = pieces.solve(pd, 0.01, seed, seed_arcs(pd, seed), 64,
                         singular=multiple.singular_points(pd, seed))
    s_fail = 0.5 * pd.length
    failed = []
    # from the seed: its first solve (cold); on the way: its end slopes for the Hessian
    name = 'cold' if where == 'from the seed' else 'slopes'
    real = getattr(pieces._Pieces, name)

    def fails_once(self, *args):
        s_a, s_b = multiple._span(pd, *args[-2:])
        if not failed and s_a < s_fail < s_b:
            failed.append((s_a, s_b))
            raise pieces.PmpFailure('failed (the test)')
        return real(self, *args)
    monkeypatch.setattr(pieces._Pieces, name, fails_once)
    cut = pieces.solve(pd, 0.01, seed, seed_arcs(pd, seed), 64,
                       singular=multiple.singular_points(pd, seed))
    assert failed
    n_plain, n_cut = (int(s.method.split()[3]) for s in (plain, cut))
    assert n_cut == n_plain + (2 if where == 'from the seed' else 1), (plain.method, cut.method)
    assert abs(_cost(cut) / walk60_whole - 1) < 1e-9, (_cost(cut), walk60_whole)


def test_a_pieces_end_slopes_are_those_of_its_solutions(walk60):
    """multiple.end_slopes (the implicit function theorem on a converged piece's junction
    conditions), from its Newton's last Jacobian and from one at the solution, against
    central differences of the piece solved again (multiple.again, to 1e-9 of lam2's
    scale) with each end's speed moved by 1e-4: d lam2 at either end / d sd at either end.
    These slopes make the cuts' Hessian."""
    pd, seed = walk60
    eps2 = 0.01
    arcs = multiple.solved_arcs(seed, seed_arcs(pd, seed))
    solver = pieces._Pieces(pd, eps2, seed, arcs, 64, 2000, None, 1e-6, 6)
    ends = [(s, float(np.sqrt(np.interp(s, seed.s, seed.x))))
            for s in (0.45 * pd.length, 0.47 * pd.length)]
    sol = solver.cold(*ends)
    diff = np.empty((2, 2))
    for j in range(2):
        d = 1e-4 * ends[j][1]
        moved = [[list(e) for e in ends] for _ in range(2)]
        moved[0][j][1] += d
        moved[1][j][1] -= d
        up, down = (solver.again(sol.warm, *map(tuple, m)) for m in moved)
        diff[:, j] = [(up.lo - down.lo) / (2 * d), (up.hi - down.hi) / (2 * d)]
    scale = np.max(np.abs(diff))
    # from a Jacobian at the solution, to the differences' own error; from the one its
    # Newton last used (the coarse pass's, of RK4 steps four times as long: the piece's
    # fine pass converges from it), to 4e-4 of the slopes (which slows Newton on the cuts
    # by as little)
    for fresh, tol in ((True, 1e-5), (False, 1e-3)):
        S = multiple.end_slopes(pd, solver.rpd, eps2, sol.warm, 2000, None, *ends,
                                fresh=fresh)
        assert np.max(np.abs(S - diff)) < tol * scale, (fresh, S, diff)
    # a piece from rest: no slope in its start speed
    S = multiple.end_slopes(pd, solver.rpd, eps2, solver.cold(None, ends[0]).warm, 2000,
                            None, None, ends[0])
    assert np.all(S[:, 0] == 0) and np.all(S[:, 1] != 0)


def test_the_cuts_hessian_is_that_of_the_jumps(walk60, monkeypatch):
    """pieces._hessian (from the pieces' end slopes) against central differences of the
    gradient (the jumps at the cuts over 2 sd) with each cut's x moved by 1e-4 and the two
    pieces next to it solved again: the Newton step on the cuts depends on it. From slopes
    at Jacobians at the solutions, to the differences' own error; from the Jacobians the
    pieces' Newton last used (the planner's), to 1.5e-3 here (1e-2 asked)."""
    pd, seed = walk60
    eps2 = 0.01
    arcs = multiple.solved_arcs(seed, seed_arcs(pd, seed))
    solver = pieces._Pieces(pd, eps2, seed, arcs, 64, 2000, None, 1e-6, 6)
    cuts = pieces._layout(pd, seed, solver.avoided, solver.h, [])
    cuts, res = pieces._first(solver, cuts)
    C = cuts.count
    assert C >= 2
    G = pieces._gradient(cuts, res)
    diff = np.empty((C, C))
    for c in range(C):
        d = 1e-4 * cuts.x[c]
        G_pm = []
        for sign in (1, -1):
            x = cuts.x.copy()
            x[c] += sign * d
            moved = pieces._solve_all(solver, cuts, x, res, which=set(cuts.sides(c)))
            G_pm.append(pieces._gradient(cuts, moved, x))
        diff[:, c] = (G_pm[0] - G_pm[1]) / (2 * d)
    scale = np.max(np.abs(np.diag(diff)))
    # tridiagonal: a cut's jump does not move with a cut two pieces away
    assert np.all(np.abs(np.triu(diff, 2)) < 1e-9 * scale)

    def hessian():
        H, bad = pieces._hessian(solver, cuts, res, G)
        assert not bad
        return np.diag(H[1]) + np.diag(H[0, 1:], 1) + np.diag(H[0, 1:], -1)
    last = hessian()
    assert np.max(np.abs(last - diff)) < 1e-2 * scale, (last, diff)
    monkeypatch.setattr(pieces._Pieces, 'slopes', lambda self, sol, start, end:
                        multiple.end_slopes(pd, self.rpd, eps2, sol.warm, 2000, None, start,
                                            end, fresh=True))
    fresh = hessian()
    assert np.max(np.abs(fresh - diff)) < 3e-5 * scale, (fresh, diff)


def test_pieces_joined_are_the_whole_path_solution(walk60, walk60_whole):
    """Where Newton on the whole path converges from the pieces solved from the seed, joined
    (multiple.join_warms: each cut and each piece's meeting a fixed junction), that is the
    answer: the whole-path optimum within 1e-9, and it restarts at another eps whole (multiple.resolve: the optimum at 0.012
    within 1e-9 of the whole-path solve from that eps's seed)."""
    pd, seed = walk60
    joined = pieces.solve(pd, 0.01, seed, seed_arcs(pd, seed), 64,
                          singular=multiple.singular_points(pd, seed))
    assert joined.method.startswith('multiple shooting in ') and ', joined (' in joined.method
    assert abs(_cost(joined) / walk60_whole - 1) < 1e-9, (_cost(joined), walk60_whole)
    assert joined.residual < 1e-6 and isinstance(joined.restart, multiple.Warm)
    again = multiple.resolve(pd, 0.012, joined.restart)
    seed_12 = solve_on_nodes(pd, 0.012 ** 0.5, None)
    whole = multiple.solve(pd, 0.012, seed_12, seed_arcs(pd, seed_12), 64,
                           singular=multiple.singular_points(pd, seed_12))
    J = [s.duration + 0.012 * s.energy for s in (again, whole)]
    assert abs(J[0] / J[1] - 1) < 1e-9, J


def test_a_solution_in_pieces_restarts_at_another_eps(arm, walk60, monkeypatch):
    """pieces.resolve (the time_factor search's step from one plan to the next): from the
    solution in pieces at eps^2 = 0.01 (its Restart), the optimum at 0.012, the same
    within 1e-9 as the one solved in pieces from that eps's own seed and as the whole-path
    solve. Through the planner, a time_factor request on
    a path this long is planned in pieces, each plan after the first restarted so, and its
    answer is the optimum in pieces from the seed at the eps it found."""
    pd, seed = walk60
    # (the pieces not joined into the whole path, which converges here: test below)
    monkeypatch.setattr(pieces, '_joined', _not_joined)
    sol = pieces.solve(pd, 0.01, seed, seed_arcs(pd, seed), 64,
                       singular=multiple.singular_points(pd, seed))
    assert isinstance(sol.restart, pieces.Restart)
    again = pieces.resolve(pd, 0.012, sol.restart)
    seed_12 = solve_on_nodes(pd, 0.012 ** 0.5, None)
    cold = pieces.solve(pd, 0.012, seed_12, seed_arcs(pd, seed_12), 64,
                        singular=multiple.singular_points(pd, seed_12))
    whole = multiple.solve(pd, 0.012, seed_12, seed_arcs(pd, seed_12), 64,
                           singular=multiple.singular_points(pd, seed_12))
    J = [s.duration + 0.012 * s.energy for s in (again, cold, whole)]
    assert abs(J[0] / J[1] - 1) < 1e-9 and abs(J[0] / J[2] - 1) < 1e-9, J
    assert again.residual < 1e-6

    arm_path = _walk(60, 1)
    calls = []      # (the pieces still not joined: a walk whose whole path stalls)
    real = pieces.resolve
    monkeypatch.setattr(pieces, 'resolve', lambda *a, **k: calls.append(1) or real(*a, **k))
    r = Planner(arm).plan(arm.joint_names, arm_path, 0.0, 'pmp',
                          PlannerSettings(time_factor=3.0, planning_timeout=60.0))
    assert r.success and r.method == 'pmp' and ' pieces (' in r.diagnostics['shooting'], \
        r.message
    plans = int(r.message.split('x time-optimal (')[1].split(' plan')[0])
    assert plans >= 2 and len(calls) == plans - 1, (plans, calls, r.message)
    eps2 = r.epsilon ** 2
    seed_f = solve_on_nodes(pd, eps2 ** 0.5, None)
    ref = pieces.solve(pd, eps2, seed_f, seed_arcs(pd, seed_f), 64,
                       singular=multiple.singular_points(pd, seed_f))
    assert abs(r.cost / (ref.duration + eps2 * ref.energy) - 1) < 1e-7, (r.cost, eps2)


@pytest.mark.parametrize('n', [1, 2, 5])
def test_the_cuts_newton_step_solves_the_banded_system(n):
    """pieces._newton_step on the tridiagonal Hessian in upper banded storage, for one cut
    too (which LAPACK's banded solver does not take), against a dense solve; an indefinite
    one is shifted until it is positive definite."""
    rng = np.random.default_rng(n)
    diag, upper = 2.0 + rng.random(n), np.concatenate([[0.0], 0.5 * rng.random(n - 1)])
    A = np.diag(diag) + np.diag(upper[1:], 1) + np.diag(upper[1:], -1)
    G = rng.normal(size=n)
    step = pieces._newton_step(np.vstack([upper, diag]), G)
    np.testing.assert_allclose(step, -np.linalg.solve(A, G), rtol=1e-12)
    step = pieces._newton_step(np.vstack([upper, -diag]), G)
    assert np.all(np.isfinite(step))
