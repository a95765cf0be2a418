"""
Direct convex transcription of the time-energy problem (the independent check).

With x = sd^2 (and sdd = x'/2) the cost t_f + eps^2 * integral tau^T tau dt is
jointly convex in (sdd, x) and the torque limits are linear (Verscheure et
al., IEEE TAC 2009; AMC 2008). On the path-dynamics grid s_0..s_N with x_k at
the nodes and a constant sdd a_k = (x_k+1 - x_k) / (2 h_k) on each interval:

    minimise   sum_k h_k w_k + eps^2 sum_k h_k e_k
    subject to w_k v_k >= 1, v_k <= (c_k + c_k+1) / 2, c_k^2 <= x_k
                                                 (h_k w_k = dt_k exactly at the optimum)
               e_k v_k >= |tau_k|^2                       (h_k e_k = |tau_k|^2 dt_k)
               tau_lo <= m a_k + b x + g <= tau_hi  at both ends of interval k
               x_k <= sd_vel,k^2                                    (joint velocity limits)

with tau_k the torque at the interval's midpoint. x_0 = x_N = 0 are constants,
not constraints (as a constraint an interior-point solver leaves x_0 at its
tolerance, a start speed of ~3e-4 that makes the cost come out too low). The
second-order cone program is assembled here as sparse matrices and solved by
Clarabel (an interior-point conic solver). The cost
reported is that of the resulting motion evaluated accurately (exact time per
interval, Gauss quadrature of the torque), so it converges from above as the
grid is refined: second order where no torque limit is active (the grid
clusters at the ends, see JointPath.grid), first order on bound arcs (the
limits hold at both ends of each interval with one sdd, as in TOPP-RA).
"""

import time

import clarabel
import numpy as np
from scipy import sparse

from .sampling import CHECK_POINTS, EIGHTHS, LIMIT_TOLERANCE, GridMotion


# Clarabel settings tried in turn. A smaller static regularisation than the
# default (1e-8) was the most reliable on these problems, whose grid spacing
# spans three orders of magnitude (the grid clusters at the ends). Last, a wider
# equilibration (scalings within 1e-8..1e8 instead of 1e-4..1e4): on grids refined at a
# random walk's sharp turns with grid_points 4000-10000 (the built-in arm's 60-waypoint
# walk: 4,503 intervals of 3.5e-7..1.2e-3), where the others stop with InsufficientProgress
# (2 of 3 such failures of its 30- and 60-waypoint walks then end AlmostSolved).
_CLARABEL_LADDER = (
    {'static_regularization_constant': 1e-11},
    {},
    {'static_regularization_constant': 1e-7, 'tol_gap_rel': 1e-7, 'tol_feas': 1e-7},
    {'static_regularization_constant': 1e-11, 'equilibrate_max_iter': 50,
     'equilibrate_min_scaling': 1e-8, 'equilibrate_max_scaling': 1e8},
)


class DirectFailure(RuntimeError):
    """The conic solver did not return an optimal solution."""


def solve_direct(pd, eps, deadline=None, nodes=None, exact_limits=False, check_deadline=None):
    """
    Time-energy optimal motion on the grid of ``pd`` (eps >= 0; 0 is time-optimal).

    deadline: time.monotonic() value by which the solver must stop (its
    time_limit); nodes: indices of the grid points to use (increasing, first 0 and last
    the end; default all), e.g. a coarse sub-grid for a seed: its intervals' midpoints
    still come from pd's splines. Returns a :class:`GridMotion`. Raises DirectFailure if
    the problem is infeasible, the solver fails or runs out of time.

    exact_limits: the limits hold between the grid points too, not only at them. The
    velocity limits are constraints at every eighth of every interval from the start; the
    torques and speeds of the solution are then checked at CHECK_POINTS inside every
    interval, and where one is beyond a limit by more than LIMIT_TOLERANCE (relative)
    the limits are added there (the CHECK_ADDED worst points of that interval and its
    two neighbours) and the problem solved again, at most CHECK_ROUNDS times
    (motion.check_rounds: how many were needed; motion.limit_excess: the largest excess
    left). If a check round fails or runs out of time, the motion before it is returned;
    check_deadline (default deadline): the time.monotonic() value by which the check
    rounds must end (the caller's time for what follows the answer, its sampling). Where
    the last round still leaves a limit passed by more than LIMIT_TOLERANCE, the motion
    is slowed uniformly until it keeps them at the check points
    (GridMotion.slowed_to_limits; motion.slowed, the factor of its sd^2).
    """
    eps2 = float(eps) ** 2
    nodes = np.arange(len(pd.s)) if nodes is None else np.asarray(nodes, dtype=int)

    def solve(extra, until):
        P, q, A, b, cones, nx = _socp(pd, eps2, nodes, extra)

        def grid_motion(z):
            return GridMotion(pd.s[nodes], np.concatenate([[0.0], np.maximum(z[:nx], 0.0),
                                                           [0.0]]))
        z, status = _solve(P, q, A, b, cones, until,
                           lambda z: float(np.max(grid_motion(z).limit_excess(pd, AT_NODES))))
        motion = grid_motion(z)
        motion.solver_status = status
        return motion
    if not exact_limits:
        motion = solve(None, deadline)
        motion.check_rounds = 0
        return motion
    return within_limits(pd, solve, deadline, check_deadline)


