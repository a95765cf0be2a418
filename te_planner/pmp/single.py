"""
Single shooting on lam1(0) (Shiller 1994), and the paper's continuation in eps.

With H = 0 at the start (free final time, autonomous problem) lam2(0) follows from the
control at rest, so the only unknown is lam1(0). It is found by a bracketing root
search on the miss function (common.end_miss), increasing in lam1 (a larger lam1 lowers
lam2 and so raises the control). A sign change is not taken as a root: the residual at
the end (distance to s_f and speed there) is checked, since at small eps the miss
function was seen to jump.
"""

import numpy as np
from scipy.optimize import brentq

from .common import (PmpFailure, PmpSolution, bracket, end_miss, end_residual,
                     free_time_guess, initial_costate, integrate, recorded, shot_motion)


class _Shooter:
    """
    Miss function of lam1(0) at fixed eps^2 and step; counts shots and remembers them
    (bracketing, Brent's method and the secant steps evaluate some lam1 twice), each
    recorded if record is set.
    """

    def __init__(self, pd, eps2, lam2, dt, max_steps, deadline, record=False):
        self.pd, self.eps2, self.lam2 = pd, eps2, lam2
        self.dt, self.max_steps, self.deadline = dt, int(max_steps), deadline
        self.record = record
        self.shots = 0
        self.seen = {}            # lam1 -> (miss, kernel result, recording)

    def run(self, lam1):
        """(kernel result, recording or None) of the shot from lam1."""
        if lam1 not in self.seen:
            self.shots += 1
            out, rec = integrate(self.pd, self.eps2, self.pd.length,
                                 (0.0, 0.0, lam1, self.lam2), self.dt, self.max_steps,
                                 self.deadline, self.record)
            self.seen[lam1] = (end_miss(out, self.pd.length, f'the shot from lam1 = '
                                        f'{lam1:.6g}'), out, rec)
        return self.seen[lam1][1:]

    def miss(self, lam1):
        self.run(lam1)
        return self.seen[lam1][0]

    def slope(self, x):
        """d miss / d lam1 near x from the two evaluations nearest to it on one branch of
        the miss function (stopping early, or passing the end), or None."""
        pts = sorted(((abs(k - x), k, v[0]) for k, v in self.seen.items()))
        for sign in (np.sign(pts[0][2]), -np.sign(pts[0][2])):
            side = [(k, f) for _, k, f in pts if np.sign(f) == sign][:2]
            if len(side) == 2 and side[0][0] != side[1][0]:
                return (side[0][1] - side[1][1]) / (side[0][0] - side[1][0])
        return None


def shoot(pd, eps2, t_guess, n_steps, deadline, tol, lam1_guess=None):
    """
    lam1(0) by bracketing and Brent's method: a coarse pass (a quarter of the steps, loose
    root), then n_steps over the coarse duration with a tight root near the coarse one.
    Returns a PmpSolution; raises PmpFailure.
    """
    lam2, _, _ = initial_costate(pd, eps2)
    if lam1_guess is None:
        lam1_guess = 2.0 * lam2 / t_guess  # exact for one joint of constant inertia
    dt = t_guess / max(200, n_steps // 4)
    shooter = _Shooter(pd, eps2, lam2, dt, max_steps=int(60 * t_guess / dt) + 100,
                       deadline=deadline)
    a, b = bracket(shooter.miss, lam1_guess, 0.1 * abs(lam1_guess) + 1e-12)
    lam1 = brentq(shooter.miss, a, b, xtol=1e-6 * max(1.0, abs(a)), rtol=1e-6, maxiter=200) \
        if a != b else a
    t_f = shooter.run(lam1)[0][2]
    slope = shooter.slope(lam1)
    shots = shooter.shots
    dt = t_f / n_steps
    shooter = _Shooter(pd, eps2, lam2, dt, max_steps=int(3 * n_steps) + 100, deadline=deadline,
                       record=True)
    # the fine root: secant steps from the coarse one, the first with the coarse pass's
    # slope (the miss function is smooth there: a few shots); where they do not reach the
    # tolerance, bracketing and Brent's method
    best = None
    x1 = lam1 - shooter.miss(lam1) / slope if slope else lam1
    if x1 == lam1:
        x1 = lam1 * (1 + 1e-6) + 1e-12
    root = _secant(shooter.miss, lam1, x1, 0.1 * tol ** 2)
    if root is not None:
        out, rec = shooter.run(root)
        res = end_residual(out[3], out[4], out[2], pd.length)
        if res <= tol:
            best = (res, root, out, rec)
    if best is None:
        a, b = bracket(shooter.miss, lam1, 1e-6 * abs(lam1) + 1e-12)
        lam1 = brentq(shooter.miss, a, b, xtol=1e-15 * max(1.0, abs(a)), rtol=1e-15,
                      maxiter=300) if a != b else a
        # choose whichever bracket end leaves the smaller residual
        for cand in (lam1, a, b):
            out, rec = shooter.run(cand)
            res = end_residual(out[3], out[4], out[2], pd.length)
            if best is None or res < best[0]:
                best = (res, cand, out, rec)
    shots += shooter.shots
    res, lam1, out, rec = best
    s_end, sd_end = out[3], out[4]
    if res > tol:
        raise PmpFailure(
            f'shooting at eps^2 = {eps2:.3g} converged to a jump of the miss function: '
            f'the motion ends {s_end - pd.length:+.3g} from the end of the path with speed '
            f'{sd_end:.3g} (tolerance {tol:.1g} of the path length)')
    t, y, dy, u, arc, H = recorded(out, rec)
    return PmpSolution(motion=shot_motion(pd, eps2, t, y, dy, u, arc, H), lam1=lam1, lam2=lam2,
                       residual=res, max_abs_H=float(np.max(np.abs(H))), shots=shots)


def _secant(f, x0, x1, ftol, max_iter=8):
    """A root of f by secant steps from x0, x1 (|f| < ftol), or None."""
    f0, f1 = f(x0), f(x1)
    for _ in range(max_iter):
        if abs(f1) < ftol:
            return x1
        if f1 == f0:
            return None
        x0, f0, x1 = x1, f1, x1 - f1 * (x1 - x0) / (f1 - f0)
        f1 = f(x1)
    return x1 if abs(f1) < ftol else None


def continuation(pd, eps2, t_ref, n_steps, deadline, tol, factor=0.2):
    """The paper's continuation: solve eps^2 = 1, then smaller eps^2, each seeding the next."""
    eps2_start = max(1.0, eps2)
    sequence = [eps2_start]
    while sequence[-1] * factor > eps2:
        sequence.append(sequence[-1] * factor)
    if sequence[-1] != eps2:
        sequence.append(eps2)
    lam1, t_f, steps = None, max(t_ref, free_time_guess(pd, eps2_start)), []
    for i, e2 in enumerate(sequence):
        try:
            sol = shoot(pd, e2, t_f, n_steps, deadline, tol, lam1)
        except PmpFailure as exc:
            raise PmpFailure(f'from eps^2 = {eps2_start:g}, failed at eps^2 = {e2:.3g}: '
                             f'{exc}') from None
        if i + 1 < len(sequence):
            # lam1 scales roughly like sqrt(eps) for a free (unconstrained) motion
            ratio = (sequence[i + 1] / e2) ** 0.25
            lam1, t_f = sol.lam1 * ratio, sol.duration
        steps.append((e2, sol.duration, sol.shots))
    sol.continuation = steps
    sol.shots = sum(s[2] for s in steps)
    sol.method = 'continuation'
    return sol
