"""
Velocity boundary arcs joined phase by phase, each phase by single shooting.

The velocity limit |q'_i| sd <= v_i is a first-order state constraint. With H strictly
convex in u, H continuity at an entry forces a tangential entry (continuous control),
and the costates jump there by a free multiplier eta >= 0 along grad(sd - V(s)) =
(-V', 1). So the motion is built phase by phase, each with one unknown: lam1(0) for the
first, eta for each boundary arc (see solve).
"""

import numpy as np
from scipy.optimize import brentq

from . import kernel as K
from .common import (PmpFailure, PmpSolution, boundary, bracket, end_miss, end_residual,
                     free_time_guess, initial_costate, integrate, join, pd_dq, shot_motion)


def solve(pd, eps2, t_ref, n_steps=2000, deadline=None, tol=1e-6, max_arcs=8):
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
    s_f = pd.length
    lam2_0, _, _ = initial_costate(pd, eps2)
    t_guess = max(t_ref, free_time_guess(pd, eps2))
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
            return integrate(pd, eps2, s_f, z, dt, max_steps, deadline, record, vst)

        def miss(p):
            return end_miss(run(p)[0], s_f, f'phase {phase}')

        if phase == 0:
            a, b = bracket(miss, guess, scale)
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
        res = end_residual(s_end, sd_end, t_end, s_f)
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
        sd_k, dV = boundary(pd, i, s_k)
        start = (s_k, sd_k, y[k, 2], y[k, 3], i, dV)
    else:
        raise PmpFailure(f'more than {max_arcs} velocity boundary arcs')
    motion = shot_motion(pd, eps2, *join(parts))
    return PmpSolution(motion=motion, lam1=float(parts[0][1][0, 2]), lam2=lam2_0,
                       residual=res,
                       max_abs_H=float(np.max(np.abs(motion.H))), shots=shots,
                       method=f'velocity-arc shooting ({len(parts)} phases)')
