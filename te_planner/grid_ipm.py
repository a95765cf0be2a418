"""
The direct problem with the limits at its grid points, solved on its band structure.

The same convex problem as :mod:`.direct` (``solve_direct`` without exact_limits) in the
unknowns x_1..x_N-1 = sd^2 at the interior grid points alone:

    minimise   f(x) = sum_k h_k (1 + eps^2 |tau_k|^2) / ((sqrt(x_k) + sqrt(x_k+1)) / 2)
    subject to tau_lo <= m a_k + b x + g <= tau_hi  at both ends of interval k,
               0 <= x_k <= sd_vel,k^2

(tau_k the torque at interval k's midpoint, a_k = (x_k+1 - x_k) / (2 h_k), x_0 = x_N = 0):
f is convex (a convex function of (tau, v), decreasing in v, of an affine tau and a
concave v) and every term and row couples two neighbouring unknowns only, so the Newton
systems of an interior-point method are tridiagonal. A primal-dual method (Mehrotra's
predictor-corrector, a line search on the barrier function where f's curvature makes the
full step overshoot) solves it in O(N n) work an iteration, compiled (numba). From the
TOPP-RA motion (solve_x's start; twenty-fourth session) it takes 9-35 iterations on 7-joint
arms' grids of 150-1,000 intervals at eps^2 = 1e-2..1e-5 and 8-65 on the built-in arm's
walks of 1,000-10,000 (3-9 ms on 150 intervals, 15-50 ms on 1,000); from the maximum
velocity curve alone (the seeds' start) 10-190 (up to 155 near the time optimum).

It serves the solves whose answer is a starting point: the seeds of multiple shooting,
the coarse solves of a time_factor search, the whole-grid direct solution that shooting
starts from where every strategy failed; and pmp's fallback answer where that fails too
(:func:`solve_within_limits`: the limits held between the grid points as well, by
direct's check rounds, whose added points are rows on an interval's two unknowns like
the others; from the TOPP-RA motion: 4.5-20x faster than the conic solver on the same
rounds, bench/fallback.py). ``method: direct``
keeps the conic solver (Clarabel), the independent reference this method is checked
against (test/test_grid_ipm.py compares the two). Where this one does not converge, or
no strictly feasible start exists (a gravity torque on a limit), :func:`solve_on_nodes`
and the planner's fallback hand the problem to the conic solver.
"""

import time

import numpy as np
from numba import njit

from .direct import DirectFailure, end_torque_rows, inside_rows, solve_direct, within_limits
from .sampling import GridMotion

TOLERANCE = 1e-8      # relative duality gap of an answer (Clarabel's default)
MAX_ITERATIONS = 150
# the whole-grid answers with the limits between the grid points (solve_within_limits):
# from the maximum velocity curve alone 7-joint arms' walks on grids of about 1,000
# intervals took 160-200 iterations at eps^2 = 1e-2..1e-5 (TALOS, Baxter, TIAGo, xArm7;
# 14 of 180 requests of 9 arms did not converge within 150); from the TOPP-RA motion they
# take 9-35
WITHIN_LIMITS_ITERATIONS = 300


def solve_on_nodes(pd, eps, deadline=None, nodes=None, conic=True, start=None):
    """
    The time-energy optimal GridMotion on pd's grid points ``nodes`` (default all) with
    the limits at them, as :func:`.direct.solve_direct` gives it (DirectFailure where it
    fails), by the banded interior-point method where it converges (else by the conic
    solver; not with conic=False: DirectFailure). start: solve_x's.
    """
    nodes = np.arange(len(pd.s)) if nodes is None else np.asarray(nodes, dtype=int)
    x = solve_x(pd, float(eps) ** 2, nodes, deadline, start=start)
    if x is None:
        if not conic:
            raise DirectFailure('the banded interior-point method did not converge')
        return solve_direct(pd, eps, deadline, nodes)
    motion = GridMotion(pd.s[nodes], x)
    motion.solver_status, motion.check_rounds = 'optimal', 0
    return motion


