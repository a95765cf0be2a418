"""
Multiple shooting piece by piece: the path cut at points whose speeds Newton finds.

One multiple-shooting problem over a long path (a random walk of hundreds of waypoints,
thousands of junctions) asks too much of one Newton iteration: a few of its unknowns ask
for steps many times their scale, and the one damping of the whole step stalls it
(docs/limitations.md). Here the path is cut at points s_1 < ... < s_C, the speed at
each given, and each piece between two cuts is solved alone (multiple._piece, from and to
those states, its costates free at both ends).

The pieces' total cost J(x_1..x_C), x_c = sd_c^2, is the cost of the best motion through
those states. Its gradient is the costate jump at each cut: the piece after s_c starts
with lam2 = the gradient of its cost in its start speed, the piece before ends with
minus that of its end speed, so dJ/dsd_c = lam2(s_c+) - lam2(s_c-), and the optimum is
where every jump is zero (the costate continuous). The problem is convex in (sdd, sd^2)
(docs/method.md), so J is convex in the x_c (a partial minimum of a convex function):
Newton on the x_c, with the tridiagonal Hessian (each piece depends on its two ends)
from the slopes of each piece's end costates in its end speeds (multiple.end_slopes: the
implicit function theorem on its junction conditions, with the last Jacobian of its
Newton) and a line search on J, converges from the seed's speeds in a few steps.

Before that, the pieces solved from the seed are joined into the whole path's
multiple-shooting problem (multiple.join_warms) and Newton tried on it for a few
Jacobians (_joined): at the pieces' solutions its residual is only the jumps at the cuts,
and where it converges that is the answer, whose restart is a whole-path one.

A piece that fails from the seed is cut again at its thirds (of the seed's time); one that
fails on the way (in its end slopes or a trial step) is cut at its solution's middle,
where the new cut's speed is that solution's and its jump zero. Singular points
(multiple.singular_points) are fixed cuts: their pieces end and start on the singular
slope, joined by a bridge, as in multiple.solve, and the optimum must pass through them
(multiple.passes_through).
"""

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, solveh_banded

from . import multiple
from .common import (PmpFailure, PmpSolution, initial_costate, join, shot_motion,
                     velocity_excess)

PIECE_GROWTH = 256.0   # e-folds of multiple.growth a piece spans at most (the built-in arm's
                       # 30-waypoint walk of 0.05 rad steps, which multiple.solve solves
                       # whole, grows 330)
CUT_CLEARANCE = 2.0    # seed intervals a cut keeps from the seed's velocity arcs
FIRST_SPLITS = 8       # rounds of cutting the pieces that fail from the seed
MAX_SPLITS = 32        # cuts added on the way, in all
MAX_STEPS = 20         # Newton steps on the cuts
TRIAL_HALVINGS = 3     # a step whose trial pieces fail this many times in a row cuts them
JOIN_JACOBIANS = 2     # Jacobians of Newton on the joined pieces without halving its merit
LINE_HALVINGS = 6      # a step whose cost does not fall after this many halvings: no descent


@dataclass
class _Solved:
    """One piece's solution: lam2 at its start (lam1 where it starts at rest) and at its
    end, its cost, recorded segments (for common.join) and what multiple._piece returns."""

    lo: float
    hi: float
    cost: float
    parts: list
    merit: float
    hmax: float
    segments: int
    arcs: int
    warm: object

    @classmethod
    def of(cls, prob, Z, merit, warm, parts, hmax, eps2):
        cost = sum(p[0][-1] + eps2 * p[1][-1, 4] for p in parts)
        return cls(float(Z[0]), float(Z[-1]), float(cost), parts, merit, hmax, prob.M,
                   multiple._entries(prob), warm)


