"""
Time-energy optimal motion by Pontryagin shooting (Shiller 1994).

Minimises J = t_f + eps^2 * integral(tau^T tau) dt along the path, rest to rest,
under the torque limits. With H = 0 at the start (free final time, autonomous
problem) lam2(0) follows from the control at rest, so the only unknown is
lam1(0). :func:`solve_pmp` finds it by a bracketing root search on the miss
function

    F(lam1) = (s_stop - s_f) / s_f               if the motion stops before s_f
            = sd_f^2 / (2 |sdd_f| s_f)           if it passes s_f at speed sd_f
                                                  (the distance it would need to stop)
            = +1                                  if it leaves the admissible region,

which is increasing in lam1 (a larger lam1 lowers lam2 and so raises the
control). A sign change is not taken as a root: the residual at the end
(distance to s_f and speed there) is checked, since at small eps F was seen to
jump. When a direct attempt fails, the solution is continued in eps from a
large eps down to the one asked for (the paper's approach), each root seeding
the next bracket.

Joint velocity limits are handled by :func:`solve_pmp_velocity` (boundary arcs
joined phase by phase). The integration itself is compiled
(:mod:`te_planner.pmp_kernel`).
"""

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from . import pmp_kernel as K
from .sampling import ShotMotion

ARC_NAMES = {K.INTERIOR: 'interior', K.UPPER: 'upper', K.LOWER: 'lower',
             K.VELOCITY: 'velocity'}


class PmpFailure(RuntimeError):
    """Shooting did not produce a trajectory that meets the end conditions."""


class PlanningTimeout(RuntimeError):
    """The time budget ran out."""


@dataclass
class PmpSolution:
    """A converged shot: the motion, lam1(0), lam2(0) and diagnostics."""

    motion: ShotMotion
    lam1: float
    lam2: float
    residual_s: float      # |s_end - s_f| [path units]
    residual_sd: float     # speed left at the end [path units / s]
    max_abs_H: float
    shots: int
    continuation: list = field(default_factory=list)
    method: str = 'single shooting'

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
        s = self.motion.y[:, 0]
        out = []
        start = 0
        for i in range(1, len(arc) + 1):
            if i == len(arc) or arc[i] != arc[start] or bj[i] != bj[start]:
                out.append((ARC_NAMES.get(int(arc[start]), 'inadmissible'), float(s[start]),
                            float(s[min(i, len(arc) - 1)]), int(bj[start])))
                start = i
        return out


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


def _integrate(pd, eps2, s_target, start, dt, max_steps, deadline, record, vst=None):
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


class _Shooter:
    """Miss function of lam1(0) at fixed eps^2 and step; counts shots."""

    def __init__(self, pd, eps2, lam2, dt, max_steps, deadline):
        self.pd, self.eps2, self.lam2 = pd, eps2, lam2
        self.dt, self.max_steps, self.deadline = dt, int(max_steps), deadline
        self.shots = 0
        self.last = None

    def run(self, lam1, record=False):
        self.shots += 1
        out, rec = _integrate(self.pd, self.eps2, self.pd.length, (0.0, 0.0, lam1, self.lam2),
                              self.dt, self.max_steps, self.deadline, record)
        self.last = out
        return out, rec

    def miss(self, lam1):
        out, _ = self.run(lam1)
        return _end_miss(out, self.pd.length, f'the shot from lam1 = {lam1:.6g}')


def _end_miss(out, s_f, what):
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


def _end_residual(s_end, sd_end, t_end, s_f):
    """How far a shot ends from rest at s_f: distance and speed x time, relative to s_f."""
    return max(abs(s_end - s_f) / s_f, sd_end * t_end / s_f)


def _bracket(f, guess, scale, max_expand=60):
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
    raise PmpFailure(f'no sign change of the miss function found from lam1 = {guess:.6g}')