def within_limits(pd, solve, deadline=None, check_deadline=None):
    """
    The motion that keeps the limits of pd between its grid points (solve_direct's
    exact_limits): solve(extra, deadline) -> GridMotion (with its solver_status) solves
    the problem with the limits also at the points extra (interval indices, theta; the
    speeds at every eighth) or raises DirectFailure; it is called with none, then with the
    points where its last motion is beyond a limit, CHECK_ROUNDS times at most (the
    first round by deadline, the others by check_deadline, default deadline). A failing
    round after the first returns the motion before it; the last one slowed to the limits
    where it still passes one (see solve_direct).
    """
    check_deadline = deadline if check_deadline is None else check_deadline
    extra = (np.zeros(0, dtype=int), np.zeros(0))
    motion = None
    for rounds in range(CHECK_ROUNDS + 1):
        try:
            new = solve(extra, deadline if rounds == 0 else check_deadline)
        except DirectFailure:
            if motion is None:
                raise
            break
        motion = new
        motion.check_rounds = rounds
        on, theta, motion.limit_excess = _beyond_limits(pd, motion)
        if on.size == 0:
            break
        extra = (np.concatenate([extra[0], on]), np.concatenate([extra[1], theta]))
    if motion.limit_excess > LIMIT_TOLERANCE:
        slowed = motion.slowed_to_limits(pd)
        slowed.solver_status, slowed.check_rounds = motion.solver_status, motion.check_rounds
        motion = slowed
    return motion


# exact_limits: the velocity limits hold at EIGHTHS of every interval from the start; the
# torques and speeds are checked at CHECK_POINTS, and where one is beyond a limit by more
# than LIMIT_TOLERANCE (relative) the CHECK_ADDED worst of that interval and its neighbours
# become constraints, CHECK_ROUNDS times at most
AT_NODES = np.array([0.0, 1.0])     # the ends of every interval
CHECK_ADDED = 3
CHECK_ROUNDS = 3


def _beyond_limits(pd, motion):
    """
    Where ``motion`` (a GridMotion on a sub-grid of pd's) is beyond a torque or velocity
    limit between its grid points: (interval indices, theta) of the points to add, and the
    largest relative excess at the check points.
    """
    over = motion.limit_excess(pd, CHECK_POINTS)
    N = len(over)
    worst = np.argsort(-over, axis=1)[:, :CHECK_ADDED]
    top = over[np.arange(N), worst[:, 0]]
    bad = np.flatnonzero(top > LIMIT_TOLERANCE)
    # the motion moves where it is held back: the neighbours' worst points too
    bad = np.unique(np.clip(np.concatenate([bad - 1, bad, bad + 1]), 0, N - 1))
    return (np.repeat(bad, CHECK_ADDED), CHECK_POINTS[worst[bad]].ravel(),
            float(max(np.max(top), 0.0)))


