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
second-order cone program is solved by Clarabel through cvxpy. The cost
reported is that of the resulting motion evaluated accurately (exact time per
interval, Gauss quadrature of the torque), so it converges from above as the
grid is refined: second order where no torque limit is active (the grid
clusters at the ends, see JointPath.grid), first order on bound arcs (the
limits hold at both ends of each interval with one sdd, as in TOPP-RA).
"""

import time
import warnings

import cvxpy as cp
import numpy as np

from .sampling import GridMotion


# Clarabel settings tried in turn. A smaller static regularisation than the
# default (1e-8) was the most reliable on these problems, whose grid spacing
# spans three orders of magnitude (the grid clusters at the ends).
_CLARABEL_LADDER = (
    {'static_regularization_constant': 1e-11},
    {},
    {'static_regularization_constant': 1e-7, 'tol_gap_rel': 1e-7, 'tol_feas': 1e-7},
)


class DirectFailure(RuntimeError):
    """The conic solver did not return an optimal solution."""


def solve_direct(pd, eps, deadline=None):
    """
    Time-energy optimal motion on the grid of ``pd`` (eps >= 0; 0 is time-optimal).

    deadline: time.monotonic() value by which the solver must stop (its
    time_limit). Returns a :class:`GridMotion`. Raises DirectFailure if the
    problem is infeasible, the solver fails or runs out of time.
    """
    eps2 = float(eps) ** 2
    s = pd.s
    N = len(s) - 1
    h = np.diff(s)
    n = pd.n
    x_in = cp.Variable(N - 1, nonneg=True)
    zero = cp.Constant(np.zeros(1))
    X = cp.hstack([zero, x_in, zero])
    a = cp.multiply(X[1:] - X[:-1], 1.0 / (2.0 * h))
    # Per interval, in units scaled by h_k so that every variable is O(1):
    # c_k <= sqrt(x_k); v_k <= (c_k + c_k+1) / 2 (mean speed); w_k v_k >= 1, so
    # dt_k = h_k w_k at the optimum; e_k v_k >= |tau_k|^2, energy h_k e_k.
    # All second-order cones (no power cones: Clarabel is more robust on these).
    c_in = cp.Variable(N - 1, nonneg=True)
    c_all = cp.hstack([zero, c_in, zero])
    v = cp.Variable(N, nonneg=True)
    w = cp.Variable(N, nonneg=True)
    cons = [
        cp.SOC(x_in + 1.0, cp.vstack([2.0 * c_in, x_in - 1.0]), axis=0),
        v <= 0.5 * (c_all[:-1] + c_all[1:]),
        cp.SOC(w + v, cp.vstack([2.0 * np.ones(N), w - v]), axis=0),
    ]
    # Velocity limits bound x = sd^2 (a bound on c would let x, and so the real speed,
    # exceed it). Only bounds that can bind are added: far above the torque-limited
    # speed they would only add large numbers to the problem.
    x_vel = pd.x_max_velocity()[1:-1]
    x_torque = pd.max_velocity_curve(velocity_limits=False)[1:-1] ** 2
    binding = np.flatnonzero(np.isfinite(x_vel) & (x_vel < 4.0 * x_torque))
    if binding.size:  # rows scaled to O(1)
        cons.append(cp.multiply(x_in[binding], 1.0 / x_vel[binding]) <= 1.0)
    s_mid = 0.5 * (s[:-1] + s[1:])
    m_mid, b_mid, g_mid = pd.evaluate(s_mid)
    x_mid = 0.5 * (X[:-1] + X[1:])
    rows = []
    tau_scale = _torque_scale(pd, eps2)
    for j in range(n):
        sc = 1.0 / max(abs(pd.tau_hi[j]), abs(pd.tau_lo[j]))  # rows scaled to O(1)
        for sl in (slice(0, N), slice(1, N + 1)):
            tau = cp.multiply(sc * pd.m[sl, j], a) + cp.multiply(sc * pd.b[sl, j], X[sl]) \
                + sc * pd.g[sl, j]
            cons += [tau <= sc * pd.tau_hi[j], tau >= sc * pd.tau_lo[j]]
        rows.append((2.0 / tau_scale) * (cp.multiply(m_mid[:, j], a)
                                         + cp.multiply(b_mid[:, j], x_mid) + g_mid[:, j]))
    objective = h @ w
    if eps2 > 0:
        e = cp.Variable(N, nonneg=True)
        cons.append(cp.SOC(e + v, cp.vstack(rows + [e - v]), axis=0))
        objective = objective + eps2 * tau_scale ** 2 * (h @ e)  # e in (tau / tau_scale)^2
    problem = cp.Problem(cp.Minimize(objective), cons)
    errors, solved = [], False
    for options in _CLARABEL_LADDER:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                errors.append('planning_timeout reached')
                break
            options = dict(options, time_limit=left)
        try:
            with warnings.catch_warnings():
                # 'optimal_inaccurate' is kept (and reported); the cost of the motion is
                # evaluated independently of the solver's objective anyway
                warnings.simplefilter('ignore', UserWarning)
                problem.solve(solver=cp.CLARABEL, **options)
        except cp.error.SolverError as exc:
            errors.append(str(exc))
            continue
        if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and x_in.value is not None:
            solved = True
            break
        errors.append(f'status {problem.status!r}')
    if not solved:
        raise DirectFailure('the conic solver failed: ' + '; '.join(errors))
    x = np.concatenate([[0.0], np.maximum(x_in.value, 0.0), [0.0]])
    motion = GridMotion(s, x)
    motion.solver_status = problem.status
    return motion


def _torque_scale(pd, eps2):
    """
    A torque [N m] of the size the optimum will use, to scale the energy cones.

    The peak torque of the unconstrained one-joint optimum of the path's mean
    inertia, 6 m L / t_f^2, kept between 1e-3 and 1 times the largest limit.
    """
    limit = float(np.max(np.maximum(np.abs(pd.tau_hi), np.abs(pd.tau_lo))))
    if eps2 <= 0:
        return limit
    mbar = float(np.mean(np.linalg.norm(pd.m, axis=1)))
    t_free = (36.0 * eps2 * mbar ** 2 * pd.length ** 2) ** 0.25
    return float(np.clip(6.0 * mbar * pd.length / t_free ** 2, 1e-3 * limit, limit))