def solve_x(pd, eps2, nodes, deadline=None, extra=None, max_iter=None, info=None,
            start=None, memo=None):
    """
    x = sd^2 at pd.s[nodes] (ends 0) of the optimum, or None where the method fails
    (within max_iter iterations, default MAX_ITERATIONS). extra: None, or the points
    inside the intervals where the limits hold too (direct.inside_rows). info: a dict
    given the iterations it took. start: a GridMotion of pd's path (the TOPP-RA baseline)
    to start from, scaled down as the maximum velocity curve is without it. memo: a dict
    the caller keeps over solves of the same pd and nodes (the check rounds): what does
    not depend on extra or eps2 is computed once (the maximum velocity curves and the speed
    rows at the eighths took a fifth of the rounds' time on the 999-waypoint walk).

    From the maximum velocity curve alone the start is scaled down until the torques of
    its accelerations are inside the limits, which near the ends (at rest, on the grid's
    shortest intervals) takes a factor of 1e-4 and less; Newton then grows x by at most
    5/3 an iteration where the time term h / sd dominates the cost (the Newton decrement
    stays a third of the cost): 100-190 iterations on 7-joint arms' whole grids and 30-70
    on their seed grids, against 9-35 and 9-33 from the TOPP-RA motion. The fallback
    answer and the time_factor search's stages start from it, and from the maximum
    velocity curve where that does not converge (the built-in arm's 150-waypoint walk of
    seed 2 at eps = 0.03: not in 1,000 iterations from it, 49 from the curve); the seeds
    of multiple shooting do not: from it they are the same optimum to the tolerance,
    another point of its flat valley (sd^2 up to 1e-3 apart), and from those 3 of the
    unseen-arm sweep's 196 pmp answers were direct's (docs/limitations.md).
    """
    s = pd.s[nodes]
    h = np.diff(s)
    N = len(h)
    if N < 2:
        return None
    memo = {} if memo is None else memo
    if 'rows' not in memo:
        # the torque rows at both ends of every interval, direct's (scaled to O(1): the
        # barrier does not care; the tolerances do), flat: row j of interval k at k r + j
        R0, R1, Rg, hi, lo = end_torque_rows(pd, nodes)
        r = Rg.shape[1]
        memo['rows'] = [(np.repeat(np.arange(N), r), R0.ravel(), R1.ravel(), Rg.ravel(),
                         np.tile(hi, N), np.tile(lo, N))]
        memo['midpoints'] = pd.evaluate(0.5 * (s[:-1] + s[1:]))
        memo['xv'] = pd.x_max_velocity()[nodes][1:-1].astype(float)
        # a strictly feasible start: the maximum velocity curve scaled down (x -> c x
        # moves the torques to c tau + (1 - c) g, inside the limits for c small enough)
        memo['curve'] = pd.max_velocity_curve(iterations=16, nodes=nodes)
    rows, (mm, bm, gm), xv, curve = (memo[k] for k in ('rows', 'midpoints', 'xv', 'curve'))
    hh = (2.0 * h)[:, None]
    if extra is not None:
        if 'x_torque' not in memo:
            memo['x_torque'] = pd.max_velocity_curve(iterations=16, velocity_limits=False,
                                                     nodes=nodes) ** 2
            memo['eighths'] = _speed_rows(inside_rows(pd, nodes, (extra[0][:0], extra[1][:0]),
                                                      memo['x_torque']))
        rows = rows + memo['eighths'] + _speed_rows(
            inside_rows(pd, nodes, extra, memo['x_torque'], eighths=False))
    rk, R0, R1, Rg, hi, lo = (np.concatenate(c) for c in zip(*rows))
    order = np.argsort(rk, kind='stable')
    rk, R0, R1, Rg, hi, lo = (np.ascontiguousarray(c[order]) for c in (rk, R0, R1, Rg, hi, lo))
    if not (np.all(np.isfinite(R0)) and np.all(np.isfinite(R1)) and np.all(Rg < hi)
            and np.all(Rg > lo)):
        return None          # no strictly feasible start (gravity on a limit), or bad data
    bound = np.minimum(curve[1:-1] ** 2, 0.5 * xv)
    starts = [bound] if start is None else [
        np.minimum(np.interp(s, start.s, start.x)[1:-1], bound), bound]
    A0 = np.ascontiguousarray(-mm / hh + 0.5 * bm)
    A1 = np.ascontiguousarray(mm / hh + 0.5 * bm)
    if deadline is not None and time.monotonic() > deadline:
        return None
    used = 0
    for k, y in enumerate(starts):
        y = np.where(np.isfinite(y) & (y > 0), y, 1e-6)
        y, status, iterations = _ipm(h, A0, A1, np.ascontiguousarray(gm), rk.astype(np.int64),
                                     R0, R1, Rg, hi, lo, np.where(np.isfinite(xv), xv, np.inf),
                                     y, eps2, TOLERANCE,
                                     MAX_ITERATIONS if max_iter is None else max_iter)
        used += iterations
        if status == 0:
            break
    if info is not None:
        # all iterations, those of the answer, and whether it came from start
        info.update(iterations=used, answer=iterations, from_start=start is not None and k == 0)
    if status != 0:
        return None
    return np.concatenate([[0.0], y, [0.0]])