def _shoot_eps(pd, eps2, lam1_guess, t_guess, n_steps, deadline, tol):
    """Solve one eps^2; returns (PmpSolution-like tuple) or raises PmpFailure."""
    lam2, _, _ = initial_costate(pd, eps2)
    if lam1_guess is None:
        lam1_guess = 2.0 * lam2 / t_guess  # exact for one joint of constant inertia
    shots = 0
    # coarse pass: a step from the guessed duration, loose root
    dt = t_guess / max(200, n_steps // 4)
    shooter = _Shooter(pd, eps2, lam2, dt, max_steps=int(60 * t_guess / dt) + 100,
                       deadline=deadline)
    a, b = _bracket(shooter.miss, lam1_guess, 0.1 * abs(lam1_guess) + 1e-12)
    lam1 = brentq(shooter.miss, a, b, xtol=1e-10 * max(1.0, abs(a)), rtol=1e-10, maxiter=200) \
        if a != b else a
    t_f = shooter.last[2]
    shots += shooter.shots
    # fine pass: n_steps over the coarse duration, tight root bracketed near the coarse one
    dt = t_f / n_steps
    shooter = _Shooter(pd, eps2, lam2, dt, max_steps=int(3 * n_steps) + 100, deadline=deadline)
    a, b = _bracket(shooter.miss, lam1, 1e-6 * abs(lam1) + 1e-12)
    lam1 = brentq(shooter.miss, a, b, xtol=1e-15 * max(1.0, abs(a)), rtol=1e-15,
                  maxiter=300) if a != b else a
    # choose whichever bracket end leaves the smaller residual
    best = None
    for cand in (lam1, a, b):
        out, rec = shooter.run(cand, record=True)
        status, nodes, t_end, s_end, sd_end, u_end, E, hmax, _, _ = out
        res = _end_residual(s_end, sd_end, t_end, pd.length)
        if best is None or res < best[0]:
            best = (res, cand, out, rec)
    shots += shooter.shots
    res, lam1, out, rec = best
    status, nodes, t_end, s_end, sd_end, u_end, E, hmax, _, _ = out
    if res > tol:
        raise PmpFailure(
            f'shooting at eps^2 = {eps2:.3g} converged to a jump of the miss function: '
            f'the motion ends {s_end - pd.length:+.3g} from the end of the path with speed '
            f'{sd_end:.3g} (tolerance {tol:.1g} of the path length)')
    t, y, dy, u, arc, H = (r[:nodes].copy() for r in rec)
    motion = _motion(pd, eps2, t, y, dy, u, arc, H)
    return PmpSolution(motion=motion, lam1=lam1, lam2=lam2, residual_s=abs(s_end - pd.length),
                       residual_sd=sd_end, max_abs_H=float(np.max(np.abs(H))), shots=shots)


def solve_pmp(pd, eps, t_ref, n_steps=2000, deadline=None, tol=1e-6, continuation_factor=0.2,
              seed=None, segments=32, multiple_first=False):
    """
    Time-energy optimal motion for eps > 0 by shooting on lam1(0).

    pd: PathDynamics; eps: the weight (cost t_f + eps^2 E); t_ref: a duration
    scale [s] (the TOPP-RA time); n_steps: RK4 steps over the motion; deadline:
    time.monotonic() value after which PlanningTimeout is raised; tol: accepted
    end residual, relative to the path length.

    Tried in turn: single shooting from the closed-form guess of lam1(0);
    multiple shooting (``segments`` segments, then twice as many) seeded from the
    motion ``seed(SEED_GRID_POINTS)`` returns (a coarse direct solution on that many
    intervals), for long or slow motions
    whose costate dynamics make single shooting too sensitive (first, with
    ``multiple_first``: when the seed is at hand anyway); continuation in eps^2 from
    1 down to eps^2. Raises PmpFailure if none converges.
    """
    eps2 = float(eps) ** 2
    if not eps2 > 0:
        raise ValueError('solve_pmp needs eps > 0 (eps = 0 is the time-optimal problem)')
    t_guess = max(t_ref, _free_time_guess(pd, eps2))
    errors = []

    def single():
        return _shoot_eps(pd, eps2, None, t_guess, n_steps, deadline, tol)

    def multiple():
        attempts = ((SEED_GRID_POINTS, segments), (SEED_GRID_POINTS, 2 * segments))
        return _multiple_shooting_attempts(pd, eps2, seed, attempts, n_steps, deadline, tol)

    def continuation():
        return _continuation(pd, eps2, t_ref, n_steps, deadline, tol, continuation_factor)

    strategies = [('single shooting', single), ('multiple shooting', multiple)]
    if seed is None:
        strategies.pop()
    elif multiple_first:
        strategies.reverse()
    for name, strategy in strategies + [('', continuation)]:
        try:
            return strategy()
        except PmpFailure as exc:
            errors.append(f'{name}: {exc}' if name else str(exc))
    raise PmpFailure('; '.join(errors))


def _continuation(pd, eps2, t_ref, n_steps, deadline, tol, factor):
    """The paper's continuation: solve eps^2 = 1, then smaller eps^2, each seeding the next."""
    eps2_start = max(1.0, eps2)
    sequence = [eps2_start]
    while sequence[-1] * factor > eps2:
        sequence.append(sequence[-1] * factor)
    if sequence[-1] != eps2:
        sequence.append(eps2)
    lam1, t_f, steps = None, max(t_ref, _free_time_guess(pd, eps2_start)), []
    for i, e2 in enumerate(sequence):
        try:
            sol = _shoot_eps(pd, e2, lam1, t_f, n_steps, deadline, tol)
        except PmpFailure as exc:
            raise PmpFailure(f'continuation in eps^2 from {eps2_start:g} failed at eps^2 = '
                             f'{e2:.3g}: {exc}') from None
        if i + 1 < len(sequence):
            # lam1 scales roughly like sqrt(eps) for a free (unconstrained) motion
            ratio = (sequence[i + 1] / e2) ** 0.25
            lam1, t_f = sol.lam1 * ratio, sol.duration
        steps.append((e2, sol.duration, sol.shots))
    sol.continuation = steps
    sol.shots = sum(s[2] for s in steps)
    sol.method = 'continuation'
    return sol


def _boundary(pd, joint, s):
    """V_j(s) = v_j / |q_j'(s)| and dV_j/ds at one s: joint j's velocity boundary."""
    return K.boundary(pd.s, pd.coef, pd.velocity_state(), int(joint), float(s))


def _hamiltonian(pd, eps2, s, sd, lam1, lam2, u):
    m, b, g = pd.evaluate(np.array([float(s)]))
    tau = m[0] * u + b[0] * sd ** 2 + g[0]
    return 1.0 + eps2 * tau @ tau + lam1 * sd + lam2 * u


class _Segments:
    """
    The segments of a multiple-shooting problem and their residual.

    Junction i (1..M-1) is either a fixed position s_i with unknowns (sd, lam1, lam2),
    or (joint j >= 0) the entry onto joint j's velocity boundary, with unknowns
    (s_in, lam1+, lam2+): the segment from it starts on the boundary, sd = V_j(s_in),
    with the costates after the entry jump, rides the boundary and leaves it where the
    kernel's control law does. Z = [lam1(0), unknowns of junction 1, ...].
    """

    def __init__(self, pd, eps2, s_nodes, joints, lam2_0, dt, max_steps, deadline):
        self.pd, self.eps2, self.lam2_0 = pd, eps2, lam2_0
        self.s_nodes, self.joints = np.asarray(s_nodes, float), [int(j) for j in joints]
        self.M = len(self.s_nodes) + 1
        self.dt, self.max_steps, self.deadline = dt, int(max_steps), deadline
        self.shots = 0

    def joint(self, i):
        return -1 if i == 0 or i == self.M else self.joints[i - 1]

    def position(self, i, Z):
        if i == 0:
            return 0.0
        if i == self.M:
            return self.pd.length
        return Z[3 * i - 2] if self.joint(i) >= 0 else self.s_nodes[i - 1]

    def start(self, i, Z):
        """(s, sd, lam1, lam2) at the start of segment i, and the kernel's vst."""
        if i == 0:
            return (0.0, 0.0, Z[0], self.lam2_0), self.pd.velocity_state()
        a, l1, l2 = Z[3 * i - 2:3 * i + 1]
        j = self.joint(i)
        if j < 0:
            return (self.s_nodes[i - 1], a, l1, l2), self.pd.velocity_state()
        return (a, _boundary(self.pd, j, a)[0], l1, l2), self.pd.velocity_state(j)

    def run(self, i, Z, record=False):
        self.shots += 1
        z, vst = self.start(i, Z)
        return _integrate(self.pd, self.eps2, self.position(i + 1, Z), z, self.dt,
                          self.max_steps, self.deadline, record, vst)

    def integrate(self, i, Z):
        """The kernel's result of segment i, or None if it does not reach its end."""
        out, _ = self.run(i, Z)
        status, _, t_end, s_end, sd_end, u_end, E, _, l1, l2 = out
        if not np.all(np.isfinite((s_end, sd_end, l1, l2, E))):
            return None
        if i < self.M - 1:
            return out if status == K.PASSED_END and sd_end > 0 else None
        if status == K.STOPPED or (status == K.PASSED_END and u_end < 0):
            return out
        return None

    def miss(self, i, out, Z):
        """Residual of segment i's end (the kernel's result out) against junction i+1."""
        _, _, _, s_end, sd_end, u_end, _, _, l1, l2 = out
        if i == self.M - 1:
            s_f = self.pd.length
            if out[0] == K.STOPPED:
                return np.array([(s_end - s_f) / s_f])
            return np.array([sd_end ** 2 / (2.0 * -u_end * s_f)])
        nxt = Z[3 * i + 1:3 * i + 4]
        j = self.joint(i + 1)
        if j < 0:
            return np.array([sd_end, l1, l2]) - nxt
        # entry onto joint j's boundary: on it; continuous H, which with H strictly convex
        # in u means a continuous control (a tangential entry: written as that, since the
        # jump of H is quadratic in the control's); a costate jump along
        # grad(sd - V_j) = (-V_j', 1)
        s_in, l1_in, l2_in = nxt
        V, dV = _boundary(self.pd, j, s_in)
        return np.array([sd_end - V, u_end - dV * V, (l1_in - l1) + dV * (l2_in - l2)])

    def residual(self, Z):
        R = np.empty(len(Z))
        outs = []
        for i in range(self.M):
            out = self.integrate(i, Z)
            if out is None:
                return None, None
            outs.append(out)
            R[3 * i:3 * i + 3 if i < self.M - 1 else len(Z)] = self.miss(i, out, Z)
        return R, outs

    def jacobian(self, Z, outs):
        """Forward differences, segment by segment (block-bidiagonal)."""
        J = np.zeros((len(Z), len(Z)))
        for i in range(self.M):
            rows = slice(3 * i, 3 * i + 3) if i < self.M - 1 else slice(len(Z) - 1, len(Z))
            base = self.miss(i, outs[i], Z)
            own = [0] if i == 0 else [3 * i - 2, 3 * i - 1, 3 * i]
            nxt = [] if i == self.M - 1 else [3 * i + 1, 3 * i + 2, 3 * i + 3]
            moves_end = self.joint(i + 1) >= 0    # the next entry's s_in moves the end
            for c in own + nxt:
                reintegrate = c in own or (moves_end and c == nxt[0])
                out = None
                for h in (1e-7 * max(abs(Z[c]), 1e-3), -1e-7 * max(abs(Z[c]), 1e-3)):
                    Zp = Z.copy()
                    Zp[c] += h
                    out = self.integrate(i, Zp) if reintegrate else outs[i]
                    if out is not None:
                        break
                if out is None:
                    raise PmpFailure(f'segment {i} fails next to the current iterate')
                J[rows, c] = (self.miss(i, out, Zp) - base) / h
        return J


def seed_arcs(pd, guess, margin=1e-3):
    """
    Velocity boundary arcs of a grid motion: [(s_first, s_last, joint)], one per run of
    grid nodes within ``margin`` of a limit and on the same joint's.
    """
    if pd.v_max is None or not hasattr(guess, 'x'):
        return []
    dq = np.abs(pd_dq(pd, guess.s))
    with np.errstate(divide='ignore'):
        ratio = np.sqrt(guess.x)[:, None] * dq / pd.velocity_state()[None, :pd.n]
    joint = np.argmax(ratio, axis=1)
    riding = np.max(ratio, axis=1) >= 1.0 - margin
    arcs = []
    for k in np.flatnonzero(riding):
        if arcs and arcs[-1][3] == k - 1 and arcs[-1][2] == joint[k]:
            arcs[-1][1], arcs[-1][3] = guess.s[k], k
        else:
            arcs.append([guess.s[k], guess.s[k], int(joint[k]), k])
    return [(a, b, j) for a, b, j, _ in arcs]


def _multiple_shooting(pd, eps2, guess, n_seg, n_steps, deadline, tol):
    """
    Newton (Broyden) on the junction states of about ``n_seg`` segments, seeded from
    the motion ``guess``.

    Junctions sit at the guess's positions at equal fractions of its duration. Where
    the guess (a grid motion) rides a velocity limit, the junction is that boundary's
    entry instead and the segment from it rides the boundary (fixed junctions inside
    or close to such an arc are dropped). The first segment starts at rest with
    lam2(0) from H = 0; the last must stop at s_f. The junction costates are chained
    from the start (:func:`_initialize_segments`); Newton runs on a quarter of the
    steps first, then on all. Converged entries are checked for a jump eta >= 0.
    """
    T = guess.duration
    if not np.isfinite(T) or T <= 0:
        raise PmpFailure('the seed motion has no finite duration')
    lam2_0, _, _ = initial_costate(pd, eps2)
    arcs = seed_arcs(pd, guess)
    tq = T * np.concatenate([[0.25 / n_seg], np.arange(1, n_seg) / n_seg])
    s_q = guess.state(tq)[0]
    if arcs:
        h = np.diff(guess.s)
        keep = np.ones(len(s_q), bool)
        for a, b, _ in arcs:
            k = np.searchsorted(guess.s, [a, b])
            lo = a - 3 * h[min(k[0], len(h) - 1)]
            hi = b + 3 * h[min(k[1], len(h) - 1)]
            keep &= (s_q < lo) | (s_q > hi)
        keep[0] = True
        nodes = sorted([(s, -1) for s in s_q[keep][1:]] + [(a, j) for a, _, j in arcs])
        s_nodes = np.array([s for s, _ in nodes])
        joints = [j for _, j in nodes]
    else:
        s_nodes, joints = s_q[1:], [-1] * (len(s_q) - 1)
    if hasattr(guess, 'x'):
        # sd and sdd from a smooth fit of sd^2(s) (sdd = (sd^2)'/2; the grid motion's own
        # sdd is piecewise constant): the targets of the junctions and the scale of the
        # tangency residuals
        x_fit = CubicSpline(guess.s, guess.x)
        sd_q = np.sqrt(np.maximum(x_fit(s_nodes), 1e-12))
        u_q = 0.5 * x_fit(s_nodes, 1)
    else:   # a shot motion (no arcs): the nodes are at the times tq[1:]
        sd_q, u_q = guess.state(tq[1:])[1:]
    for i, j in enumerate(joints):
        if j >= 0:
            sd_q[i] = _boundary(pd, j, s_nodes[i])[0]
    coarse = max(n_steps // 4, 100)
    segs = _Segments(pd, eps2, s_nodes, joints, lam2_0, T / coarse,
                     max_steps=3 * n_steps + 100, deadline=deadline)
    Z = _initialize_segments(segs, sd_q, T)
    rscale = np.concatenate([np.abs(Z[1:]) + 1e-3 * np.max(np.abs(Z)), [1.0]])
    for i, j in enumerate(joints):
        if j >= 0:   # rows of an entry: speed, control (tangency), costate jump
            r = slice(3 * i, 3 * i + 3)
            rscale[r] = sd_q[i], np.max(np.abs(u_q)), abs(Z[3 * i + 2]) + abs(Z[3 * i + 3])
    # Broyden's method on a coarse step first (a quarter of the steps), then on the
    # step asked for, from the coarse solution and Jacobian
    J = None
    for steps, jtol in ((coarse, 1e-5), (n_steps, 1e-8)):
        segs.dt = T / steps
        Z, J, outs = _newton(segs, Z, rscale, J, tol, jtol)
    for i, j in enumerate(joints):
        if j >= 0:
            eta = outs[i][9] - Z[3 * i + 3]       # lam2 before the entry - lam2 after
            if eta < -1e-9 * (abs(Z[3 * i + 3]) + 1.0):
                raise PmpFailure(f'the velocity boundary arc of joint {j} entered at s = '
                                 f'{Z[3 * i + 1]:.4g} has a negative multiplier ({eta:.3g}): '
                                 'the seed\'s arc structure is not optimal')
    return _assemble(segs, Z, lam2_0, tol)


# intervals of the coarse direct solution that seeds multiple shooting, and the (seed
# intervals, segments) solve_pmp_arcs tries in turn: more segments are less sensitive; a
# finer seed places the boundary entries better
SEED_GRID_POINTS = 150
ARC_ATTEMPTS = ((SEED_GRID_POINTS, 32), (SEED_GRID_POINTS, 64), (2 * SEED_GRID_POINTS, 32))


def solve_pmp_arcs(pd, eps, seed, n_steps=2000, deadline=None, tol=1e-6,
                   attempts=ARC_ATTEMPTS):
    """
    Time-energy optimal motion by multiple shooting whose arc structure comes from a
    coarse direct solution, ``seed(n)`` on n intervals: where it rides a joint velocity
    limit, the shot rides that boundary (entered tangentially, with a costate jump
    eta >= 0), elsewhere the control law decides. ``attempts``: (n, segments) tried in
    turn. Raises PmpFailure, naming every attempt, if none converges to an optimal
    structure (a negative jump is not).
    """
    return _multiple_shooting_attempts(pd, float(eps) ** 2, seed, attempts, n_steps,
                                       deadline, tol)


def _multiple_shooting_attempts(pd, eps2, seed, attempts, n_steps, deadline, tol):
    """Multiple shooting for each (seed intervals, segments) of ``attempts`` in turn, the
    seed from ``seed(n)``; PmpFailure naming every attempt if none converges."""
    errors = []
    for n_grid, n_seg in attempts:
        try:
            return _multiple_shooting(pd, eps2, seed(n_grid), n_seg, n_steps, deadline, tol)
        except PmpFailure as exc:
            errors.append(f'seed of {n_grid} intervals, {n_seg} segments: {exc}')
    raise PmpFailure('; '.join(errors))


def _newton(segs, Z, rscale, J, tol, jtol, max_iter=40):
    """
    Solve segs.residual(Z) = 0 by Broyden's method with a backtracking line search.

    J: a Jacobian to start from (None: forward differences); it is recomputed by
    differences when a Broyden step fails or had to be cut below 0.1. Returns (Z, J,
    the segments' results). Converged: junction residuals below jtol of their scales,
    end miss below tol / 10.
    """
    R, outs = segs.residual(Z)
    if R is None:
        raise PmpFailure('a segment of the seed does not reach its end')
    fresh = J is None
    if fresh:
        J = segs.jacobian(Z, outs)
    for it in range(max_iter):
        norm = np.max(np.abs(R[:-1]) / rscale[:-1]) if len(R) > 1 else 0.0
        if norm < jtol and abs(R[-1]) < 0.1 * tol:
            return Z, J, outs
        try:
            step = np.linalg.solve(J, -R)
        except np.linalg.LinAlgError:
            step = None
        merit = np.linalg.norm(R / rscale)
        alpha, Zn = 1.0, None
        for _ in range(0 if step is None else 10):
            Zn = Z + alpha * step
            Rn, outs_n = segs.residual(Zn)
            if Rn is not None and np.linalg.norm(Rn / rscale) < merit:
                break
            alpha *= 0.5
        else:
            if fresh:
                raise PmpFailure(f'multiple shooting stalled after {it} Newton steps '
                                 f'(junction residual {norm:.2e}, end miss {R[-1]:.2e})')
            J, fresh = segs.jacobian(Z, outs), True     # Broyden lost its way: restart
            continue
        dz, dR = Zn - Z, Rn - R
        Z, R, outs = Zn, Rn, outs_n
        if alpha < 0.1:    # far from the linear regime: a fresh Jacobian
            J, fresh = segs.jacobian(Z, outs), True
        else:
            J += np.outer(dR - J @ dz, dz) / (dz @ dz)
            fresh = False
    raise PmpFailure(f'multiple shooting did not converge in {max_iter} Newton steps')


def _lam1_from_H(pd, eps2, s, sd, lam2, joint=-1):
    """lam1 that makes H = 0 at (s, sd) with lam2 (the control follows from lam2 alone,
    or rides joint's velocity boundary)."""
    one = np.array([s], dtype=float)
    u, _ = K.control_many(pd.s, pd.coef, pd.tau_lo, pd.tau_hi, pd.velocity_state(), eps2, one,
                          np.array([sd]), np.array([lam2]), np.array([float(joint)]))
    return -(_hamiltonian(pd, eps2, s, sd, 0.0, lam2, u[0])) / sd


def _initialize_segments(segs, sd_q, T):
    """
    Junction states chained segment by segment towards the seed's speeds.

    Each segment starts from the previous one's end: at a fixed junction with its speed,
    lam2 moved by c and lam1 from H = 0; at an entry on the boundary, with the
    costates moved by the entry jump c (-V', 1). The one unknown per segment (lam1(0)
    for the first, c for the others) brings it to the seed's speed at its end (for the
    last: to rest at s_f), by a bracketing root search. Every segment then reaches its
    end, which Newton needs, and only the junction costates of fixed junctions and the
    H continuity of entries are left to it.
    """
    pd, eps2, M = segs.pd, segs.eps2, segs.M
    Z = np.zeros(3 * (M - 1) + 1)
    for i in range(1, M):
        if segs.joint(i) >= 0:
            Z[3 * i - 2] = segs.s_nodes[i - 1]      # the entry's position
    ends = [None]

    def fill(i, c):
        if i == 0:
            Z[0] = c
            return
        sd_e, l1_e, l2_e = ends[0][4], ends[0][8], ends[0][9]
        j = segs.joint(i)
        if j < 0:
            s0 = segs.s_nodes[i - 1]
            Z[3 * i - 2:3 * i + 1] = sd_e, _lam1_from_H(pd, eps2, s0, sd_e, l2_e + c), l2_e + c
        else:
            dV = _boundary(pd, j, segs.s_nodes[i - 1])[1]
            Z[3 * i - 2:3 * i + 1] = segs.s_nodes[i - 1], l1_e + c * dV, l2_e - c

    def miss(i, c):
        fill(i, c)
        out, _ = segs.run(i, Z)
        status, _, _, s_end, sd_end, u_end = out[:6]
        target = segs.position(i + 1, Z)
        span = target - segs.position(i, Z)
        if not np.isfinite(sd_end) or status == K.ABOVE_MVC:
            return 10.0
        if status == K.STOPPED:   # too slow (below -1 if not the last segment)
            return (s_end - target) / span - (1.0 if i < M - 1 else 0.0)
        if i < M - 1:
            return sd_end / sd_q[i] - 1.0                  # speed error at the end
        return sd_end ** 2 / (2.0 * abs(u_end) * span) if u_end < 0 else 10.0

    for i in range(M):
        if i == 0:
            guess = 2.0 * segs.lam2_0 / T
            scale = 0.05 * abs(guess) + 1e-6
        else:
            guess, scale = 0.0, 0.05 * (abs(ends[0][9]) + 1e-6)
        found = None
        # lam1(0) up: faster; lam2 up (fixed junction): slower; a larger entry jump keeps
        # the motion on the boundary longer: faster
        for sign in ((1.0,) if i == 0 else (-1.0, 1.0) if segs.joint(i) < 0 else (1.0, -1.0)):
            def f(c, i=i, sign=sign):
                return sign * miss(i, c)
            try:
                found = f, _bracket(f, guess, scale)
                break
            except PmpFailure:
                continue
        if found is None:
            raise PmpFailure(f'segment {i} of the seed cannot be brought to the seed\'s speed')
        f, (a, b) = found
        # a loose root: Newton refines it
        c = brentq(f, a, b, xtol=1e-6 * scale, rtol=1e-8, maxiter=100) if a != b else a
        # at a jump of the miss function keep a side on which the segment reaches its end
        for x in (c, a, b):
            fill(i, x)
            out = segs.integrate(i, Z)
            if out is not None:
                break
        else:
            raise PmpFailure(f'segment {i} of the seed cannot be made to reach its end')
        ends[0] = out
    return Z


def _assemble(segs, Z, lam2_0, tol):
    """Record every segment of the converged multiple shot and join them into one motion."""
    pd = segs.pd
    parts, hmax, end = [], 0.0, None
    for i in range(segs.M):
        out, rec = segs.run(i, Z, record=True)
        nodes = out[1]
        t, y, dy, u, arc, H = (r[:nodes].copy() for r in rec)
        parts.append((t, y, dy, u, arc, H, segs.joint(i)))
        hmax = max(hmax, float(np.max(np.abs(H))))
        end = out
    t, y, dy, u, arc, H, bj = _join(parts)
    status, _, t_end, s_end, sd_end = end[:5]
    res = _end_residual(s_end, sd_end, t_end, pd.length)
    if res > tol:
        raise PmpFailure(f'multiple shooting ends {s_end - pd.length:+.3g} from the end of the '
                         f'path with speed {sd_end:.3g}')
    motion = _motion(pd, segs.eps2, t, y, dy, u, arc, H, bj)
    n_arcs = sum(1 for j in segs.joints if j >= 0)
    return PmpSolution(motion=motion, lam1=float(Z[0]), lam2=lam2_0,
                       residual_s=abs(s_end - pd.length), residual_sd=sd_end,
                       max_abs_H=hmax, shots=segs.shots,
                       method='multiple shooting' + (f' ({n_arcs} velocity arcs)'
                                                     if n_arcs else ''))


def _motion(pd, eps2, t, y, dy, u, arc, H, bjoint=None):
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
    if bjoint is not None and not np.any(bjoint >= 0):
        bjoint = None
    return ShotMotion(t=t, y=y, dy=dy, u=u, arc=arc, H=H, pd=pd, eps2=eps2, bjoint=bjoint)


def _join(parts):
    """
    One motion's node arrays (t, y, dy, u, arc, H, bjoint) from consecutive shot pieces
    [(t, y, dy, u, arc, H, joint)], each recorded from t = 0 and E = 0 and starting where
    the previous one ends; joint: the velocity boundary the piece starts on (-1: none),
    recorded where its arc is VELOCITY.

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
                               np.where(arc == K.VELOCITY, joint, -1))):
            out[k].append(x)
        t0, E0 = out[0][-1][-1], out[1][-1][-1, 4]
    return tuple(np.concatenate(x) for x in out)


def _free_time_guess(pd, eps2):
    """Duration of the unconstrained optimum of one joint with the path's mean inertia."""
    mbar = float(np.mean(np.linalg.norm(pd.m, axis=1)))
    return (36.0 * eps2 * mbar ** 2 * pd.length ** 2) ** 0.25


def warm_up():
    """Compile (or load from numba's cache) the integrator on a one-joint problem."""
    from .path_dynamics import PathDynamics
    s = np.linspace(0.0, 1.0, 5)
    coef = np.zeros((4, 4, 5))
    coef[:, 0, 0] = 1.0  # m = 1, b = g = 0, q' = 1, q'' = 0
    coef[:, 0, 3] = 1.0
    ones = np.ones((5, 1))
    pd = PathDynamics(s=s, q=s[:, None], dq=ones, ddq=0 * ones, m=ones, b=0 * ones,
                      g=0 * ones, tau_lo=np.array([-1e3]), tau_hi=np.array([1e3]), v_max=None,
                      coef=coef, breaks=np.array([0.5]))
    sol = solve_pmp(pd, 0.5, 1.0, n_steps=200)
    sol.motion.state(sol.motion.t[:3])
    _boundary(pd, 0, 0.5)      # the velocity-boundary helper of multiple shooting


def solve_pmp_velocity(pd, eps, t_ref, n_steps=2000, deadline=None, tol=1e-6, max_arcs=8):
    """
    Time-energy optimal motion whose optimum rides joint velocity limits.

    The velocity limit |q'_i| sd <= v_i is a first-order state constraint. With H
    strictly convex in u, H continuity at an entry forces a tangential entry
    (continuous control), and the costates jump there by a free multiplier eta >= 0
    along grad(sd - V(s)) = (-V', 1). So the motion is built phase by phase, each
    with one unknown: lam1(0) for the first, eta for each boundary arc. Each unknown
    is the root of the same miss function as single shooting, a crossing of a velocity
    limit counting as too fast. If the root stops exactly at s_f, that was the last
    phase; if it is a jump (the motion stops early on one side, crosses a limit on the
    other), the non-crossing side touches the limit tangentially where its margin is
    largest, and the next phase starts on the boundary there.
    """
    eps2 = float(eps) ** 2
    s_f = pd.length
    lam2_0, _, _ = initial_costate(pd, eps2)
    t_guess = max(t_ref, _free_time_guess(pd, eps2))
    dt = t_guess / n_steps
    max_steps = int(6 * n_steps) + 100
    v = pd.velocity_state()[:pd.n]
    parts, start, shots = [], None, 0
    for phase in range(max_arcs + 1):
        if phase == 0:
            def z_of(p):
                return (0.0, 0.0, p, lam2_0), pd.velocity_state(detect=True)
            guess, scale = 2.0 * lam2_0 / t_guess, 0.1 * abs(2.0 * lam2_0 / t_guess) + 1e-9
        else:
            s_b, sd_b, l1_b, l2_b, joint, dV = start

            def z_of(p, s_b=s_b, sd_b=sd_b, l1_b=l1_b, l2_b=l2_b, joint=joint, dV=dV):
                return ((s_b, sd_b, l1_b + p * dV, l2_b - p),
                        pd.velocity_state(boundary_joint=joint, detect=True))
            guess, scale = 0.0, 1e-3 * (abs(l2_b) + 1e-6)

        def run(p, record=False):
            nonlocal shots
            shots += 1
            z, vst = z_of(p)
            return _integrate(pd, eps2, s_f, z, dt, max_steps, deadline, record, vst)

        def miss(p):
            return _end_miss(run(p)[0], s_f, f'phase {phase}')

        if phase == 0:
            a, b = _bracket(miss, guess, scale)
        else:
            if miss(0.0) >= 0:
                raise PmpFailure(f'phase {phase}: leaving the boundary at once already '
                                 'overshoots')
            a, b, step = 0.0, scale, scale
            for _ in range(80):
                if miss(b) > 0:
                    break
                a, b, step = b, b + 2 * step, 2 * step
            else:
                raise PmpFailure(f'phase {phase}: no eta brings the motion to the end')
        p = brentq(miss, a, b, xtol=1e-15 * max(1.0, abs(a)), rtol=1e-15, maxiter=300) \
            if a != b else a
        out, rec = run(p, record=True)
        status, nodes, t_end, s_end, sd_end = out[:5]
        res = _end_residual(s_end, sd_end, t_end, s_f)
        t, y, dy, u, arc, H = (r[:nodes].copy() for r in rec)
        joint = -1 if phase == 0 else start[4]
        if status in (K.STOPPED, K.PASSED_END) and res <= tol:
            parts.append((t, y, dy, u, arc, H, joint))
            break
        # a jump: narrow it by bisection, keep the side that stays below every limit and
        # cut it at its closest approach
        for _ in range(200):
            mid = 0.5 * (a + b)
            if mid <= a or mid >= b:
                break
            if miss(mid) < 0:
                a = mid
            else:
                b = mid
        out, rec = run(a, record=True)
        nodes = out[1]
        t, y, dy, u, arc, H = (r[:nodes].copy() for r in rec)
        dq = np.abs(pd_dq(pd, y[:, 0]))
        margin = dq * y[:, 1:2] / v[None, :]
        if phase > 0:
            margin[arc == K.VELOCITY] = 0.0     # the arc being ridden is not a new touch
        k = int(np.argmax(np.max(margin, axis=1)))
        i = int(np.argmax(margin[k]))
        if margin[k, i] < 1 - 1e-3 or k == 0 or k == nodes - 1:
            raise PmpFailure(f'phase {phase}: the root is a jump of the miss function, but '
                             f'not a tangential touch of a velocity limit (margin '
                             f'{margin[k, i]:.4f})')
        parts.append((t[:k + 1], y[:k + 1], dy[:k + 1], u[:k + 1], arc[:k + 1], H[:k + 1],
                      joint))
        s_k = y[k, 0]
        sd_k, dV = _boundary(pd, i, s_k)
        start = (s_k, sd_k, y[k, 2], y[k, 3], i, dV)
    else:
        raise PmpFailure(f'more than {max_arcs} velocity boundary arcs')
    motion = _motion(pd, eps2, *_join(parts))
    return PmpSolution(motion=motion, lam1=float(parts[0][1][0, 2]), lam2=lam2_0,
                       residual_s=abs(s_end - s_f), residual_sd=sd_end,
                       max_abs_H=float(np.max(np.abs(H))), shots=shots,
                       method=f'velocity-arc shooting ({len(parts)} phases)')


def pd_dq(pd, s):
    """q'(s) (K, n) from the path-dynamics splines (exact: q' is quadratic per segment)."""
    k = pd.interval(s)
    d = (s - pd.s[k])[:, None]
    c = pd.coef[k][:, :, 3 * pd.n:4 * pd.n]
    return c[:, 0] + d * (c[:, 1] + d * (c[:, 2] + d * c[:, 3]))
