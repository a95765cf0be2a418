"""
Time-optimal baseline (eps = 0) by TOPP-RA.

TOPP-RA (Pham and Pham, 2018; the ``toppra`` package) is given the path
dynamics already tabulated by :mod:`te_planner.path_dynamics` (the same
m, b, g that every method here uses) as a toppra ``LinearConstraint``, so the
inverse dynamics is evaluated once per grid point, not once per toppra call.
Velocity limits become a bound on sd^2. Interpolation discretisation is used
(constraints at both ends of each interval), which is the more accurate of
toppra's two schemes; for an answer (exact_limits) the limits are held inside the
intervals too.
"""

import logging

import numpy as np
import toppra
from toppra.constraint import DiscretizationType, LinearConstraint
from toppra.interpolator import AbstractGeometricPath

from .sampling import CHECK_POINTS, EIGHTHS, LIMIT_TOLERANCE, GridMotion

logging.getLogger('toppra').setLevel(logging.ERROR)


class _PathAdapter(AbstractGeometricPath):
    """A JointPath seen as a toppra geometric path."""

    def __init__(self, path):
        self._path = path

    def __call__(self, s, order=0):
        return self._path(s, order)

    @property
    def dof(self):
        return self._path.n

    @property
    def path_interval(self):
        return np.array([0.0, self._path.length])

    @property
    def waypoints(self):
        return self._path.knots, self._path.waypoints


class _PathDynamicsConstraint(LinearConstraint):
    """
    Torque limits (and velocity limits as an sd^2 bound) from tabulated path dynamics, in
    the interpolation scheme (one sdd u per interval, x = sd^2 linear in s on it) and
    inside the intervals too.

    At theta = sigma / h of interval i, x = x_i + 2 theta h u, so the torque m u + b x + g
    there is a_i u + b_i x + c_i with a_i = m + 2 theta h b, b_i = b, c_i = g (m, b, g at
    that point), linear in stage i's (u, x) like the limits at its ends: toppra's
    interpolation scheme is the pair theta = 0, 1. Torques are held at theta = 0, 1/2, 1
    and at the thetas of ``extra`` ((N,) arrays, one theta per interval each), the speed
    at the nodes (x bound), every eighth of every interval and the thetas of ``extra``
    (rows x(theta) / xv <= 1).
    """

    def __init__(self, pd, extra=None, scale=1.0):
        super().__init__()
        self._pd = pd
        self._extra = extra             # None: the limits at the grid points only
        self._scale = scale             # toppra's (u, x) are scale times (sdd, sd^2)
        self.identical = True
        self.set_discretization_type(DiscretizationType.Interpolation)

    def get_dof(self):
        return self._pd.n

    def compute_constraint_params(self, path, gridpoints):
        pd = self._pd
        if len(gridpoints) != len(pd.s) or not np.allclose(gridpoints, pd.s):
            raise ValueError('toppra grid must be the path-dynamics grid')
        n, N = pd.n, len(pd.s) - 1
        h = np.diff(pd.s)

        def inside(theta, m, b, g):
            """(a, b, c) (N + 1, n) of the torque at theta (N,) of every interval, with m,
            b, g there (N, n); the last stage has no interval (zero: 0 <= the limits)."""
            blk = [np.zeros((N + 1, n)) for _ in range(3)]
            blk[0][:-1] = m + (2 * theta * h)[:, None] * b
            blk[1][:-1], blk[2][:-1] = b, g
            return blk
        # (a, b, c) of each torque point: the node, the next node (theta = 1), the interior
        blocks = [(pd.m, pd.b, pd.g), inside(np.ones(N), pd.m[1:], pd.b[1:], pd.g[1:])]
        for theta in [] if self._extra is None else [np.full(N, 0.5)] + self._extra:
            blocks.append(inside(theta, *pd.evaluate(pd.s[:-1] + theta * h)))
        a = np.hstack([blk[0] for blk in blocks])
        b = np.hstack([blk[1] for blk in blocks])
        c = np.hstack([blk[2] for blk in blocks])
        P = len(blocks)
        F = np.kron(np.eye(P), np.vstack([np.eye(n), -np.eye(n)]))
        g = np.tile(np.concatenate([pd.tau_hi, -pd.tau_lo]), P)
        if pd.v_max is not None and self._extra is not None:
            # x(theta) / xv(s_theta) <= 1 at the eighths and at the thetas of extra
            theta = np.column_stack([np.tile(EIGHTHS, (N, 1))] + list(self._extra))
            s = (pd.s[:-1, None] + theta * h[:, None]).ravel()
            P = theta.shape[1]
            inv = np.zeros((N + 1, P))
            with np.errstate(divide='ignore'):
                inv[:-1] = np.minimum(1.0 / pd.x_max_velocity(s), 1e12).reshape(N, P)
            a = np.hstack([a, inv * np.vstack([2 * h[:, None] * theta, np.zeros((1, P))])])
            b = np.hstack([b, inv])
            c = np.hstack([c, np.zeros_like(inv)])
            F = np.block([[F, np.zeros((F.shape[0], P))],
                          [np.zeros((P, F.shape[1])), np.eye(P)]])
            g = np.concatenate([g, np.ones(P)])
        xb = pd.x_max_velocity()
        xbound = np.column_stack([np.zeros_like(xb), np.minimum(xb, 1e12)])
        k = self._scale
        # toppra's order: ..., ubound, xbound
        return a / k, b / k, c, F, g, None, xbound * k