def _solve(P, q, A, b, cones, deadline, excess=None):
    """
    Clarabel with the settings of _CLARABEL_LADDER tried in turn: (z, status kept);
    DirectFailure if none is accepted. excess(z): how far (relative) the motion of z is
    beyond a limit at its grid points, where the status is AlmostSolved: beyond
    LIMIT_TOLERANCE it is in the status (the UR5 with torque limits just above gravity:
    0.87 % over at its end nodes; the later settings took the plan past its budget).
    """
    errors = []
    for options in _CLARABEL_LADDER:
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        for key, value in options.items():
            setattr(settings, key, value)
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                errors.append('planning_timeout reached')
                break
            settings.time_limit = min(left, 1e9)
        result = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
        status = str(result.status)
        if status in _ACCEPTED:
            z = np.asarray(result.x)
            over = 0.0 if excess is None or status == 'Solved' else excess(z)
            if over > LIMIT_TOLERANCE:
                return z, (f'{_ACCEPTED[status]}: the solver\'s answer passes a limit at its '
                           f'grid points by {over:.2g} (relative)')
            return z, _ACCEPTED[status]
        errors.append(f'status {status}')
    raise DirectFailure('the conic solver failed: ' + '; '.join(errors))


# Clarabel's statuses kept ('almost solved' is reported: the cost of the motion is
# evaluated independently of the solver's objective anyway)
_ACCEPTED = {'Solved': 'optimal', 'AlmostSolved': 'optimal_inaccurate'}


class _Rows:
    """Rows of A z + s = b, s in a cone, collected as sparse triplets."""

    def __init__(self):
        self.r, self.c, self.v, self.b, self.n = [], [], [], [], 0

    def add(self, count, terms, rhs):
        """count rows; terms: [(columns (count,), values (count,))]; rhs (count,)."""
        rows = self.n + np.arange(count)
        for cols, vals in terms:
            self.r.append(rows)
            self.c.append(np.broadcast_to(cols, (count,)))
            self.v.append(np.broadcast_to(np.asarray(vals, float), (count,)))
        self.b.append(np.broadcast_to(np.asarray(rhs, float), (count,)))
        self.n += count

    def matrix(self, nz):
        """The rows as a sparse (rows, nz) matrix."""
        return sparse.coo_matrix((np.concatenate(self.v), (np.concatenate(self.r),
                                                           np.concatenate(self.c))),
                                 shape=(self.n, nz)).tocsr()


def end_torque_rows(pd, nodes):
    """
    The torques at both ends of every interval k of the grid pd.s[nodes], as rows on
    x_k, x_k+1 (sd^2 at its ends; the interval's sdd is (x_k+1 - x_k) / (2 h_k)), each
    joint's scaled by its largest |limit|: tau / scale = R0 x_k + R1 x_k+1 + Rg, within
    lo..hi. R0, R1, Rg: (N, 2n), column j joint j at the interval's start, n + j at its
    end; hi, lo: (2n,).
    """
    h2 = 2.0 * np.diff(pd.s[nodes])[:, None]
    sc = 1.0 / np.maximum(np.abs(pd.tau_hi), np.abs(pd.tau_lo))
    m, b, g = sc * pd.m[nodes], sc * pd.b[nodes], sc * pd.g[nodes]
    R0 = np.concatenate([-m[:-1] / h2 + b[:-1], -m[1:] / h2], axis=1)
    R1 = np.concatenate([m[:-1] / h2, m[1:] / h2 + b[1:]], axis=1)
    Rg = np.concatenate([g[:-1], g[1:]], axis=1)
    return R0, R1, Rg, np.tile(sc * pd.tau_hi, 2), np.tile(sc * pd.tau_lo, 2)


def inside_rows(pd, nodes, extra, x_torque, eighths=True):
    """
    The limits inside the intervals of the grid pd.s[nodes] as rows on x_k, x_k+1 (sd^2 at
    interval k's ends): at theta = sigma / h, x = (1 - theta) x_k + theta x_k+1 with the
    interval's sdd, so the limits there are linear in the two too. The velocity limit
    curve min_j (v_j / q_j')^2 bends (and has kinks where the binding joint changes): the
    speed at every eighth of every interval; then at the points extra (interval indices,
    theta), the torques and the speed. A list of groups (on, R0, R1, Rg, hi, lo) (each
    (P,); on: the rows' intervals): torque rows scaled by the joint's largest |limit|, lo
    <= R0 x_k + R1 x_k+1 + Rg <= hi; speed rows x / x_vel <= 1 (lo = -inf), only where
    they can bind (x_vel below 4 x_torque, the torque-limited x (N + 1,) at the nodes: at
    its smaller end). Without eighths, those of the points extra alone.
    """
    s = pd.s[nodes]
    h = np.diff(s)
    N = len(h)
    x_torque = np.minimum(x_torque[:-1], x_torque[1:])
    groups = []

    def limits_at(on, theta, mbg):
        at = s[on] + theta * h[on]
        hk = h[on]
        for j in range(pd.n if mbg else 0):
            sc = 1.0 / max(abs(pd.tau_hi[j]), abs(pd.tau_lo[j]))
            m, bb, g = (sc * v[:, j] for v in pd.evaluate(at))
            groups.append((on, -m / (2 * hk) + (1.0 - theta) * bb, m / (2 * hk) + theta * bb,
                           g, np.full(on.size, sc * pd.tau_hi[j]),
                           np.full(on.size, sc * pd.tau_lo[j])))
        xv = pd.x_max_velocity(at)
        sel = np.flatnonzero(np.isfinite(xv) & (xv < 4.0 * x_torque[on]))
        if sel.size:
            groups.append((on[sel], ((1.0 - theta) / xv)[sel], (theta / xv)[sel],
                           np.zeros(sel.size), np.ones(sel.size), np.full(sel.size, -np.inf)))
    if eighths:
        limits_at(np.repeat(np.arange(N), EIGHTHS.size), np.tile(EIGHTHS, N), False)
    if extra[0].size:
        limits_at(np.asarray(extra[0], dtype=int), np.asarray(extra[1], float), True)
    return groups


