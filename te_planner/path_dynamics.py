"""
Dynamics of a robot along a fixed path (Shiller 1994, eq. 7).

Along q(s), with ' = d/ds, sd = ds/dt and sdd = d^2s/dt^2, the joint torques are

    tau(s) = m(s) sdd + b(s) sd^2 + g(s)

    m(s) = RNEA(q, 0, q') - g(s)      (M(q) q')
    b(s) = RNEA(q, q', q'') - g(s)    (M(q) q'' + C(q, q') q')
    g(s) = RNEA(q, 0, 0)

:func:`compute_path_dynamics` tabulates m, b, g on a grid with every waypoint on
it, and fits one cubic spline per waypoint segment (the path is a cubic
polynomial there, so m, b, g are smooth inside a segment; their s-derivatives
may jump at waypoints, which these splines keep). The splines give m, b, g and
their s-derivatives anywhere, for the shooting integrator and for evaluating
costs; their coefficients are plain arrays so compiled code can use them.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import solve_banded


@dataclass
class PathDynamics:
    """
    Path dynamics of one path and model, on a grid.

    s: (N+1,) grid [path units]; q, dq, ddq: (N+1, n) q, q', q'' on the grid;
    m, b, g: (N+1, n); tau_lo, tau_hi: (n,) torque bounds [N m]; v_max: (n,) joint
    velocity limits or None; coef: (N, 4, 5n) spline coefficients of
    [m, b, g, q', q''] in ascending powers of (s - s_k) on interval k (exact for
    q', q''); breaks: the interior waypoints'
    s, where the splines' derivatives may jump.
    """

    s: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    m: np.ndarray
    b: np.ndarray
    g: np.ndarray
    tau_lo: np.ndarray
    tau_hi: np.ndarray
    v_max: np.ndarray
    coef: np.ndarray
    breaks: np.ndarray

    @property
    def n(self):
        return self.m.shape[1]

    def velocity_state(self, boundary_joint=-1, detect=False):
        """The kernel's vst: [v_1..v_n (inf: none), boundary joint, detect crossings]."""
        v = np.full(self.n, np.inf) if self.v_max is None else np.asarray(self.v_max, float)
        return np.concatenate([v, [float(boundary_joint), 1.0 if detect else 0.0]])

    @property
    def length(self):
        return float(self.s[-1])

    def weighted(self, weights):
        """
        The path dynamics of torques scaled by sqrt(w): tau~ = W^(1/2) tau, W = diag(w).

        |tau~|^2 = tau^T W tau, so the time-energy problem with energy weights W is the
        unweighted one of these path dynamics; the torque limits scale with the torques,
        which leaves every bound on sdd, and so every feasible motion, as it is. weights:
        (n,) > 0.
        """
        w = np.asarray(weights, dtype=float)
        if w.shape != (self.n,) or not np.all(w > 0):
            raise ValueError(f'weights must be {self.n} positive numbers, not {weights}')
        r = np.sqrt(w)
        n = self.n
        scale = np.concatenate([r, r, r, np.ones(2 * n)])
        return PathDynamics(s=self.s, q=self.q, dq=self.dq, ddq=self.ddq, m=self.m * r,
                            b=self.b * r, g=self.g * r, tau_lo=self.tau_lo * r,
                            tau_hi=self.tau_hi * r, v_max=self.v_max, coef=self.coef * scale,
                            breaks=self.breaks)

    def reversed(self):
        """
        The path dynamics of the same path run backwards, sigma = L - s: m -> -m, q' -> -q'
        (b, g and q'' unchanged), the splines re-expanded about the reversed intervals.

        A motion from rest to rest along the reversed path is the original motion played
        backwards, with the same torques, so the reversed problem has the same optimum
        (torque limits must be symmetric, tau_lo = -tau_hi); its costates are (lam1, -lam2)
        and its control -u at the same point of the path.

        Computed once (a PathDynamics is not changed after it is built): every piece of a
        long path asks for it (the built-in arm's 999-waypoint walk: 5 ms each, 60
        pieces).
        """
        cached = self.__dict__.get('_reversed')
        if cached is not None:
            return cached
        if not np.array_equal(self.tau_lo, -self.tau_hi):
            raise ValueError('the reversed path dynamics need symmetric torque limits')
        L = self.length
        c = self.coef[::-1]
        h = np.diff(self.s)[::-1][:, None]
        coef = np.stack([c[:, 0] + h * (c[:, 1] + h * (c[:, 2] + h * c[:, 3])),
                         -(c[:, 1] + 2.0 * c[:, 2] * h + 3.0 * c[:, 3] * h ** 2),
                         c[:, 2] + 3.0 * c[:, 3] * h,
                         -c[:, 3]], axis=1)
        n = self.n
        sign = np.ones(5 * n)
        sign[:n] = -1.0
        sign[3 * n:4 * n] = -1.0
        s = L - self.s[::-1]
        s[0], s[-1] = 0.0, L
        rev = PathDynamics(s=s, q=self.q[::-1].copy(), dq=-self.dq[::-1],
                           ddq=self.ddq[::-1].copy(), m=-self.m[::-1], b=self.b[::-1].copy(),
                           g=self.g[::-1].copy(),
                           tau_lo=self.tau_lo, tau_hi=self.tau_hi, v_max=self.v_max,
                           coef=coef * sign, breaks=L - self.breaks[::-1])
        self.__dict__['_reversed'] = rev
        return rev

    def interval(self, s):
        """Index k of the grid interval [s_k, s_k+1] holding each s."""
        return np.clip(np.searchsorted(self.s, s, side='right') - 1, 0, len(self.s) - 2)

    def evaluate(self, s, derivative=False):
        """
        Spline values of m, b, g at s (array (K,)): three arrays (K, n).

        With derivative=True also their s-derivatives (six arrays).
        """
        n = self.n
        val, der = self._splines(s, slice(0, 3 * n), derivative)
        out = [val[:, :n], val[:, n:2 * n], val[:, 2 * n:3 * n]]
        if derivative:
            out += [der[:, :n], der[:, n:2 * n], der[:, 2 * n:3 * n]]
        return out

    def _splines(self, s, cols, derivative=False):
        """Values (K, cols) of the splines' columns cols at s (K,), and their s-derivatives
        (None unless derivative)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        width = cols.stop - cols.start
        val = np.empty((len(s), width))
        der = np.empty((len(s), width)) if derivative else val
        _spline_values(self.s, self.coef, s, cols.start, cols.stop, derivative, val, der)
        return val, der if derivative else None

    def x_max_velocity(self, s=None):
        """
        Bound on sd^2 from the joint velocity limits, on the grid (N+1,) or at the path
        parameters s (K,) (q' from its spline, exact); inf if none.
        """
        if s is None:
            dq = self.dq
        else:
            dq = self._splines(s, slice(3 * self.n, 4 * self.n))[0]
        if self.v_max is None:
            return np.full(len(dq), np.inf)
        with np.errstate(divide='ignore'):
            r = (self.v_max[None, :] / np.abs(dq)) ** 2
        return r.min(axis=1)

    def u_bounds(self, m, b, g, x):
        """Bounds (u_lo, u_hi) on sdd from the torque limits at sd^2 = x; arrays (K,)."""
        rest = b * x[:, None] + g
        with np.errstate(divide='ignore', invalid='ignore'):
            r_hi = (self.tau_hi - rest) / m
            r_lo = (self.tau_lo - rest) / m
        pos = m > 0
        upper = np.where(pos, r_hi, r_lo)
        lower = np.where(pos, r_lo, r_hi)
        zero = m == 0
        upper[zero] = np.inf
        lower[zero] = -np.inf
        return lower.max(axis=1), upper.min(axis=1)

    def max_velocity_curve(self, iterations=60, velocity_limits=True, nodes=None):
        """
        The maximum velocity curve sd_max(s) on the grid (N+1,), or at the grid points of
        the indices nodes.

        The largest sd at which some sdd keeps every torque within its limits (and,
        with velocity_limits, every joint speed), found by bisection on sd^2 (point by
        point: the same values on a subset of the grid as on the whole).
        """
        at = slice(None) if nodes is None else np.asarray(nodes, dtype=int)
        mbg = self.m[at], self.b[at], self.g[at]
        x_vel = (self.x_max_velocity()[at] if velocity_limits
                 else np.full(len(mbg[0]), np.inf))
        return self._bisect_mvc(mbg, x_vel, iterations)

    def max_velocity_at(self, s, iterations=60, velocity_limits=True):
        """max_velocity_curve at the path parameters s (K,), from the splines there."""
        mbg = self.evaluate(np.asarray(s, dtype=float))
        x_vel = (self.x_max_velocity(s) if velocity_limits
                 else np.full(len(mbg[0]), np.inf))
        return self._bisect_mvc(mbg, x_vel, iterations)

    def _bisect_mvc(self, mbg, x_vel, iterations):
        """The largest admissible sd (K,) at the points of m, b, g = mbg, below x_vel."""
        cap = np.minimum(x_vel, 1e12)
        hi = np.minimum(1.0, cap)
        for _ in range(13):  # grow the bracket tenfold until inadmissible or capped
            grow = self._admissible(hi, *mbg) & (hi < cap)
            if not grow.any():
                break
            hi[grow] = np.minimum(10 * hi[grow], cap[grow])
        lo = np.where(self._admissible(hi, *mbg), hi, 0.0)
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            good = self._admissible(mid, *mbg)
            lo = np.where(good, mid, lo)
            hi = np.where(good, hi, mid)
        return np.sqrt(lo)

    def _admissible(self, x, m=None, b=None, g=None):
        """Whether some sdd keeps every torque within its limits at sd^2 = x (N+1,) on the
        grid, or at the grid points whose m, b, g are given."""
        if m is None:
            m, b, g = self.m, self.b, self.g
        lo, hi = self.u_bounds(m, b, g, x)
        rest_ok = np.ones(len(x), dtype=bool)
        zero = m == 0
        if zero.any():
            tau = b * x[:, None] + g
            inside = (tau >= self.tau_lo) & (tau <= self.tau_hi)
            rest_ok = np.all(inside | ~zero, axis=1)
        return (lo <= hi) & rest_ok


def compute_path_dynamics(model, path, s_grid, velocity_limits=True):
    """
    Tabulate m, b, g of ``model`` along ``path`` on ``s_grid`` (every knot on it).

    model: a :class:`te_planner.model.RobotModel`; path: a
    :class:`te_planner.path.JointPath`; s_grid: (N+1,) increasing from 0 to
    path.length.
    """
    s = np.asarray(s_grid, dtype=float)
    q, dq, ddq = path(s), path(s, 1), path(s, 2)
    K = len(s)
    zero = np.zeros_like(q)
    # one batched inverse-dynamics call for g, m + g and b + g
    out = model.rnea_many(np.vstack([q, q, q]), np.vstack([zero, zero, dq]),
                          np.vstack([zero, dq, ddq]))
    g = out[:K]
    m = out[K:2 * K] - g
    b = out[2 * K:] - g
    coef = _segment_splines(s, path.knots, np.hstack([m, b, g, dq, ddq]))
    return PathDynamics(s=s, q=q, dq=dq, ddq=ddq, m=m, b=b, g=g,
                        tau_lo=-model.torque_limits.copy(), tau_hi=model.torque_limits.copy(),
                        v_max=model.velocity_limits.copy() if velocity_limits else None,
                        coef=coef, breaks=path.knots[1:-1].copy())


def _segment_splines(s, knots, values):
    """
    Coefficients (N, 4, cols), ascending powers of (s - s_k), of one not-a-knot cubic spline
    per knot segment (the derivatives may jump at knots), for every column of values
    (N+1, cols) at once.

    The slopes of all segments' splines solve one block-tridiagonal system (scipy's
    not-a-knot rows for each segment, no coupling between segments), so the cost is one
    banded solve for the whole path whatever its number of waypoints. Every segment needs
    at least three grid intervals.
    """
    idx = np.searchsorted(s, knots)
    if not np.allclose(s[idx], knots, rtol=0, atol=1e-12 * max(1.0, knots[-1])):
        raise ValueError('every knot of the path must be a grid point')
    per = np.diff(idx)
    if np.any(per < 3):
        raise ValueError('every waypoint segment needs at least three grid intervals')
    N = len(s) - 1
    dx = np.diff(s)
    slope = np.diff(values, axis=0) / dx[:, None]
    seg = np.repeat(np.arange(len(per)), per)              # segment of each interval
    # unknown u: the slope at grid point u - k of segment k (a knot has one per segment)
    pts = np.concatenate([np.arange(a, b + 1) for a, b in zip(idx[:-1], idx[1:])])
    U = len(pts)
    first = np.zeros(U, dtype=bool)
    first[np.concatenate([[0], np.cumsum(per + 1)[:-1]])] = True
    last = np.roll(first, -1)
    inner = ~(first | last)
    ab = np.zeros((3, U))
    B = np.empty((U, values.shape[1]))
    # interior rows: dx[i] d[i-1] + 2 (dx[i-1] + dx[i]) d[i] + dx[i-1] d[i+1]
    u = np.flatnonzero(inner)
    i = pts[u]
    ab[1, u] = 2.0 * (dx[i - 1] + dx[i])
    ab[0, u + 1] = dx[i - 1]
    ab[2, u - 1] = dx[i]
    B[u] = 3.0 * (dx[i][:, None] * slope[i - 1] + dx[i - 1][:, None] * slope[i])
    # not-a-knot at the segment's start (point i, intervals i and i+1) and end
    u = np.flatnonzero(first)
    i = pts[u]
    d = dx[i] + dx[i + 1]
    ab[1, u] = dx[i + 1]
    ab[0, u + 1] = d
    B[u] = (((dx[i] + 2 * d) * dx[i + 1])[:, None] * slope[i]
            + (dx[i] ** 2)[:, None] * slope[i + 1]) / d[:, None]
    u = np.flatnonzero(last)
    i = pts[u]                                   # intervals i-2 and i-1
    d = dx[i - 2] + dx[i - 1]
    ab[1, u] = dx[i - 2]
    ab[2, u - 1] = d
    B[u] = ((dx[i - 1] ** 2)[:, None] * slope[i - 2]
            + ((2 * d + dx[i - 1]) * dx[i - 2])[:, None] * slope[i - 1]) / d[:, None]
    d_all = solve_banded((1, 1), ab, B, overwrite_ab=True, overwrite_b=True,
                         check_finite=False)
    left = np.arange(N) + seg
    dl, dr = d_all[left], d_all[left + 1]
    h = dx[:, None]
    coef = np.empty((N, 4, values.shape[1]))
    coef[:, 0] = values[:-1]
    coef[:, 1] = dl
    coef[:, 2] = (3.0 * slope - 2.0 * dl - dr) / h
    coef[:, 3] = (dl + dr - 2.0 * slope) / h ** 2
    return coef


@njit(cache=True, error_model='numpy')
def _spline_values(grid, coef, s, c0, c1, derivative, val, der):
    """PathDynamics._splines compiled: the columns c0..c1-1 of the grid interval's cubic
    at each s (the interval as PathDynamics.interval finds it), and their s-derivatives
    into der if derivative (the same operations in the same order as the array form)."""
    last = grid.shape[0] - 2
    for i in range(s.shape[0]):
        k = min(max(np.searchsorted(grid, s[i], side='right') - 1, 0), last)
        d = s[i] - grid[k]
        for c in range(c0, c1):
            a1, a2, a3 = coef[k, 1, c], coef[k, 2, c], coef[k, 3, c]
            val[i, c - c0] = coef[k, 0, c] + d * (a1 + d * (a2 + d * a3))
            if derivative:
                der[i, c - c0] = a1 + d * (2.0 * a2 + 3.0 * d * a3)
