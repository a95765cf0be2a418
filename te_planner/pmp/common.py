"""
What every shooting strategy shares: the solution and failure types, the motion of a
converged shot, one compiled shot, the costate at rest and the checks of an answer.

Symbols: s [path units], sd = ds/dt, u = sdd; lam1, lam2 the costates of s and sd;
H = 1 + eps^2 |tau|^2 + lam1 sd + lam2 u (+ bound terms), zero along the optimum.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ..sampling import EIGHTHS
from . import kernel as K

ARC_NAMES = {K.INTERIOR: 'interior', K.UPPER: 'upper', K.LOWER: 'lower',
             K.VELOCITY: 'velocity', K.BRIDGE: 'singular slope'}


class PmpFailure(RuntimeError):
    """Shooting did not produce a trajectory that meets the optimality conditions."""


class PlanningTimeout(RuntimeError):
    """The time budget ran out."""


@dataclass
class ShotMotion:
    """
    Nodes of a PMP shot.

    t: (K,) times [s]; y: (K, 5) states (s, sd, lam1, lam2, E); dy: (K, 5) their
    time derivatives; u, arc, H: (K,). pd and eps2 are the path dynamics and eps^2
    the shot used (for the control law between nodes); bjoint: (K,) the velocity
    boundary joint ridden at each node (-1: none; kernel.ON_BRIDGE: on a singular slope),
    or None.
    """

    t: np.ndarray
    y: np.ndarray
    dy: np.ndarray
    u: np.ndarray
    arc: np.ndarray
    H: np.ndarray
    pd: object
    eps2: float
    bjoint: np.ndarray = None

    @property
    def duration(self):
        return float(self.t[-1])

    def state(self, t):
        """
        (s, sd, sdd) at times t (K,), each integrated from the node before it with the
        control law of that node's arc (kernel.dense): the motion itself, not an
        interpolation of it, so every sample has the control of the arc it is on.
        """
        t = np.asarray(t, dtype=float)
        order = np.argsort(t, kind='stable')
        s, sd, u = np.empty(len(t)), np.empty(len(t)), np.empty(len(t))
        pd = self.pd
        bj = np.full(len(self.t), -1, dtype=np.int64) if self.bjoint is None else \
            self.bjoint.astype(np.int64)
        K.dense(pd.s, pd.coef, pd.tau_lo, pd.tau_hi, pd.velocity_state(), self.eps2,
                self.t, self.y, bj, np.clip(t[order], 0.0, self.duration), s, sd, u)
        out = [np.empty(len(t)) for _ in range(3)]
        for o, v in zip(out, (s, sd, u)):
            o[order] = v
        return tuple(out)

    def energy(self, pd=None):
        return float(self.y[-1, 4])


@dataclass
class PmpSolution:
    """A converged shot: the motion, lam1(0), lam2(0) and diagnostics."""

    motion: ShotMotion
    lam1: float
    lam2: float
    residual: float        # end (or junction) residual, relative
    max_abs_H: float
    shots: int
    continuation: list = field(default_factory=list)
    method: str = 'single shooting'
    failed: list = field(default_factory=list)     # reasons of the rungs tried before
    restart: object = None     # multiple.Warm or pieces.Restart: the state, for a nearby eps

    @property
    def duration(self):
        return self.motion.duration

    @property
    def energy(self):
        return self.motion.energy()

    def arcs(self):
        """
        [(name, s_start, s_end, joint)] of the interior, torque-bound and velocity-boundary
        arcs along the solution; joint: the index of the joint whose velocity limit a
        velocity arc rides (-1 for the others).
        """
        arc = self.motion.arc
        bj = self.motion.bjoint if self.motion.bjoint is not None else np.full(len(arc), -1)
        bj = np.where(bj >= 0, bj, -1)          # forced or not, an arc is one arc
        s = self.motion.y[:, 0]
        # the runs of nodes with one arc and one boundary joint: each from its first node to
        # the next run's first (the last to the last node)
        starts = np.flatnonzero(np.concatenate(
            [[True], (arc[1:] != arc[:-1]) | (bj[1:] != bj[:-1])]))
        ends = np.append(starts[1:], len(arc) - 1)
        return [(ARC_NAMES.get(int(arc[a]), 'inadmissible'), float(s[a]), float(s[b]),
                 int(bj[a])) for a, b in zip(starts, ends)]


def initial_costate(pd, eps2):
    """
    lam2(0) from H = 0 at rest, and the control u(0) it gives.

    Interior start: u0 = sqrt((1 + eps2 g.g) / (eps2 m.m)); if that violates the
    upper bound, the start is on the bound and H = 0 gives lam2(0).
    """
    m0, g0 = pd.m[0], pd.g[0]
    mm, gg, mg = m0 @ m0, g0 @ g0, m0 @ g0
    u0 = np.sqrt((1.0 + eps2 * gg) / (eps2 * mm))
    lo, hi = pd.u_bounds(m0[None, :], pd.b[:1], g0[None, :], np.zeros(1))
    lo, hi = float(lo[0]), float(hi[0])
    if u0 <= hi:
        lam2 = -2.0 * eps2 * (u0 * mm + mg)
    else:
        u0 = hi
        tau0 = m0 * u0 + g0
        lam2 = -(1.0 + eps2 * tau0 @ tau0) / u0
    return lam2, u0, (lo, hi)


_NO_RECORD = (np.empty(1), np.empty((1, 5)), np.empty((1, 5)), np.empty(1),
              np.empty(1, dtype=np.int64), np.empty(1))


def integrate(pd, eps2, s_target, start, dt, max_steps, deadline, record, vst=None):
    """
    One compiled shot from start = (s, sd, lam1, lam2) towards s_target.

    Returns the kernel's result tuple and, with record, the node arrays (t, y, dy, u,
    arc, H) sized for max_steps. Raises PlanningTimeout past the deadline.
    """
    if deadline is not None and time.monotonic() > deadline:
        raise PlanningTimeout('planning_timeout reached during PMP shooting')
    if record:
        size = max_steps + 2
        rec = (np.empty(size), np.empty((size, 5)), np.empty((size, 5)), np.empty(size),
               np.empty(size, dtype=np.int64), np.empty(size))
    else:
        rec = _NO_RECORD
    if vst is None:
        vst = pd.velocity_state()
    out = K.shoot(pd.s, pd.coef, pd.tau_lo, pd.tau_hi, vst, eps2, s_target, pd.breaks, *start,
                  dt, max_steps, record, *rec)
    return out, rec


def recorded(out, rec):
    """The node arrays (t, y, dy, u, arc, H) a recorded shot filled."""
    return tuple(r[:out[1]].copy() for r in rec)


def end_residual(s_end, sd_end, t_end, s_f):
    """How far a shot ends from rest at s_f: distance and speed x time, relative to s_f."""
    return max(abs(s_end - s_f) / s_f, sd_end * t_end / s_f)


def end_miss(out, s_f, what):
    """
    The miss function of a shot (the kernel's result tuple) aiming at rest at s_f.

    (s_stop - s_f) / s_f if it stops early; sd_f^2 / (2 |sdd_f| s_f) if it passes s_f
    decelerating; +1 (too fast) above the maximum velocity curve or across a velocity
    limit; below -1 if it is still moving after all steps. ``what`` names the shot in
    the PmpFailure raised for a non-finite state or a start that does not move.
    """
    status, _, t_end, s_end, sd_end, u_end, E = out[:7]
    if not all(np.isfinite((t_end, s_end, sd_end, u_end, E))):
        raise PmpFailure(f'{what} produced a non-finite state '
                         f'(status {status}, s = {s_end:.4g}, sd = {sd_end:.4g})')
    if status == K.STOPPED:
        return (s_end - s_f) / s_f
    if status == K.PASSED_END:
        return sd_end ** 2 / (2.0 * -u_end * s_f) if u_end < 0 else 1.0 + sd_end
    if status in (K.ABOVE_MVC, K.VEL_CROSSED):
        return 1.0
    if status == K.OUT_OF_STEPS:
        return (s_end - s_f) / s_f - 1.0
    raise PmpFailure(f'{what}: the optimal control at rest does not move the arm forward '
                     f'(status {status})')


def bracket(f, guess, scale, max_expand=60):
    """Find a < b with f(a) < 0 < f(b), starting at guess with step scale."""
    fa = f(guess)
    if fa == 0.0:
        return guess, guess
    step = abs(scale)
    a = guess
    for _ in range(max_expand):
        b = a + step if fa < 0 else a - step
        fb = f(b)
        if (fb > 0) != (fa > 0) or fb == 0.0:
            return (a, b) if a < b else (b, a)
        a, fa = b, fb
        step *= 2.0
    raise PmpFailure(f'no sign change of the miss function found from {guess:.6g}')


def shot_motion(pd, eps2, t, y, dy, u, arc, H, bjoint=None):
    """
    The ShotMotion of a converged shot's nodes, its last node made the rest point.

    A shot that passes s_f with the (tolerated) speed sd_f > 0 and u < 0 is continued to
    its stop, sd_f / |u| later (s moves by sd_f^2 / (2 |u|), far below the tolerance), so
    the motion ends at rest without a jump in speed.
    """
    y = y.copy()
    t = t.copy()
    if y[-1, 1] > 0 and u[-1] < 0:
        dt = y[-1, 1] / -u[-1]
        t[-1] += dt
        y[-1, 0] += 0.5 * y[-1, 1] * dt
        y[-1, 2:] += dy[-1, 2:] * dt
    y[-1, 1] = 0.0
    if bjoint is not None and np.all(bjoint == -1):
        bjoint = None
    motion = ShotMotion(t=t, y=y, dy=dy, u=u, arc=arc, H=H, pd=pd, eps2=eps2, bjoint=bjoint)
    _rest_where_it_stops(motion)
    return motion


def _rest_where_it_stops(motion, iterations=60):
    """
    The last node (the rest point) at the time where the motion between nodes, integrated
    from the node before it (ShotMotion.state), comes to rest: the rest point's time from
    the shot's own steps can be a few ns later, and the motion would then sit at rest with
    the decelerating control until it (the derivative of the velocity there, not the
    published acceleration, is then 0): bisection on sd > 0 in the last interval. Or a few
    ns earlier, and the motion would jump to rest: Newton steps on sd = 0 past it.
    """
    t = motion.t
    if len(t) < 2 or not t[-1] > t[-2]:
        return
    lo, hi = t[-2], t[-1]
    _, sd, u = motion.state(np.array([np.nextafter(hi, lo)]))
    if sd[0] > 0.0:
        # still moving there (the shot's last step is one RK4 step, the motion between
        # nodes takes four, so they differ by a few 1e-9 in sd): the rest point later, where
        # the motion comes to rest, so that it ends without a jump in speed
        for _ in range(4):
            if not (sd[0] > 0.0 and u[0] < 0.0):
                return
            t[-1] = hi = hi + sd[0] / -u[0]
            _, sd, u = motion.state(np.array([np.nextafter(hi, lo)]))
        return
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if motion.state(np.array([mid]))[1][0] > 0.0:
            lo = mid
        else:
            hi = mid
    t[-1] = hi


def join(parts):
    """
    One motion's node arrays (t, y, dy, u, arc, H, bjoint) from consecutive shot pieces
    [(t, y, dy, u, arc, H, joint)], each recorded from t = 0 and E = 0 and starting where
    the previous one ends; joint: the velocity boundary the piece starts on (-1: none),
    recorded where its arc is VELOCITY, or kernel.FORCED_HI / FORCED_LO for a piece forced
    onto a torque bound, recorded where its arc is that bound's.

    A junction keeps both nodes, at the same time: the end of one piece and the start of
    the next. The state is continuous there but the costates jump at a boundary entry
    (and differ by the junction residual elsewhere), so an interval between nodes never
    spans two pieces: every state between nodes is interpolated within its own piece.
    """
    out = [[] for _ in range(7)]
    t0, E0 = 0.0, 0.0
    for t, y, dy, u, arc, H, joint in parts:
        y = y.copy()
        y[:, 4] += E0
        for k, x in enumerate((t + t0, y, dy, u, arc, H,
                               _node_codes(arc, joint))):
            out[k].append(x)
        t0, E0 = out[0][-1][-1], out[1][-1][-1, 4]
    return tuple(np.concatenate(x) for x in out)


def _node_codes(arc, joint):
    """A piece's bjoint (ShotMotion): joint where it rides that velocity boundary,
    ON_BRIDGE on a singular slope, the piece's FORCED_HI / FORCED_LO (as joint) where it was
    forced onto a torque bound, else -1."""
    forced = (joint in (K.FORCED_HI, K.FORCED_LO)) & ((arc == K.UPPER) | (arc == K.LOWER))
    return np.where(arc == K.VELOCITY, joint, np.where(
        arc == K.BRIDGE, K.ON_BRIDGE, np.where(forced, joint, -1)))


def free_time_guess(pd, eps2):
    """Duration of the unconstrained optimum of one joint with the path's mean inertia."""
    mbar = float(np.mean(np.linalg.norm(pd.m, axis=1)))
    return (36.0 * eps2 * mbar ** 2 * pd.length ** 2) ** 0.25


def boundary(pd, joint, s):
    """V_j(s) = v_j / |q_j'(s)| and dV_j/ds at one s: joint j's velocity boundary."""
    return K.boundary(pd.s, pd.coef, pd.velocity_state(), int(joint), float(s))


def boundaries(pd, joint, s):
    """boundary() at each of the path parameters s (K,): (V_j, dV_j/ds), each (K,)."""
    j = int(joint)
    dq, ddq = pd_dq(pd, s, 1)[:, j], pd_dq(pd, s, 2)[:, j]
    v = pd.velocity_state()[j]
    with np.errstate(divide='ignore', invalid='ignore'):
        return v / np.abs(dq), -v * np.where(dq > 0.0, 1.0, -1.0) * ddq / (dq * dq)


def pd_dq(pd, s, order=1):
    """q'(s) (order 1) or q''(s) (order 2), (K, n), from the path-dynamics splines (exact:
    q' is quadratic per segment)."""
    return pd._splines(s, slice((2 + order) * pd.n, (3 + order) * pd.n))[0]


def velocity_excess(pd, motion, tol):
    """(s, joint) where the motion breaks a velocity limit most, at its nodes or between
    them (between_nodes), if by more than tol; None if it keeps every limit."""
    if pd.v_max is None:
        return None
    over = velocity_excesses(pd, between_nodes(motion, pd), tol)
    return over[0] if over else None


# points per interval between nodes at which the velocity limits are checked: a motion on
# an interior or torque-bound arc can graze a limit between two nodes (by 3e-5 of it, on the
# Kinova arm, where both nodes kept it); only in the intervals where a cubic through the
# nodes' joint velocities and accelerations comes within NEAR of a limit
BETWEEN = 4
NEAR = 1e-3


def between_nodes(motion, pd, per=BETWEEN):
    """
    (s, sd) (K', 2) of the motion at its nodes and, in the intervals between them that may
    come near a velocity limit of pd's, at ``per`` points evenly inside (the motion between
    nodes: ShotMotion.state), in time order.
    """
    t, y = motion.t, motion.y
    near = _near_limits(pd, motion)
    f = np.arange(1, per + 1) / (per + 1)
    # an interval whose two nodes ride one velocity boundary rides it throughout (as
    # kernel.dense integrates it): there sd = V_j(s), so the points are placed evenly in s
    # and take the boundary's speed; the others are integrated
    bj = np.full(len(t), -1) if motion.bjoint is None else motion.bjoint
    ridden = near & (bj[:-1] >= 0) & (bj[1:] == bj[:-1])
    k = np.flatnonzero(near & ~ridden)
    inside = (t[k, None] + f[None, :] * (t[k + 1] - t[k])[:, None]).ravel()
    s_in, sd_in, _ = motion.state(inside) if inside.size else (inside, inside, inside)
    r = np.flatnonzero(ridden)     # none without velocity limits (_near_limits)
    t_on = (t[r, None] + f[None, :] * (t[r + 1] - t[r])[:, None]).ravel()
    s_on = (y[r, None, 0] + f[None, :] * (y[r + 1, 0] - y[r, 0])[:, None]).ravel()
    sd_on = s_on.copy()
    if r.size:
        j_on = np.repeat(bj[r].astype(int), per)
        with np.errstate(divide='ignore'):
            sd_on = pd.v_max[j_on] / np.abs(pd_dq(pd, s_on)[np.arange(len(s_on)), j_on])
    ts = np.concatenate([t, inside, t_on])
    order = np.argsort(ts, kind='stable')
    return np.column_stack([np.concatenate([y[:, 0], s_in, s_on]),
                            np.concatenate([y[:, 1], sd_in, sd_on])])[order]


def _near_limits(pd, motion, points=8):
    """Which intervals between the motion's nodes a cubic (Hermite) through the nodes'
    joint velocities q'(s) sd and accelerations q''(s) sd^2 + q'(s) u brings within NEAR
    of a velocity limit of pd's (at ``points`` points inside)."""
    if pd.v_max is None:
        return np.zeros(len(motion.t) - 1, dtype=bool)
    s, sd, u = motion.y[:, 0], motion.y[:, 1], motion.u
    dq, ddq = pd_dq(pd, s), pd_dq(pd, s, 2)
    v = dq * sd[:, None] / pd.v_max
    a = (ddq * (sd * sd)[:, None] + dq * u[:, None]) / pd.v_max
    dt = np.diff(motion.t)
    # the cubic is within max(|v0|, |v1|) + 4/27 h (|a0| + |a1|) (h00 + h01 = 1, both >= 0;
    # |h10|, |h11| <= 4/27): only the intervals where that bound comes near are evaluated
    bound = np.max(np.maximum(np.abs(v[:-1]), np.abs(v[1:])) +
                   (4.0 / 27.0) * dt[:, None] * (np.abs(a[:-1]) + np.abs(a[1:])), axis=1)
    near = (bound >= 1.0 - NEAR) & (dt > 0.0)
    k = np.flatnonzero(near)
    h = dt[k, None, None]
    x = (np.arange(1, points + 1) / (points + 1))[None, :, None]
    h00, h10 = 2 * x ** 3 - 3 * x ** 2 + 1, x ** 3 - 2 * x ** 2 + x
    h01, h11 = -2 * x ** 3 + 3 * x ** 2, x ** 3 - x ** 2
    cubic = (h00 * v[k, None] + h10 * h * a[k, None] + h01 * v[k + 1, None] +
             h11 * h * a[k + 1, None])
    near[k] = np.max(np.abs(cubic), axis=(1, 2), initial=0.0) >= 1.0 - NEAR
    return near


def velocity_excesses(pd, y, tol):
    """
    Where the states y (K, >= 2: s, sd, ...) in time order break velocity limits by more
    than tol: [(s, joint)], the worst state of each run of states beyond the same joint's
    limit, the worst run first.
    """
    if pd.v_max is None:
        return []
    s, sd = y[:, 0], y[:, 1]
    ratio = np.abs(pd_dq(pd, s)) * sd[:, None] / pd.v_max
    runs = []
    for j in range(pd.n):
        beyond = np.flatnonzero(ratio[:, j] > 1 + tol)
        for run in np.split(beyond, np.flatnonzero(np.diff(beyond) > 1) + 1):
            if run.size:
                k = run[np.argmax(ratio[run, j])]
                runs.append((ratio[k, j], float(s[k]), j))
    return [(s_k, j) for _, s_k, j in sorted(runs, reverse=True)]


def _node_ratios(pd, guess):
    """|q'(s)| sd / v_max (K, n) at the grid motion's nodes."""
    with np.errstate(divide='ignore'):
        return np.sqrt(guess.x)[:, None] * np.abs(pd_dq(pd, guess.s)) / \
            pd.velocity_state()[None, :pd.n]


def reaches_velocity_limit(pd, guess, margin=1e-3):
    """Whether the grid motion comes within margin of a velocity limit at a node: whether
    seed_arcs finds an arc (its runs start at such nodes)."""
    return pd.v_max is not None and hasattr(guess, 'x') and \
        bool(np.any(_node_ratios(pd, guess) >= 1.0 - margin))


def seed_arcs(pd, guess, margin=1e-3):
    """
    Velocity boundary arcs of a grid motion: [(s_first, s_last, joint)], one per run of
    grid nodes within ``margin`` of a limit and on the same joint's. A run's nodes below
    the margin count as on it where the motion between every two of them comes within
    the margin (at eighths of the intervals, x linear in s): a motion that keeps the limits
    between its nodes (direct's exact_limits) rides a bending boundary with its nodes
    below it.
    """
    if pd.v_max is None or not hasattr(guess, 'x'):
        return []
    v = pd.velocity_state()[None, :pd.n]
    ratio = _node_ratios(pd, guess)
    joint = np.argmax(ratio, axis=1)
    riding = np.max(ratio, axis=1) >= 1.0 - margin
    # the largest ratio inside each interval, and its joint
    s_in = guess.s[:-1, None] + np.diff(guess.s)[:, None] * EIGHTHS
    x_in = guess.x[:-1, None] + np.diff(guess.x)[:, None] * EIGHTHS
    with np.errstate(divide='ignore'):
        inside = np.max(np.sqrt(x_in)[:, :, None] * np.abs(pd_dq(pd, s_in.ravel())).reshape(
            s_in.shape + (pd.n,)) / v[None], axis=1)
    touch = np.max(inside, axis=1) >= 1.0 - margin
    touch_joint = np.argmax(inside, axis=1)
    on = np.flatnonzero(riding)
    for a, b in zip(on[:-1], on[1:]):
        if b > a + 1 and joint[a] == joint[b] and np.all(touch[a:b]) and \
                np.all(touch_joint[a:b] == joint[a]):
            riding[a + 1:b], joint[a + 1:b] = True, joint[a]
    arcs = []
    for k in np.flatnonzero(riding):
        if arcs and arcs[-1][3] == k - 1 and arcs[-1][2] == joint[k]:
            arcs[-1][1], arcs[-1][3] = guess.s[k], k
        else:
            arcs.append([guess.s[k], guess.s[k], int(joint[k]), k])
    return [(a, b, j) for a, b, j, _ in arcs]