def _speed_rows(groups):
    """direct.inside_rows' groups with a speed row's lower bound, -inf, as -1 (its value
    x / x_vel is >= 0; the barrier needs a finite one)."""
    return [(on, c0, c1, g, up, np.maximum(low, -1.0)) for on, c0, c1, g, up, low in groups]


def solve_within_limits(pd, eps, deadline=None, check_deadline=None, start=None):
    """
    The direct answer on pd's whole grid with its limits held between the grid points
    too (solve_direct with exact_limits, its rounds: direct.within_limits) by this
    method, each round within WITHIN_LIMITS_ITERATIONS: DirectFailure where its first
    round does not converge. The compiled iterations do not look at the clock: a round
    after the first is given the iterations that fit before check_deadline at the slowest
    pace (seconds per iteration and grid point or added point) of the rounds before, and
    is not started where those are fewer than the fewest a round took.
    """
    eps2 = float(eps) ** 2
    nodes = np.arange(len(pd.s))
    check_deadline = deadline if check_deadline is None else check_deadline
    pace, took, begin, memo = [], [], [start], {}

    def solve(extra, until):
        size = len(nodes) + len(extra[0])
        most = WITHIN_LIMITS_ITERATIONS
        if pace and until is not None:
            most = min(most, int((until - time.monotonic()) / (max(pace) * size)))
            if most < min(took):
                raise DirectFailure('no time left for another check round')
        info, began = {}, time.monotonic()
        x = solve_x(pd, eps2, nodes, until, extra, most, info, begin[0], memo)
        if info.get('iterations'):
            pace.append((time.monotonic() - began) / (info['iterations'] * size))
        if x is not None:
            took.append(info['answer'])
            if not info['from_start']:
                begin[0] = None    # the next rounds from the curve too
        if x is None:
            raise DirectFailure('the banded interior-point method did not converge')
        motion = GridMotion(pd.s, x)
        motion.solver_status = 'optimal'
        return motion
    return within_limits(pd, solve, deadline, check_deadline)


# ---------------------------------------------------------------- the compiled method

@njit(cache=True, error_model='numpy')
def _torques(x, rk, R0, R1, Rg, out):
    """The rows' values at x (row i on x_k, x_k+1 of its interval k = rk[i])."""
    for i in range(rk.shape[0]):
        k = rk[i]
        out[i] = R0[i] * x[k] + R1[i] * x[k + 1] + Rg[i]


@njit(cache=True, error_model='numpy')
def _feasible(x, rk, R0, R1, Rg, hi, lo, xv, tau):
    _torques(x, rk, R0, R1, Rg, tau)
    N = x.shape[0] - 1
    for i in range(tau.shape[0]):
        if not (lo[i] < tau[i] < hi[i]):
            return False
    for i in range(N - 1):
        if not (0.0 < x[i + 1] < xv[i]):
            return False
    return True


@njit(cache=True, error_model='numpy')
def _f(x, h, A0, A1, gm, eps2):
    N, n = gm.shape
    total = 0.0
    for k in range(N):
        e = 0.0
        for j in range(n):
            t = A0[k, j] * x[k] + A1[k, j] * x[k + 1] + gm[k, j]
            e += t * t
        total += h[k] * (1.0 + eps2 * e) / (0.5 * (np.sqrt(x[k]) + np.sqrt(x[k + 1])))
    return total