def _speed_scale(pd):
    """
    1 / the median over the grid of the largest sd^2 at which the arm can cruise (sdd = 0)
    within its torque and velocity limits: toppra's LP tolerances are absolute, and
    where sd^2 is far from 1 they can make a feasible path look not controllable (the
    finger_edu of example-robot-data, inertia along the path down to 1e-7 and sd^2 about
    300: every controllable set collapsed to sd = 0 on the default grid); its (sdd, sd^2)
    are then scaled by this (the same LP, a time unit of sqrt of it).
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        room = np.where(pd.b > 0, (pd.tau_hi - pd.g) / pd.b,
                        np.where(pd.b < 0, (pd.tau_lo - pd.g) / pd.b, np.inf))
        x = np.minimum(np.min(room, axis=1), pd.x_max_velocity())
    x = x[np.isfinite(x) & (x > 0)]
    return 1.0 / float(np.median(x)) if x.size else 1.0


# the motion's torques and speeds are checked at CHECK_POINTS of every interval; where one
# is beyond a limit by more than LIMIT_TOLERANCE (relative) TOPP-RA runs with the interior
# points, then with the worst point of every interval added, CHECK_ROUNDS times at most
CHECK_ROUNDS = 2


def solve_time_optimal(path, pd, exact_limits=False, at_nodes=None):
    """
    Time-optimal rest-to-rest motion along ``path`` under the limits in ``pd``.

    exact_limits: kept between the grid points too. The motion with the limits at the grid
    points (at_nodes, if it was computed already) is checked at CHECK_POINTS of every
    interval; where it is beyond a limit by more than LIMIT_TOLERANCE, TOPP-RA runs again
    with the interior points of _PathDynamicsConstraint and the worst point of every
    interval, and again with the worst points of the last run added while an excess is left
    (CHECK_ROUNDS times at most; motion.check_rounds: the runs after the first,
    motion.limit_excess: the largest excess left). Where the last run leaves one beyond
    LIMIT_TOLERANCE, the motion is slowed uniformly until it keeps the limits at the check
    points (GridMotion.slowed_to_limits; motion.slowed, the factor of its sd^2, 1 where
    not slowed). Else the limits at the grid points only (the baseline of every plan: its
    time and its motion as a guess). Returns a :class:`GridMotion` on pd.s, or None if TOPP-RA
    finds the path not controllable (no admissible motion).
    """
    extra, scales = None, [1.0, None]       # None: _speed_scale(pd), where 1 fails
    for rounds in range(CHECK_ROUNDS + 2 if exact_limits else 1):
        if rounds == 0 and at_nodes is not None:
            motion = at_nodes
        else:
            for k in scales:
                k = _speed_scale(pd) if k is None else k
                algo = toppra.algorithm.TOPPRA([_PathDynamicsConstraint(pd, extra, k)],
                                               _PathAdapter(path), gridpoints=pd.s,
                                               solver_wrapper='seidel')
                _, sd, _ = algo.compute_parameterization(0.0, 0.0)
                if sd is not None and np.all(np.isfinite(sd)):
                    scales = [k]            # the later rounds in the scale that worked
                    break
            else:
                return None
            x = sd ** 2 / k
            x[0] = x[-1] = 0.0
            motion = GridMotion(pd.s, x)
        if not exact_limits:
            return motion
        over = motion.limit_excess(pd, CHECK_POINTS)
        excess = float(max(np.max(over), 0.0))
        if excess <= LIMIT_TOLERANCE or rounds == CHECK_ROUNDS + 1:
            break
        extra = (extra or []) + [CHECK_POINTS[np.argmax(over, axis=1)]]
    if motion is at_nodes:          # kept as it is: the baseline's own object stays clean
        motion = GridMotion(motion.s, motion.x)
    motion.limit_excess = excess
    if excess > LIMIT_TOLERANCE:
        motion = motion.slowed_to_limits(pd)
    motion.check_rounds = rounds
    return motion