class _Pieces:
    """The pieces' solver: cold from the seed (multiple._piece), warm from a piece's last
    solution (multiple.again), the first where the second fails."""

    def __init__(self, pd, eps2, guess, arcs, n_seg, n_steps, deadline, tol, max_refine,
                 fresh=False):
        self.pd, self.eps2, self.guess, self.arcs = pd, eps2, guess, arcs
        self.fresh = fresh
        self.n_seg, self.n_steps, self.deadline, self.tol = n_seg, n_steps, deadline, tol
        self.max_refine = max_refine
        self.h = float(np.max(np.diff(guess.s)))
        self.avoided = _avoided(pd, guess, arcs, self.h)
        self.rpd = pd.reversed()
        self.shots = 0

    def cold(self, start, end):
        pd, g = self.pd, self.guess
        n, arcs = multiple.piece_of(g, self.arcs, self.n_seg, *multiple._span(pd, start, end))
        prob, Z, _, merit, warm, parts, hmax = multiple._piece(
            pd, self.eps2, g, arcs, self.h, n, self.n_steps, self.deadline, self.tol,
            self.max_refine, start, end)
        self.shots += prob.shots
        return _Solved.of(prob, Z, merit, warm, parts, hmax, self.eps2)

    def again(self, warm, start, end):
        """The piece from the converged Warm of the same junctions (other end states)."""
        prob, Z, out, merit, warm = multiple.again(self.pd, self.rpd, self.eps2, warm,
                                                   self.n_steps, self.deadline, self.tol,
                                                   start, end)
        self.shots += prob.shots
        parts, hmax = multiple._strict_parts(prob, Z, out, warm.u_scale)
        if multiple.parts_over(self.pd, self.eps2, parts, self.tol):
            raise PmpFailure('the piece breaks a velocity limit')
        return _Solved.of(prob, Z, merit, warm, parts, hmax, self.eps2)

    def slopes(self, sol, start, end):
        """multiple.end_slopes of the converged piece sol from start to end: from the last
        Jacobian of its Newton, or (fresh) one at its solution."""
        return multiple.end_slopes(self.pd, self.rpd, self.eps2, sol.warm, self.n_steps,
                                   self.deadline, start, end, fresh=self.fresh)

    def solve(self, start, end, warm=None):
        """The piece from start to end ((s, sd) or None: rest), from warm (a converged Warm
        of the same junctions with other end states) if given, else or where that fails
        from the seed; PmpFailure if it fails."""
        if warm is not None:
            try:
                return self.again(warm, start, end)
            except PmpFailure:
                pass
        return self.cold(start, end)


class _Cuts:
    """
    The pieces and their ends: ends[k], ends[k + 1] are piece k's, each None (rest at an
    end of the path), an int c (free cut c, at s[c] with x[c]) or a state (s, sd) (next
    to a singular point; a bridge joins it to the next piece's start).
    """

    def __init__(self, ends, s, x, bridges):
        self.ends, self.s, self.x, self.bridges = list(ends), np.asarray(s, float), \
            np.asarray(x, float), dict(bridges)

    @property
    def count(self):
        return len(self.s)

    def state(self, e, x=None):
        if e is None or isinstance(e, tuple):
            return e
        return float(self.s[e]), float(np.sqrt((self.x if x is None else x)[e]))

    def piece(self, k, x=None):
        return self.state(self.ends[2 * k], x), self.state(self.ends[2 * k + 1], x)

    @property
    def pieces(self):
        return len(self.ends) // 2

    def free(self, k):
        """(c_left, c_right) of piece k: its ends' free cuts, None where fixed."""
        a, b = self.ends[2 * k], self.ends[2 * k + 1]
        return (a if isinstance(a, int) else None), (b if isinstance(b, int) else None)

    def sides(self, c):
        """(k_left, k_right): the pieces that end and start at free cut c."""
        c = int(c)
        k = next(i for i, e in enumerate(self.ends) if isinstance(e, int) and e == c) // 2
        return k, k + 1

    def cut(self, k, s_new, x_new):
        """The cuts with piece k cut at s_new (speed^2 x_new): free cut indices renumbered."""
        c_new = int(np.searchsorted(self.s, s_new))
        s, x = np.insert(self.s, c_new, s_new), np.insert(self.x, c_new, x_new)

        def shift(e):
            return e + 1 if isinstance(e, int) and e >= c_new else e
        ends = [shift(e) for e in self.ends]
        ends[2 * k + 1:2 * k + 1] = [c_new, c_new]
        bridges = {(j + 1 if j >= k else j): p for j, p in self.bridges.items()}
        return _Cuts(ends, s, x, bridges)


