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

The integration itself is compiled (:mod:`te_planner.pmp_kernel`).
"""

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from . import pmp_kernel as K
from .sampling import ShotMotion

ARC_NAMES = {K.INTERIOR: 'interior', K.UPPER: 'upper', K.LOWER: 'lower'}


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

    @property
    def duration(self):
        return self.motion.duration

    @property
    def energy(self):
        return self.motion.energy()

    def arcs(self):
        """[(name, s_start, s_end)] of the interior and bound arcs along the solution."""
        arc = self.motion.arc
        s = self.motion.y[:, 0]
        out = []
        start = 0
        for i in range(1, len(arc) + 1):
            if i == len(arc) or arc[i] != arc[start]:
                out.append((ARC_NAMES.get(int(arc[start]), 'inadmissible'), float(s[start]),
                            float(s[min(i, len(arc) - 1)])))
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


class _Shooter:
    """Miss function of lam1(0) at fixed eps^2 and step; counts shots."""

    def __init__(self, pd, eps2, lam2, dt, max_steps, deadline):
        self.pd, self.eps2, self.lam2 = pd, eps2, lam2
        self.dt, self.max_steps, self.deadline = dt, int(max_steps), deadline
        self.shots = 0
        self.last = None
        self._dummy = (np.empty(1), np.empty((1, 5)), np.empty((1, 5)), np.empty(1),
                       np.empty(1, dtype=np.int64), np.empty(1))

    def run(self, lam1, record=False):
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise PlanningTimeout('planning_timeout reached during PMP shooting')
        pd = self.pd
        if record:
            size = self.max_steps + 2
            rec = (np.empty(size), np.empty((size, 5)), np.empty((size, 5)), np.empty(size),
                   np.empty(size, dtype=np.int64), np.empty(size))
        else:
            rec = self._dummy
        self.shots += 1
        out = K.shoot(pd.s, pd.coef, pd.tau_lo, pd.tau_hi, self.eps2, pd.length, pd.breaks, lam1,
                      self.lam2, self.dt, self.max_steps, record, *rec)
        self.last = out
        return out, rec

    def miss(self, lam1):
        (status, _, t_end, s_end, sd_end, u_end, E, _), _ = self.run(lam1)
        s_f = self.pd.length
        if not all(np.isfinite((t_end, s_end, sd_end, u_end, E))):
            raise PmpFailure(f'the shot from lam1 = {lam1:.6g} produced a non-finite state '
                             f'(status {status}, s = {s_end:.4g}, sd = {sd_end:.4g})')
        if status == K.STOPPED:
            return (s_end - s_f) / s_f
        if status == K.PASSED_END:
            if u_end < 0:
                return sd_end ** 2 / (2.0 * -u_end * s_f)
            return 1.0 + sd_end
        if status == K.ABOVE_MVC:
            return 1.0
        if status == K.OUT_OF_STEPS:
            return (s_end - s_f) / s_f - 1.0
        raise PmpFailure('the optimal control at rest does not move the arm forward '
                         '(status BAD_START)')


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
        status, nodes, t_end, s_end, sd_end, u_end, E, hmax = out
        res_s = abs(s_end - pd.length)
        res = max(res_s / pd.length, sd_end * t_end / pd.length)
        if best is None or res < best[0]:
            best = (res, cand, out, rec)
    shots += shooter.shots
    res, lam1, out, rec = best
    status, nodes, t_end, s_end, sd_end, u_end, E, hmax = out
    if res > tol:
        raise PmpFailure(
            f'shooting at eps^2 = {eps2:.3g} converged to a jump of the miss function: '
            f'the motion ends {s_end - pd.length:+.3g} from the end of the path with speed '
            f'{sd_end:.3g} (tolerance {tol:.1g} of the path length)')
    t, y, dy, u, arc, H = (r[:nodes].copy() for r in rec)
    motion = ShotMotion(t=t, y=y, dy=dy, u=u, arc=arc, H=H, pd=pd, eps2=eps2)
    return PmpSolution(motion=motion, lam1=lam1, lam2=lam2, residual_s=abs(s_end - pd.length),
                       residual_sd=sd_end, max_abs_H=float(np.max(np.abs(H))), shots=shots)


def solve_pmp(pd, eps, t_ref, n_steps=2000, deadline=None, tol=1e-6, continuation_factor=0.2):
    """
    Time-energy optimal motion for eps > 0 by shooting on lam1(0).

    pd: PathDynamics; eps: the weight (cost t_f + eps^2 E); t_ref: a duration
    scale [s] (the TOPP-RA time); n_steps: RK4 steps over the motion; deadline:
    time.monotonic() value after which PlanningTimeout is raised; tol: accepted
    end residual, relative to the path length. Raises PmpFailure if neither a
    direct attempt nor continuation from eps^2 = 1 converges.
    """
    eps2 = float(eps) ** 2
    if not eps2 > 0:
        raise ValueError('solve_pmp needs eps > 0 (eps = 0 is the time-optimal problem)')
    t_guess = max(t_ref, _free_time_guess(pd, eps2))
    try:
        return _shoot_eps(pd, eps2, None, t_guess, n_steps, deadline, tol)
    except PmpFailure as first:
        direct_error = first
    # continuation from a large eps down to the target
    eps2_start = max(1.0, eps2)
    sequence = [eps2_start]
    while sequence[-1] * continuation_factor > eps2:
        sequence.append(sequence[-1] * continuation_factor)
    if sequence[-1] != eps2:
        sequence.append(eps2)
    lam1, t_f, steps = None, max(t_ref, _free_time_guess(pd, eps2_start)), []
    for i, e2 in enumerate(sequence):
        try:
            sol = _shoot_eps(pd, e2, lam1, t_f, n_steps, deadline, tol)
        except PmpFailure as exc:
            raise PmpFailure(f'{direct_error}; continuation in eps^2 from {eps2_start:g} '
                             f'failed at eps^2 = {e2:.3g}: {exc}') from None
        if i + 1 < len(sequence):
            # lam1 scales roughly like sqrt(eps) for a free (unconstrained) motion
            ratio = (sequence[i + 1] / e2) ** 0.25
            lam1, t_f = sol.lam1 * ratio, sol.duration
        steps.append((e2, sol.duration, sol.shots))
    sol.continuation = steps
    sol.shots = sum(s[2] for s in steps)
    return sol


def _free_time_guess(pd, eps2):
    """Duration of the unconstrained optimum of one joint with the path's mean inertia."""
    mbar = float(np.mean(np.linalg.norm(pd.m, axis=1)))
    return (36.0 * eps2 * mbar ** 2 * pd.length ** 2) ** 0.25


def warm_up():
    """Compile (or load from numba's cache) the integrator on a one-joint problem."""
    from .path_dynamics import PathDynamics
    s = np.linspace(0.0, 1.0, 5)
    coef = np.zeros((4, 4, 3))
    coef[:, 0, 0] = 1.0  # m = 1, b = g = 0
    ones = np.ones((5, 1))
    pd = PathDynamics(s=s, q=s[:, None], dq=ones, ddq=0 * ones, m=ones, b=0 * ones,
                      g=0 * ones, tau_lo=np.array([-1e3]), tau_hi=np.array([1e3]), v_max=None,
                      coef=coef, breaks=np.array([0.5]))
    sol = solve_pmp(pd, 0.5, 1.0, n_steps=200)
    sol.motion.state(sol.motion.t[:3])