def _socp(pd, eps2, nodes, extra=None):
    """
    The second-order cone program in Clarabel's form: minimise q.z subject to
    A z + s = b, s in the cones. z = (x_1..x_N-1, c_1..c_N-1, v, w[, e]), on the grid
    points pd.s[nodes]. extra: None (the limits at the grid points only), or (interval
    indices, theta in (0, 1)) of points inside intervals where the torque and velocity
    limits are to hold too (the velocity limits then also at every eighth of every
    interval).
    """
    s = pd.s[nodes]
    N = len(s) - 1
    h = np.diff(s)
    n = pd.n
    k_in = np.arange(N - 1)
    ix, ic = k_in, N - 1 + k_in                         # x_k, c_k (k = 1..N-1)
    k = np.arange(N)
    iv, iw, ie = 2 * (N - 1) + k, 2 * (N - 1) + N + k, 2 * (N - 1) + 2 * N + k
    nz = 2 * (N - 1) + (3 if eps2 > 0 else 2) * N
    # interval k (nodes k, k+1): x_k = z[k - 1] for 1 <= k <= N-1 (x_0 = x_N = 0);
    # sdd a_k = (x_k+1 - x_k) / (2 h_k)
    left, right = k - 1, k                      # columns of x_k and x_k+1 (if interior)
    has_l, has_r = k >= 1, k <= N - 2

    def node_terms(coef_l, coef_r, first=0):
        """Terms of coef_l * x_k + coef_r * x_k+1 over the intervals k (N rows); with
        first = N - 1 the same of c_k, c_k+1."""
        return [(np.where(has_l, first + left, 0), np.where(has_l, coef_l, 0.0)),
                (np.where(has_r, first + right, 0), np.where(has_r, coef_r, 0.0))]

    lin = _Rows()                               # A z <= b (the nonnegative cone)
    lin.add(nz, [(np.arange(nz), -1.0)], 0.0)   # every variable >= 0
    # v_k <= (c_k + c_k+1) / 2
    lin.add(N, [(iv, 1.0)] + node_terms(-0.5, -0.5, first=N - 1), 0.0)
    # velocity limits bound x = sd^2 (a bound on c would let x, and so the real speed,
    # exceed it); only bounds that can bind: far above the torque-limited speed they
    # would only add large numbers to the problem (that speed to 0.02 % is plenty for a
    # factor of 4: 16 bisection steps, within a bracket at most 10 times too wide)
    x_vel = pd.x_max_velocity()[nodes][1:-1]
    x_torque = pd.max_velocity_curve(iterations=16, velocity_limits=False, nodes=nodes) ** 2
    binding = np.flatnonzero(np.isfinite(x_vel) & (x_vel < 4.0 * x_torque[1:-1]))
    if binding.size:  # rows scaled to O(1)
        lin.add(binding.size, [(ix[binding], 1.0 / x_vel[binding])], 1.0)
    # torque limits at both ends of every interval, rows scaled to O(1)
    R0, R1, Rg, hi, lo = end_torque_rows(pd, nodes)
    for j in range(n):
        for col in (j, n + j):
            terms = node_terms(R0[:, col], R1[:, col])
            lin.add(N, terms, hi[col] - Rg[:, col])
            lin.add(N, [(c, -v) for c, v in terms], Rg[:, col] - lo[col])
    if extra is not None:
        for on, c0, c1, rg, up, low in inside_rows(pd, nodes, extra, x_torque):
            terms = [(np.where(has_l[on], left[on], 0), np.where(has_l[on], c0, 0.0)),
                     (np.where(has_r[on], right[on], 0), np.where(has_r[on], c1, 0.0))]
            lin.add(on.size, terms, up - rg)
            if np.all(np.isfinite(low)):
                lin.add(on.size, [(c, -v) for c, v in terms], rg - low)
    soc = _Rows()
    # c_k^2 <= x_k: (x_k + 1, 2 c_k, x_k - 1) in the cone
    for col_terms, rhs in (([(ix, -1.0)], 1.0), ([(ic, -2.0)], 0.0), ([(ix, -1.0)], -1.0)):
        soc.add(N - 1, col_terms, rhs)
    # w_k v_k >= 1: (w + v, 2, w - v)
    for col_terms, rhs in (([(iw, -1.0), (iv, -1.0)], 0.0), ([], 2.0),
                           ([(iw, -1.0), (iv, 1.0)], 0.0)):
        soc.add(N, col_terms, rhs)
    q = np.zeros(nz)
    q[iw] = h
    if eps2 > 0:
        # e_k v_k >= |tau_k / tau_scale|^2 with the midpoint torque: (e + v, 2 tau / ts, e - v)
        ts = _torque_scale(pd, eps2)
        m_mid, b_mid, g_mid = pd.evaluate(0.5 * (s[:-1] + s[1:]))
        soc.add(N, [(ie, -1.0), (iv, -1.0)], 0.0)
        for j in range(n):
            m, bb, g = (2.0 / ts) * m_mid[:, j], (2.0 / ts) * b_mid[:, j], (2.0 / ts) * g_mid[:, j]
            cl, cr = -m / (2 * h) + 0.5 * bb, m / (2 * h) + 0.5 * bb
            soc.add(N, [(c, -v) for c, v in node_terms(cl, cr)], g)
        soc.add(N, [(ie, -1.0), (iv, 1.0)], 0.0)
        q[ie] = eps2 * ts ** 2 * h                     # e in (tau / tau_scale)^2
        groups = [(N - 1, 3), (N, 3), (N, n + 2)]
    else:
        groups = [(N - 1, 3), (N, 3)]
    # the SOC rows were added block by block (one block per cone coordinate); reorder
    # them cone by cone
    order, start = [], 0
    for count, dim in groups:
        order.append(start + np.arange(dim)[None, :] * count + np.arange(count)[:, None])
        start += count * dim
    order = np.concatenate([o.ravel() for o in order])
    A_lin = lin.matrix(nz)
    A_soc = soc.matrix(nz)[order]
    b_soc = np.concatenate(soc.b)[order]
    A = sparse.vstack([A_lin, A_soc]).tocsc()
    A.eliminate_zeros()    # the placeholders of x_0 = x_N = 0
    b = np.concatenate([np.concatenate(lin.b), b_soc])
    cones = [clarabel.NonnegativeConeT(lin.n)]
    for count, dim in groups:
        cones += [clarabel.SecondOrderConeT(dim)] * count
    P = sparse.csc_matrix((nz, nz))
    return P, q, A, b, cones, N - 1


def _torque_scale(pd, eps2):
    """
    A torque [N m] of the size the optimum will use, to scale the energy cones.

    The peak torque of the unconstrained one-joint optimum of the path's mean
    inertia, 6 m L / t_f^2, or the mean gravity torque |g| along the path where that is
    larger (at large eps the motion is slow and holding the arm is most of its torque),
    kept between 1e-3 and 1 times the largest limit.
    """
    limit = float(np.max(np.maximum(np.abs(pd.tau_hi), np.abs(pd.tau_lo))))
    if eps2 <= 0:
        return limit
    mbar = float(np.mean(np.linalg.norm(pd.m, axis=1)))
    t_free = (36.0 * eps2 * mbar ** 2 * pd.length ** 2) ** 0.25
    gbar = float(np.mean(np.linalg.norm(pd.g, axis=1)))
    return float(np.clip(max(6.0 * mbar * pd.length / t_free ** 2, gbar), 1e-3 * limit,
                         limit))