@njit(cache=True, error_model='numpy')
def _merit(x, h, A0, A1, gm, eps2, rk, R0, R1, Rg, hi, lo, xv, mu, tau):
    """f - mu * sum log(slacks), inf outside the strict interior."""
    if not _feasible(x, rk, R0, R1, Rg, hi, lo, xv, tau):
        return np.inf
    N = x.shape[0] - 1
    logs = 0.0
    for i in range(tau.shape[0]):
        logs += np.log(hi[i] - tau[i]) + np.log(tau[i] - lo[i])
    for i in range(N - 1):
        logs += np.log(x[i + 1])
        if np.isfinite(xv[i]):
            logs += np.log(xv[i] - x[i + 1])
    return _f(x, h, A0, A1, gm, eps2) - mu * logs


@njit(cache=True, error_model='numpy')
def _f_derivatives(x, h, A0, A1, gm, eps2, grad, diag, off):
    """f's gradient and tridiagonal Hessian in the unknowns x_1..x_N-1."""
    N, n = gm.shape
    grad[:] = 0.0
    diag[:] = 0.0
    off[:] = 0.0
    for k in range(N):
        r, r0, r1, r00, r01, r11 = 1.0, 0.0, 0.0, 0.0, 0.0, 0.0
        for j in range(n):
            a0, a1 = A0[k, j], A1[k, j]
            t = a0 * x[k] + a1 * x[k + 1] + gm[k, j]
            r += eps2 * t * t
            r0 += 2.0 * eps2 * t * a0
            r1 += 2.0 * eps2 * t * a1
            r00 += 2.0 * eps2 * a0 * a0
            r01 += 2.0 * eps2 * a0 * a1
            r11 += 2.0 * eps2 * a1 * a1
        q0, q1 = np.sqrt(x[k]), np.sqrt(x[k + 1])
        v = 0.5 * (q0 + q1)
        v0 = 0.25 / q0 if k > 0 else 0.0
        v1 = 0.25 / q1 if k < N - 1 else 0.0
        v00 = -0.125 / (x[k] * q0) if k > 0 else 0.0
        v11 = -0.125 / (x[k + 1] * q1) if k < N - 1 else 0.0
        hv = h[k] / v
        g0 = hv * (r0 - r * v0 / v)
        g1 = hv * (r1 - r * v1 / v)
        h00 = hv * (r00 - 2.0 * r0 * v0 / v + 2.0 * r * v0 * v0 / v ** 2 - r * v00 / v)
        h11 = hv * (r11 - 2.0 * r1 * v1 / v + 2.0 * r * v1 * v1 / v ** 2 - r * v11 / v)
        h01 = hv * (r01 - (r0 * v1 + r1 * v0) / v + 2.0 * r * v0 * v1 / v ** 2)
        # unknown i is x_i+1: interval k holds unknowns k-1 (x_k) and k (x_k+1)
        if k > 0:
            grad[k - 1] += g0
            diag[k - 1] += h00
        if k < N - 1:
            grad[k] += g1
            diag[k] += h11
        if 0 < k < N - 1:
            off[k - 1] += h01


@njit(cache=True, error_model='numpy')
def _rows_transposed(rk, R0, R1, wt, wy, wv, out):
    """C^T w for the rows tau - hi <= 0 / lo - tau <= 0 (wt: the weights of the upper
    rows less those of the lower), -x <= 0 (wy) and x - xv <= 0 (wv). Each interval's
    rows are summed first, then added (the order of the sums of the seeds' solves
    before the rows were held flat: their last digits decide some marginal shots)."""
    M = out.shape[0]
    for i in range(M):
        out[i] = wv[i] - wy[i]
    T = rk.shape[0]
    i = 0
    while i < T:
        k = rk[i]
        c0, c1 = 0.0, 0.0
        while i < T and rk[i] == k:
            c0 += wt[i] * R0[i]
            c1 += wt[i] * R1[i]
            i += 1
        if k > 0:
            out[k - 1] += c0
        if k < M:
            out[k] += c1