def _avoided(pd, guess, arcs, h):
    """The spans no cut is placed in, sorted and merged: the seed's velocity arcs widened by
    CUT_CLEARANCE seed intervals (h) and its torque-limit runs (multiple.torque_runs) by
    half of one. On a torque limit the seed's speed is least like the optimum's (a sharp
    turn's rise and fall of the speed between the limits, which it resolves coarsely, the
    built-in arm's 200-waypoint walk, seed 3, at s = 2.45), and the piece that ends there
    must arrive at it."""
    spans = sorted([(a - CUT_CLEARANCE * h, b + CUT_CLEARANCE * h) for a, b, _ in arcs] +
                   [(a - 0.5 * h, b + 0.5 * h) for a, b, _ in multiple.torque_runs(pd, guess)])
    merged = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
        else:
            merged.append((a, b))
    return merged


def _clear(s, avoided, s_a, s_b):
    """s moved out of the avoided spans (to the nearer side), or None where that leaves the
    middle 0.8 of (s_a, s_b)."""
    for a, b in avoided:
        if a < s < b:
            s = a if s - a < b - s else b
            break
    end = 0.1 * (s_b - s_a)
    return s if s_a + end < s < s_b - end else None


def _layout(pd, guess, avoided, h, singular):
    """The first _Cuts: between the path's ends and singular points, as many pieces as
    PIECE_GROWTH e-folds of costate growth (multiple.growth) fill, cut at equal fractions
    of it, each cut moved out of the avoided spans."""
    d = multiple.SINGULAR_OFFSET * pd.length
    before = [multiple._singular_state(p, -d if p[4] else 0.0) for p in singular]
    after = [multiple._singular_state(p, d if p[5] else 0.0) for p in singular]
    s_g, E = multiple.growth(pd, guess)
    ends, cuts, bridges = [], [], {}
    for k, (a, b) in enumerate(zip([None] + after, before + [None])):
        s_a, s_b = multiple._span(pd, a, b)
        e_a, e_b = np.interp([s_a, s_b], s_g, E)
        n = int(np.ceil((e_b - e_a) / PIECE_GROWTH))
        want = np.interp(e_a + (e_b - e_a) * np.arange(n + 1) / max(n, 1), E, s_g)
        want[0], want[-1] = s_a, s_b
        inner = []
        for i in range(1, n):
            # kept within the middle of the span between its neighbours' places (not of the
            # stretch's: that left its first and last tenth uncut, the 999-waypoint walk's
            # first piece 1,530 e-folds long, which failed and was cut five times)
            s = _clear(want[i], avoided, want[i - 1], want[i + 1])
            if s is not None and (not inner or s - inner[-1] > h):
                inner.append(s)
        free = list(range(len(cuts), len(cuts) + len(inner)))
        cuts += inner
        chain = [a] + free + [b]
        for e_l, e_r in zip(chain[:-1], chain[1:]):
            ends += [e_l, e_r]
        if b is not None:
            bridges[len(ends) // 2 - 1] = k
    return _Cuts(ends, cuts, np.interp(cuts, guess.s, guess.x), bridges)


def _failed(res):
    return [k for k, r in enumerate(res) if isinstance(r, PmpFailure)]


def _solve_all(solver, cuts, x=None, old=None, which=None):
    """Each piece's _Solved (or its PmpFailure) at the cuts' speeds x (default cuts.x): the
    pieces which (default all) from old's solution of each, the others old's."""
    res = list(old) if old is not None else [None] * cuts.pieces
    for k in range(cuts.pieces):
        if which is not None and k not in which:
            continue
        start, end = cuts.piece(k, x)
        try:
            prev = None if old is None else old[k]
            res[k] = solver.solve(start, end, prev.warm if isinstance(prev, _Solved) else None)
        except PmpFailure as exc:
            res[k] = exc
    return res


def _first(solver, cuts):
    """Every piece solved from the seed; those that fail cut at their thirds of the seed's
    time and solved again (FIRST_SPLITS rounds): (cuts, solutions)."""
    g = solver.guess
    res = _solve_all(solver, cuts)
    for _ in range(FIRST_SPLITS):
        bad = _failed(res)
        if not bad:
            return cuts, res
        for k in reversed(bad):
            s_a, s_b = multiple._span(solver.pd, *cuts.piece(k))
            t_a, t_b = np.interp([s_a, s_b], g.s, g.t)
            for f in (2.0 / 3.0, 1.0 / 3.0):
                s = _clear(float(g.state(np.array([t_a + f * (t_b - t_a)]))[0][0]),
                           solver.avoided, s_a, s_b)
                if s is not None:
                    cuts = cuts.cut(k, s, float(np.interp(s, g.s, g.x)))
                    res[k:k + 1] = [None, None]
        res = _solve_all(solver, cuts, old=res, which=[k for k, r in enumerate(res)
                                                        if r is None or
                                                        isinstance(r, PmpFailure)])
    bad = _failed(res)
    if bad:
        raise PmpFailure(f'{len(bad)} of {cuts.pieces} pieces still fail after cutting them '
                         f'{FIRST_SPLITS} times: {res[bad[0]]}')
    return cuts, res


def _middle(sol):
    """The fixed junction i of the piece's solution nearest the middle of its time whose
    junction i-1 is fixed too (multiple.split_warm), or None if it has none in its middle
    three fifths."""
    nodes = sol.warm.nodes
    t = np.cumsum([p[0][-1] for p in sol.parts])        # junction i at t[i - 1]
    ok = [i for i in range(2, len(nodes)) if nodes[i - 1][1] == multiple.FIXED
          and nodes[i - 2][1] == multiple.FIXED and 0.2 < t[i - 1] / t[-1] < 0.8]
    return min(ok, key=lambda i: abs(t[i - 1] / t[-1] - 0.5)) if ok else None


def _cut_failing(solver, cuts, res, bad):
    """The pieces bad cut at a junction in the middle of their current solutions res: the
    two halves of each from its converged unknowns (multiple.split_warm; _Pieces.solve), the
    new cut's speed the solution's there and its jump zero: (cuts, res); PmpFailure where a
    piece has no such junction or a half fails."""
    for k in sorted(bad, reverse=True):
        i = _middle(res[k])
        if i is None:
            raise PmpFailure(f'piece {k} fails on the way and has no junction to cut it at')
        left, right, mid = multiple.split_warm(res[k].warm, i)
        start, end = cuts.piece(k)
        new = cuts.cut(k, mid[0], mid[1] ** 2)
        # each half from its part of the solution, else from the seed (a half whose Newton
        # from the cut fails: the built-in arm's 200-waypoint walk of seed 3 at eps = 0.1,
        # 'no descent' at a junction residual of 9e-5)
        halves = [solver.solve(start, mid, left), solver.solve(mid, end, right)]
        cuts, res = new, res[:k] + halves + res[k + 1:]
    return cuts, res


def _gradient(cuts, res, x=None):
    """dJ/dx at each free cut (x: default cuts.x): the costate jump lam2(s_c+) -
    lam2(s_c-), over 2 sd_c."""
    x = cuts.x if x is None else x
    G = np.empty(cuts.count)
    for c in range(cuts.count):
        k_l, k_r = cuts.sides(c)
        G[c] = (res[k_r].lo - res[k_l].hi) / (2.0 * np.sqrt(x[c]))
    return G


def _merit(cuts, G, ls, x=None):
    """The largest jump in lam2 at the cuts against lam2's scale ls: multiple shooting's
    merit at its junctions."""
    return float(np.max(np.abs(G * 2.0 * np.sqrt(cuts.x if x is None else x)))) / ls


def _hessian(solver, cuts, res, G):
    """The tridiagonal d2J/dx2 from each piece's end slopes (_Pieces.slopes), as upper
    banded storage for solveh_banded; (None, bad) where a piece's slopes fail (bad: those
    pieces)."""
    C = cuts.count
    # d(lo, hi of piece k)/dx of its left and right free cuts
    dlo, dhi, bad = {}, {}, []
    for k in range(cuts.pieces):
        free = cuts.free(k)
        if free == (None, None):
            continue
        try:
            S = solver.slopes(res[k], *cuts.piece(k))
        except PmpFailure:
            bad.append(k)
            continue
        for side, c in enumerate(free):
            if c is not None:
                dsd = 0.5 / np.sqrt(cuts.x[c])          # d sd / d x
                dlo[k, side], dhi[k, side] = S[0, side] * dsd, S[1, side] * dsd
    if bad:
        return None, bad
    diag, upper = np.empty(C), np.zeros(C)
    for c in range(C):
        k_l, k_r = cuts.sides(c)
        w = 2.0 * np.sqrt(cuts.x[c])
        diag[c] = (dlo[k_r, 0] - dhi[k_l, 1]) / w - G[c] / (2.0 * cuts.x[c])
        if c + 1 < C and cuts.free(k_r)[1] == c + 1:
            # d G_c / d x_{c+1} (piece k_r's right end) and d G_{c+1} / d x_c, averaged
            upper[c + 1] = 0.5 * (dlo[k_r, 1] / w - dhi[k_r, 0] / (2.0 * np.sqrt(cuts.x[c + 1])))
    return np.vstack([upper, diag]), []


def _newton_step(H, G):
    """The Newton step on the cuts, H made positive definite where the slopes left it not
    (a shift of its diagonal: from warm Jacobians they are a near iterate's)."""
    shift = 0.0
    scale = float(np.max(np.abs(H[1])))
    for _ in range(12):
        A = H.copy()
        A[1] += shift
        if len(G) == 1 and A[1, 0] > 0:      # (LAPACK's ptsv takes no 1 x 1 system)
            return -G / A[1]
        try:
            if len(G) > 1:
                return -solveh_banded(A, G)
        except LinAlgError:
            pass
        shift = max(10.0 * shift, 1e-8 * scale)
    raise PmpFailure('the cuts\' Hessian is not positive definite')


def solve(pd, eps2, guess, arcs, n_seg=64, n_steps=2000, deadline=None, tol=1e-6,
          max_refine=6, singular=()):
    """
    The optimum from the seed ``guess`` (a coarse direct solution, its velocity arcs
    ``arcs``), the path cut into pieces (see the module) and at the singular points
    (multiple.singular_points; one the optimum passes below is dropped, and it is solved
    again without it): a PmpSolution; PmpFailure where a piece fails and cutting it again
    does not help, or Newton on the cuts does not converge.
    """
    arcs = multiple.solved_arcs(guess, arcs)
    solver = _Pieces(pd, eps2, guess, arcs, n_seg, n_steps, deadline, tol, max_refine)
    singular = list(singular)
    while True:
        try:
            return _solve_cut(pd, eps2, guess, solver, singular, tol)
        except multiple._NotThrough as exc:
            del singular[exc.index]


def _solve_cut(pd, eps2, guess, solver, singular, tol):
    """solve, with the fixed cuts at singular."""
    cuts = _layout(pd, guess, solver.avoided, solver.h, singular)
    if not cuts.count:
        raise PmpFailure('the path has no room for a cut')
    cuts, res = _first(solver, cuts)
    if not cuts.bridges:
        # the whole path's Newton from the pieces joined: where it converges, the optimum
        # without Newton on the cuts
        try:
            return _joined(solver, cuts, res, tol)
        except PmpFailure:
            pass
    return _on_cuts(pd, eps2, guess, solver, cuts, res, singular, tol)


def _joined(solver, cuts, res, tol):
    """The whole path's multiple shooting from the converged pieces joined
    (multiple.join_warms): a PmpSolution (its restart a whole-path Warm); PmpFailure where
    its Newton does not converge within JOIN_JACOBIANS Jacobians without halving its
    merit or its motion fails the checks."""
    pd, eps2 = solver.pd, solver.eps2
    warms = [r.warm for r in res]
    prob, Z, zscale, rscale, lz, lr = multiple.join_warms(
        pd, solver.rpd, eps2, warms, [cuts.piece(k) for k in range(cuts.pieces)],
        solver.n_steps, solver.deadline)
    prob, Z, zscale, rscale, J, out, merit = multiple._newton(
        prob, Z, zscale, rscale, 1e-3 * tol, keep_junctions=True, stall=tol,
        max_iter=JOIN_JACOBIANS)
    if not merit < tol:
        raise PmpFailure(f'the joined pieces stall at a junction residual of {merit:.2e}')
    w = warms[0]
    sol = multiple._finish(prob, Z, out, merit, multiple.Warm(
        nodes=prob.nodes, Z=Z, J=J, zscale=zscale, rscale=rscale, lam2_z=lz, lam2_r=lr,
        T=w.T, eps2=eps2, u_scale=w.u_scale))
    if velocity_excess(pd, sol.motion, tol) is not None:
        raise PmpFailure('the joined motion breaks a velocity limit')
    sol.shots += solver.shots
    sol.method = sol.method.replace('multiple shooting',
                                    f'multiple shooting in {cuts.pieces} pieces, joined', 1)
    return sol


def _on_cuts(pd, eps2, guess, solver, cuts, res, singular, tol):
    """Newton on the cuts' speeds from the pieces res solved at them: the PmpSolution."""
    ls = multiple.lam2_scale(pd, eps2, float(np.max(np.abs(guess.a))) + 1e-9)
    splits, H, last = 0, None, np.inf
    for _ in range(MAX_STEPS + MAX_SPLITS):
        G = _gradient(cuts, res)
        J = sum(r.cost for r in res)
        merit = _merit(cuts, G, ls)
        if merit < tol:
            break
        # the last Hessian serves while the jumps fall by CHORD_RATE a step (J's Hessian
        # changes little from step to step; each one kept saves a round of every piece's
        # end slopes, a shot and a sparse solve each)
        fresh = H is None or merit > multiple.CHORD_RATE * last
        if fresh:
            H, bad = _hessian(solver, cuts, res, G)
        last = merit
        if H is None:
            if splits + len(bad) > MAX_SPLITS:
                raise PmpFailure(f'pieces fail in their end slopes after {splits} cuts')
            cuts, res = _cut_failing(solver, cuts, res, bad)
            splits += len(bad)
            continue
        step = _newton_step(H, G)
        alpha, failing = 1.0, 0
        # the speeds stay positive: x falls to a quarter at most
        while np.any(cuts.x + alpha * step < 0.25 * cuts.x):
            alpha *= 0.5
        for _ in range(LINE_HALVINGS + TRIAL_HALVINGS):
            trial = _solve_all(solver, cuts, cuts.x + alpha * step, res)
            bad = _failed(trial)
            if not bad:
                # J falls, or (where its fall is within the pieces' noise) the jumps halve
                x_t = cuts.x + alpha * step
                if (sum(r.cost for r in trial) <= J + 1e-4 * alpha * float(G @ step) or
                        _merit(cuts, _gradient(cuts, trial, x_t), ls, x_t) < 0.5 * merit):
                    break
            else:
                failing += 1
                if failing == TRIAL_HALVINGS:
                    break
            alpha *= 0.5
        else:
            if not fresh:
                H, last = None, np.inf
                continue
            raise PmpFailure(f'Newton on the cuts found no descent (jump {merit:.2e})')
        if not fresh and (bad or alpha < 1.0):
            H, last = None, np.inf          # the kept Hessian no longer serves
            continue
        if bad:
            if splits + len(bad) > MAX_SPLITS:
                raise PmpFailure(f'pieces fail on the way after {splits} cuts')
            cuts, res = _cut_failing(solver, cuts, res, bad)
            splits, H = splits + len(bad), None
            continue
        cuts = _Cuts(cuts.ends, cuts.s, cuts.x + alpha * step, cuts.bridges)
        res = trial
    else:
        raise PmpFailure(f'Newton on the cuts did not converge (jump {merit:.2e})')
    return _solution(pd, eps2, cuts, res, singular, merit, solver)


def _solution(pd, eps2, cuts, res, singular, merit, solver):
    """The PmpSolution of the converged pieces, bridged through the singular points, with
    its Restart."""
    parts = []
    for k, sol in enumerate(res):
        parts += sol.parts
        if k in cuts.bridges:
            point = singular[cuts.bridges[k]]
            (s_a, _), (s_b, _) = cuts.piece(k)[1], cuts.piece(k + 1)[0]
            if not multiple.passes_through(point, sol.hi, sol.parts[-1][4][-1],
                                           res[k + 1].lo, res[k + 1].parts[0][4][0]):
                raise multiple._NotThrough(cuts.bridges[k])
            if s_b > s_a:
                parts.append(multiple._bridge(pd, eps2, point, s_a, s_b))
    name = multiple._method(sum(r.segments for r in res), sum(r.arcs for r in res), singular)
    sol = PmpSolution(motion=shot_motion(pd, eps2, *join(parts)), lam1=res[0].lo,
                      lam2=initial_costate(pd, eps2)[0],
                      residual=max([merit] + [r.merit for r in res]),
                      max_abs_H=max(r.hmax for r in res), shots=solver.shots,
                      method=name.replace('multiple shooting',
                                          f'multiple shooting in {cuts.pieces} pieces', 1))
    sol.restart = Restart(cuts, [r.warm for r in res], list(singular), solver.guess,
                          solver.arcs, solver.n_seg, solver.max_refine)
    return sol


@dataclass
class Restart:
    """
    A converged solution in pieces, to start the same path at a nearby eps from (resolve;
    PmpSolution.restart): its cuts, each piece's multiple.Warm, the singular points it was
    cut at, and its solver's seed (guess, arcs, n_seg, max_refine: for a piece solved from
    the seed on the way).
    """

    cuts: object
    warms: list
    singular: list
    guess: object
    arcs: list
    n_seg: int
    max_refine: int


def resolve(pd, eps2, restart, n_steps=2000, deadline=None, tol=1e-6):
    """
    The optimum at eps2 from ``restart``, the same path's solution in pieces at a nearby
    eps (what the time_factor search needs between its plans, as multiple.resolve for a
    whole-path solution): each piece from its Warm at the same cuts and speeds
    (multiple.again, lam2 scaled with eps^2), then Newton on the cuts as in solve.
    PmpFailure where a piece fails there or Newton on the cuts does (the caller solves from
    the seed); the velocity limits are the caller's to check.
    """
    r = restart
    # the pieces' Newton goes on from their Jacobians at the other eps: slopes from those
    # slowed Newton on the cuts to a step's 0.15-0.2 (the built-in arm's 100-waypoint walk
    # of seed 3 at time_factor 3, six steps a plan)
    solver = _Pieces(pd, eps2, r.guess, r.arcs, r.n_seg, n_steps, deadline, tol, r.max_refine,
                     fresh=True)
    res = [solver.again(w, *r.cuts.piece(k)) for k, w in enumerate(r.warms)]
    try:
        return _on_cuts(pd, eps2, r.guess, solver, r.cuts, res, r.singular, tol)
    except multiple._NotThrough:
        raise PmpFailure('the optimum passes below a singular point it was cut at') from None