@njit(cache=True, error_model='numpy')
def _ldl(diag, off, d, l):
    """The LDL^T factors (d, l) of the symmetric tridiagonal matrix (diag, off); False
    where a pivot is not positive."""
    n = len(diag)
    d[0] = diag[0]
    if not d[0] > 0.0:
        return False
    for i in range(1, n):
        l[i - 1] = off[i - 1] / d[i - 1]
        d[i] = diag[i] - l[i - 1] * off[i - 1]
        if not d[i] > 0.0:
            return False
    return True


@njit(cache=True, error_model='numpy')
def _ldl_solve(d, l, rhs, out):
    """Solve L D L^T out = rhs."""
    n = len(d)
    out[0] = rhs[0]
    for i in range(1, n):
        out[i] = rhs[i] - l[i - 1] * out[i - 1]
    for i in range(n):
        out[i] /= d[i]
    for i in range(n - 2, -1, -1):
        out[i] -= l[i] * out[i + 1]


@njit(cache=True, error_model='numpy')
def _ipm(h, A0, A1, gm, rk, R0, R1, Rg, hi, lo, xv, y0, eps2, tol, max_iter):
    """
    Primal-dual interior point from the strictly feasible y0 (scaled down until it is).
    Returns (y, status, iterations): status 0 converged, 1 no strictly feasible start, 2
    iterations exhausted, 3 no progress (line search), 4 numerical failure.

    Written in loops over preallocated arrays (no array expressions: those took numba
    half a minute to compile). The T rows (torques, and speeds inside intervals) are
    held flat, row i on the ends x_k, x_k+1 of interval k = rk[i] (increasing); the
    bound rows x >= 0 and x <= xv one per unknown, the upper one only where xv is finite
    (fin = 1).
    """
    N = h.shape[0]
    M = N - 1
    T = rk.shape[0]
    x = np.zeros(N + 1)
    tau = np.empty(T)
    fin = np.empty(M)
    for i in range(M):
        fin[i] = 1.0 if np.isfinite(xv[i]) else 0.0
    # strictly feasible start
    c = 1.0
    for _ in range(60):
        for i in range(M):
            x[i + 1] = c * y0[i]
        if _feasible(x, rk, R0, R1, Rg, hi, lo, xv, tau):
            break
        c *= 0.5
    else:
        return y0, 1, 0
    y = x[1:N].copy()
    # slacks s and duals l of the rows: upper torque (u), lower torque (l), x >= 0 (y),
    # x <= xv (v)
    su, sl, lu, ll = np.empty(T), np.empty(T), np.empty(T), np.empty(T)
    sy, sv, ly, lv = np.empty(M), np.empty(M), np.empty(M), np.empty(M)
    _slacks(y, tau, hi, lo, xv, fin, su, sl, sy, sv)
    n_rows = 2 * T + M
    for i in range(M):
        n_rows += int(fin[i])
    mu0 = _f(x, h, A0, A1, gm, eps2) / n_rows
    for i in range(T):
        lu[i], ll[i] = mu0 / su[i], mu0 / sl[i]
    for i in range(M):
        ly[i] = mu0 / sy[i]
        lv[i] = mu0 / sv[i] if fin[i] else 0.0
    grad, dg, og = np.empty(M), np.empty(M), np.empty(max(M - 1, 0))
    rd, tmp, rhs, dy, work = np.empty(M), np.empty(M), np.empty(M), np.empty(M), np.empty(M)
    diag, off = np.empty(M), np.empty(max(M - 1, 0))
    dx = np.zeros(N + 1)
    wt = np.empty(T)
    wu, wl, wy, wv = np.empty(T), np.empty(T), np.empty(M), np.empty(M)
    cu, cl, cy, cv = np.empty(T), np.empty(T), np.empty(M), np.empty(M)
    dtau, dlu, dll = np.empty(T), np.empty(T), np.empty(T)
    dsv, dly, dlv = np.empty(M), np.empty(M), np.empty(M)
    cy_, cv_ = np.empty(M), np.empty(M)
    xt = np.zeros(N + 1)
    piv, low = np.empty(M), np.empty(max(M - 1, 0))     # the LDL^T factors
    ap, ad, slope, target = 0.0, 0.0, 0.0, 0.0
    for it in range(max_iter):
        _f_derivatives(x, h, A0, A1, gm, eps2, grad, dg, og)
        for i in range(T):
            wt[i] = lu[i] - ll[i]
        _rows_transposed(rk, R0, R1, wt, ly, lv, tmp)
        for i in range(M):
            rd[i] = grad[i] + tmp[i]
        gap = (_sum_products(lu, su) + _sum_products(ll, sl) + _sum_products(ly, sy)
               + _sum_products3(lv, sv, fin))
        mu = gap / n_rows
        f = _f(x, h, A0, A1, gm, eps2)
        if not (np.isfinite(f) and np.isfinite(gap)):
            return y, 4, it
        # the normal matrix: f's Hessian + C^T (lambda / s) C, tridiagonal
        for i in range(T):
            wu[i], wl[i] = lu[i] / su[i], ll[i] / sl[i]
        for i in range(M):
            wy[i] = ly[i] / sy[i]
            wv[i] = lv[i] / sv[i] if fin[i] else 0.0
            diag[i] = dg[i] + wy[i] + wv[i]
        off[:] = og
        i = 0
        while i < T:          # each interval's rows summed first (_rows_transposed)
            k = rk[i]
            d00, d11, d01 = 0.0, 0.0, 0.0
            while i < T and rk[i] == k:
                w = wu[i] + wl[i]
                d00 += w * R0[i] * R0[i]
                d11 += w * R1[i] * R1[i]
                d01 += w * R0[i] * R1[i]
                i += 1
            if k > 0:
                diag[k - 1] += d00
            if k < N - 1:
                diag[k] += d11
            if 0 < k < N - 1:
                off[k - 1] += d01
        # converged: the duality gap and the Newton decrement of the dual residual (the
        # reduction of f a step would bring) small against f
        if not _ldl(diag, off, piv, low):
            return y, 4, it
        _ldl_solve(piv, low, rd, dy)
        decrement = np.dot(rd, dy)
        if gap < tol * f and decrement < tol * f:
            return y, 0, it
        # phase 0: the predictor (affine scaling) direction, which gives sigma; 1: the
        # corrector, centred at target = sigma mu with the predictor's second-order term;
        # 2: the same without that term, where 1 does not descend the barrier function
        sigma, target = 0.0, 0.0
        for i in range(T):
            cu[i], cl[i] = lu[i] * su[i], ll[i] * sl[i]
        for i in range(M):
            cy[i], cv[i] = ly[i] * sy[i], lv[i] * sv[i]
        for phase in range(3):
            # rhs = -rd + C^T (rc / s), rc = lambda s - target (+ second-order terms)
            for i in range(T):
                wt[i] = cu[i] / su[i] - cl[i] / sl[i]
            for i in range(M):
                cy_[i] = cy[i] / sy[i]
                cv_[i] = cv[i] / sv[i] if fin[i] else 0.0
            _rows_transposed(rk, R0, R1, wt, cy_, cv_, tmp)
            for i in range(M):
                rhs[i] = -rd[i] + tmp[i]
            _ldl_solve(piv, low, rhs, dy)
            for i in range(M):
                dx[i + 1] = dy[i]
            for i in range(T):
                k = rk[i]
                dtau[i] = R0[i] * dx[k] + R1[i] * dx[k + 1]
            # ds = -C dy (dsu = -dtau, dsl = dtau, dsy = dy); dlambda = W C dy - rc / s
            for i in range(T):
                dlu[i] = wu[i] * dtau[i] - cu[i] / su[i]
                dll[i] = -wl[i] * dtau[i] - cl[i] / sl[i]
            for i in range(M):
                dsv[i] = -dy[i] if fin[i] else 0.0
                dly[i] = -wy[i] * dy[i] - cy[i] / sy[i]
                dlv[i] = wv[i] * dy[i] - cv[i] / sv[i] if fin[i] else 0.0
            ap = min(1.0, _max_step(su, dtau, -1.0), _max_step(sl, dtau, 1.0),
                     _max_step(sy, dy, 1.0), _max_step(sv, dsv, 1.0))
            ad = min(1.0, _max_step(lu, dlu, 1.0), _max_step(ll, dll, 1.0),
                     _max_step(ly, dly, 1.0), _max_step(lv, dlv, 1.0))
            if phase == 0:
                aff = 0.0
                for i in range(T):
                    aff += (lu[i] + ad * dlu[i]) * (su[i] + ap * -dtau[i])
                a2 = 0.0
                for i in range(T):
                    a2 += (ll[i] + ad * dll[i]) * (sl[i] + ap * dtau[i])
                a3 = 0.0
                for i in range(M):
                    a3 += (ly[i] + ad * dly[i]) * (sy[i] + ap * dy[i])
                a4 = 0.0
                for i in range(M):
                    a4 += (lv[i] + ad * dlv[i]) * (sv[i] + ap * dsv[i]) * fin[i]
                aff = aff + a2 + a3 + a4
                sigma = min(1.0, (aff / gap) ** 3)
                target = sigma * mu
                for i in range(T):
                    cu[i] = lu[i] * su[i] + dlu[i] * -dtau[i] - target
                    cl[i] = ll[i] * sl[i] + dll[i] * dtau[i] - target
                for i in range(M):
                    cy[i] = ly[i] * sy[i] + dly[i] * dy[i] - target
                    cv[i] = lv[i] * sv[i] + dlv[i] * dsv[i] - target if fin[i] else 0.0
                continue
            # the step must descend the barrier function f - target sum log s (phase 2's
            # direction does: its matrix is positive definite and its right-hand side that
            # function's gradient)
            for i in range(T):
                wt[i] = target / su[i] - target / sl[i]
            for i in range(M):
                cy_[i] = target / sy[i]
                cv_[i] = target / sv[i] if fin[i] else 0.0
            _rows_transposed(rk, R0, R1, wt, cy_, cv_, tmp)
            for i in range(M):
                work[i] = grad[i] + tmp[i]
            slope = np.dot(work, dy)
            if slope < 0.0 or phase == 2:
                break
            for i in range(T):
                cu[i], cl[i] = lu[i] * su[i] - target, ll[i] * sl[i] - target
            for i in range(M):
                cy[i] = ly[i] * sy[i] - target
                cv[i] = lv[i] * sv[i] - target if fin[i] else 0.0
        if not slope < 0.0:
            return y, 3, it
        ap, ad = min(1.0, 0.99 * ap), min(1.0, 0.99 * ad)
        m0 = _merit(x, h, A0, A1, gm, eps2, rk, R0, R1, Rg, hi, lo, xv, target, tau)
        while True:
            for i in range(M):
                xt[i + 1] = y[i] + ap * dy[i]
            if _merit(xt, h, A0, A1, gm, eps2, rk, R0, R1, Rg, hi, lo, xv, target, tau) <= \
                    m0 + 1e-4 * ap * slope:
                break
            ap *= 0.5
            if ap < 1e-12:
                return y, 3, it
        for i in range(M):
            y[i] = y[i] + ap * dy[i]
            x[i + 1] = y[i]
        _torques(x, rk, R0, R1, Rg, tau)
        _slacks(y, tau, hi, lo, xv, fin, su, sl, sy, sv)
        for i in range(T):
            lu[i], ll[i] = lu[i] + ad * dlu[i], ll[i] + ad * dll[i]
        for i in range(M):
            ly[i] = ly[i] + ad * dly[i]
            lv[i] = lv[i] + ad * dlv[i] if fin[i] else 0.0
    return y, 2, max_iter


@njit(cache=True, error_model='numpy')
def _slacks(y, tau, hi, lo, xv, fin, su, sl, sy, sv):
    """The rows' slacks at y (tau its torques)."""
    for i in range(tau.shape[0]):
        su[i], sl[i] = hi[i] - tau[i], tau[i] - lo[i]
    for i in range(y.shape[0]):
        sy[i] = y[i]
        sv[i] = xv[i] - y[i] if fin[i] else 1.0


@njit(cache=True, error_model='numpy')
def _sum_products(a, b):
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * b[i]
    return total


@njit(cache=True, error_model='numpy')
def _sum_products3(a, b, c):
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * b[i] * c[i]
    return total


@njit(cache=True, error_model='numpy')
def _max_step(v, dv, sign):
    """The largest step a <= inf with v + a sign dv >= 0 (v > 0)."""
    a = np.inf
    for i in range(v.shape[0]):
        d = sign * dv[i]
        if d < 0.0:
            a = min(a, -v[i] / d)
    return a
