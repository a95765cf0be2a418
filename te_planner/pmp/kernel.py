"""
Compiled inner loop of the PMP shooting method (numba).

State y = (s, sd, lam1, lam2, E) with time as the independent variable:

    s'    = sd
    sd'   = u
    lam1' = -dH/ds
    lam2' = -dH/dsd
    E'    = tau^T tau

    H = 1 + eps2 |tau|^2 + lam1 sd + lam2 u (+ bound multipliers),
    tau = m(s) u + b(s) sd^2 + g(s).

The control is the minimiser of H clipped to the torque bounds
[u_lo(s, sd), u_hi(s, sd)]; on a bound arc u = u_bound(s, sd) and the costate
equations take the total derivative of H with u_bound substituted (this is
what the multiplier terms add). m, b, g come from the per-segment cubic splines
of :class:`te_planner.path_dynamics.PathDynamics` (coef (N, 4, 5n): m, b, g, and
dq = q'(s), ddq = q''(s) for the velocity limits).

Velocity limits |dq_i| sd <= v_i (a first-order state constraint) enter through
vst = [v_1..v_n, b, mode]: with mode DETECT a shot stops with VEL_CROSSED when it
crosses a limit; with b >= 0 the shot starts on joint b's boundary sd = V_b(s) =
v_b / |dq_b(s)| and rides it (u = dV_b/ds sd, with the same costate terms as a
torque bound) until the interior control drops below the boundary one (with mode
FORCE: to its end).
te_planner.pmp strings such arcs together (tangential entries, a costate
jump at each entry).

Everything here is called from the other modules of te_planner.pmp; nothing here
allocates per step. The batches (segments: the segments of one residual; record_segments:
the same recorded; dense: the sample times of a motion) run in parallel over numba's
threads (one per core by default, NUMBA_NUM_THREADS), each item exactly as it would run
alone. Division follows numpy (error_model='numpy': inf or nan, no exception): every
caller checks its results for finite values.
"""

import numpy as np
from numba import njit, prange

# arc codes
INTERIOR = 0
UPPER = 1
LOWER = -1
INADMISSIBLE = 9

NSUB = 32          # sub-steps of a step in which the control law switches
STEP_TOL = 1e-7    # local error indicator bound of a step (relative), see shoot
CROSS_TOL = 1e-6   # the same for a step that ends past its target or at rest
DENSE_SUB = 4      # sub-steps of a node interval when a sample is integrated inside it

VELOCITY = 2       # arc code: on a velocity boundary
BRIDGE = 3         # arc code: on the singular slope through a singular point (sdd constant)
ON_BRIDGE = -2     # the bjoint (see dense) of a node that starts an interval on it
FORCED_HI = -3     # the bjoint of a node of a segment forced onto the upper torque bound
FORCED_LO = -4     # and onto the lower one (FORCE_HI, FORCE_LO)
RIDE_SLACK = 1e-6  # a forced ride may pass a torque limit by this (relative to its sdd)

# vst[n + 1], the mode of a shot, a sum of flags: DETECT stops it where it crosses a
# velocity limit (VEL_CROSSED); FORCE keeps it on the boundary it starts on (vst[n])
# whatever the interior control, while the torque limits allow (multiple shooting sets the
# exit); SOFT, for the iterates of multiple shooting, goes on where the state is not
# admissible (above the maximum velocity curve, u the middle of the empty bounds, or on a
# forced boundary beyond a torque limit) instead of stopping, so that every segment has
# an end (a converged solution is checked without it)
DETECT = 1
FORCE = 2
SOFT = 4
# FORCE_HI, FORCE_LO keep a shot on the upper (lower) torque bound of sdd whatever the
# interior control (multiple shooting inside the torque-limit arcs of its seed: there the
# state does not depend on the costates, and the arc's exit is the next segment's)
FORCE_HI = 8
FORCE_LO = 16

# shot status codes
STOPPED = 0        # sd came back to 0 at s_end <= s_f
PASSED_END = 1     # reached s_f with sd_end > 0
ABOVE_MVC = 2      # left the admissible region (no control satisfies the torque limits)
OUT_OF_STEPS = 3   # still moving after max_steps
BAD_START = 4      # the optimal control at rest does not move forward
VEL_CROSSED = 5    # crossed a joint velocity limit (vst mode 1)


@njit(cache=True, error_model='numpy', inline='always')
def locate(grid, s, k, kmax):
    """Interval index of s on grid (at most kmax), searching from the hint k."""
    last = min(grid.shape[0] - 2, kmax)
    if s <= grid[0]:
        return 0
    if s >= grid[last + 1]:
        return last
    while k < last and s >= grid[k + 1]:
        k += 1
    while k > 0 and s < grid[k]:
        k -= 1
    return k


@njit(cache=True, error_model='numpy')
def velocity_margin(grid, coef, vst, s, sd, k):
    """max_i sd |dq_i(s)| / v_i - 1 (> 0: above a velocity limit)."""
    n = coef.shape[2] // 5
    k = locate(grid, s, k, grid.shape[0] - 2)
    d = s - grid[k]
    worst = -np.inf
    for i in range(n):
        if np.isfinite(vst[i]):
            worst = max(worst, sd * abs(_column(coef, k, 3 * n + i, d)) / vst[i] - 1.0)
    return worst


@njit(cache=True, error_model='numpy')
def boundary(grid, coef, vst, j, s):
    """Joint j's velocity boundary V_j(s) = v_j / |dq_j(s)| and dV_j/ds at s."""
    n = coef.shape[2] // 5
    k = _interval(grid, s)
    d = s - grid[k]
    dq = _column(coef, k, 3 * n + j, d)
    return vst[j] / abs(dq), _boundary_slope(vst[j], dq, _column(coef, k, 4 * n + j, d))


@njit(cache=True, error_model='numpy', inline='always')
def _boundary_slope(v, dq, ddq):
    """dV/ds of a velocity boundary V = v / |dq|: -v sign(dq) ddq / dq^2."""
    sg = 1.0 if dq > 0.0 else -1.0
    return -v * sg * ddq / (dq * dq)


@njit(cache=True, error_model='numpy', inline='always')
def _interval(grid, s):
    """The grid interval holding s, as PathDynamics.interval finds it."""
    return min(max(np.searchsorted(grid, s, side='right') - 1, 0), grid.shape[0] - 2)


@njit(cache=True, error_model='numpy', inline='always')
def _column(coef, k, c, d):
    return coef[k, 0, c] + d * (coef[k, 1, c] + d * (coef[k, 2, c] + d * coef[k, 3, c]))


@njit(cache=True, error_model='numpy', inline='always')
def control(grid, coef, tau_lo, tau_hi, vst, eps2, s, sd, lam2, k, kmax, val, der, tau):
    """
    Optimal control at (s, sd, lam2); fills val/der ([m, b, g] and s-derivatives), tau.

    Returns (u, arc, j, k): arc INTERIOR/UPPER/LOWER/INADMISSIBLE, j the joint
    whose limit bounds u (-1 when interior), k the interval index. kmax caps the
    interval, so that a step ending on a waypoint uses the polynomial before it.
    """
    n = tau_lo.shape[0]
    k = locate(grid, s, k, kmax)
    d = s - grid[k]
    bj = int(vst[n])
    ncol = 5 * n if bj >= 0 else 3 * n
    for c in range(ncol):
        c0 = coef[k, 0, c]
        c1 = coef[k, 1, c]
        c2 = coef[k, 2, c]
        c3 = coef[k, 3, c]
        val[c] = c0 + d * (c1 + d * (c2 + d * c3))
        der[c] = c1 + d * (2.0 * c2 + 3.0 * d * c3)
    x = sd * sd
    mm = 0.0
    mr = 0.0
    mscale = 0.0
    for i in range(n):
        mm += val[i] * val[i]
        mr += val[i] * (val[n + i] * x + val[2 * n + i])
        mscale = max(mscale, abs(val[i]))
    u_int = -(lam2 + 2.0 * eps2 * mr) / (2.0 * eps2 * mm)
    lo = -np.inf
    hi = np.inf
    j_lo = -1
    j_hi = -1
    tiny = 1e-12 * mscale
    for i in range(n):
        mi = val[i]
        if abs(mi) <= tiny:
            continue  # zero-inertia point: this joint bounds sd, not sdd
        rest = val[n + i] * x + val[2 * n + i]
        r_hi = (tau_hi[i] - rest) / mi
        r_lo = (tau_lo[i] - rest) / mi
        if mi < 0.0:
            r_hi, r_lo = r_lo, r_hi
        if r_hi < hi:
            hi = r_hi
            j_hi = i
        if r_lo > lo:
            lo = r_lo
            j_lo = i
    mode = int(vst[n + 1])
    if bj >= 0:
        # riding joint bj's velocity boundary: u = dV/ds sd, while the interior
        # control would go faster (its multiplier -(dL/du + lam2) >= 0)
        ub = _boundary_slope(vst[bj], val[3 * n + bj], val[4 * n + bj]) * sd
        # a ridden boundary that exits onto a torque limit meets it at the exit, up to the
        # junction residual: riding it there is not leaving the limits
        slack = RIDE_SLACK * (abs(ub) + 1.0) if mode & FORCE else 0.0
        if (u_int >= ub or mode & FORCE) and ((lo - slack <= ub <= hi + slack)
                                              or mode & FORCE and mode & SOFT):
            for i in range(n):
                tau[i] = val[i] * ub + val[n + i] * x + val[2 * n + i]
            return ub, VELOCITY, n + bj, k
    if lo > hi:
        u = 0.5 * (lo + hi)
        arc = INADMISSIBLE
        j = -1
    elif mode & FORCE_HI:
        u = hi
        arc = UPPER
        j = j_hi
    elif mode & FORCE_LO:
        u = lo
        arc = LOWER
        j = j_lo
    elif u_int > hi:
        u = hi
        arc = UPPER
        j = j_hi
    elif u_int < lo:
        u = lo
        arc = LOWER
        j = j_lo
    else:
        u = u_int
        arc = INTERIOR
        j = -1
    for i in range(n):
        tau[i] = val[i] * u + val[n + i] * x + val[2 * n + i]
    return u, arc, j, k


@njit(cache=True, error_model='numpy')
def rhs(grid, coef, tau_lo, tau_hi, vst, eps2, y, k, kmax, val, der, tau, dy):
    """Fills dy = dy/dt at y; returns (u, arc, H, k, j), j the joint on its limit or -1."""
    n = tau_lo.shape[0]
    s = y[0]
    sd = y[1]
    lam1 = y[2]
    lam2 = y[3]
    u, arc, j, k = control(grid, coef, tau_lo, tau_hi, vst, eps2, s, sd, lam2, k, kmax, val, der,
                           tau)
    x = sd * sd
    dL_ds = 0.0
    dL_dsd = 0.0
    dL_du = 0.0
    tt = 0.0
    for i in range(n):
        ti = tau[i]
        tt += ti * ti
        dL_ds += ti * (der[i] * u + der[n + i] * x + der[2 * n + i])
        dL_dsd += ti * 2.0 * val[n + i] * sd
        dL_du += ti * val[i]
    dL_ds *= 2.0 * eps2
    dL_dsd *= 2.0 * eps2
    dL_du *= 2.0 * eps2
    if arc == UPPER or arc == LOWER:
        # u = (tau_lim_j - b_j sd^2 - g_j) / m_j: chain rule through the bound
        mj = val[j]
        dub_ds = -(der[n + j] * x + der[2 * n + j] + u * der[j]) / mj
        dub_dsd = -2.0 * val[n + j] * sd / mj
        w = dL_du + lam2
        dL_ds += w * dub_ds
        dL_dsd += w * dub_dsd
    elif arc == VELOCITY:
        # u = dV/ds sd with V = v / |dq|: dV/ds = -v sg ddq / dq^2,
        # d2V/ds2 = -v sg (dddq dq - 2 ddq^2) / dq^3
        i = j - n
        dq = val[3 * n + i]
        ddq = val[4 * n + i]
        dddq = der[4 * n + i]
        sg = 1.0 if dq > 0.0 else -1.0
        dV = _boundary_slope(vst[i], dq, ddq)
        ddV = -vst[i] * sg * (dddq * dq - 2.0 * ddq * ddq) / (dq * dq * dq)
        w = dL_du + lam2
        dL_ds += w * ddV * sd
        dL_dsd += w * dV
    dy[0] = sd
    dy[1] = u
    dy[2] = -dL_ds
    dy[3] = -dL_dsd - lam1
    dy[4] = tt
    H = 1.0 + eps2 * tt + lam1 * sd + lam2 * u
    return u, arc, H, k, j


# the right-hand side compiled into each RK4 stage, and the control law into rhs (numba's
# inline='always'): calls between compiled functions pass a dozen arrays each, which cost
# about a fifth of a shot's time (a Jacobian's shots 18 -> 14 us each on a Panda path, the
# same results); inlining rhs everywhere took the first compile from 18 s to 2 minutes
_rhs_inline = njit(cache=True, error_model='numpy', inline='always')(rhs.py_func)


@njit(cache=True, error_model='numpy')
def _rk4(grid, coef, tau_lo, tau_hi, vst, eps2, y, h, k, kmax, val, der, tau, k1, k2, k3, k4, tmp,
         out):
    """
    One RK4 step of length h from y (k1 = f(y) given); result in out.

    The three stages are one loop around one inlined rhs: written out, each of its three
    copies of rhs (and of the control law inside it) took numba seconds to compile.
    """
    m = y.shape[0]
    for stage in range(3):
        if stage == 0:
            c, src, dst = 0.5 * h, k1, k2
        elif stage == 1:
            c, src, dst = 0.5 * h, k2, k3
        else:
            c, src, dst = h, k3, k4
        for i in range(m):
            tmp[i] = y[i] + c * src[i]
        _, _, _, k, _ = _rhs_inline(grid, coef, tau_lo, tau_hi, vst, eps2, tmp, k, kmax, val,
                                    der, tau, dst)
    for i in range(m):
        out[i] = y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return k


@njit(cache=True, error_model='numpy')
def _step_to(grid, coef, tlo, thi, vst, eps2, y, hs, s_full, target, kk, kmax, val, der, tau,
             k1, k2, k3, k4, tmp, out):
    """
    The RK4 step from y (k1 = f(y)) that ends on s = target, a step of hs having ended at
    s_full beyond it: Newton on the step length; the end state in out. Stops early where
    the motion comes to rest first (out[1] <= 0). Returns (step length, interval hint).
    """
    h = hs * (target - y[0]) / max(s_full - y[0], 1e-300)
    for _ in range(8):
        kk = _rk4(grid, coef, tlo, thi, vst, eps2, y, h, kk, kmax, val, der, tau, k1, k2, k3,
                  k4, tmp, out)
        if out[1] <= 0.0:
            break
        dh = (target - out[0]) / out[1]
        h += dh
        if abs(dh) <= 1e-15 * hs:
            break
    return h, kk


@njit(cache=True, error_model='numpy')
def _substeps_to(grid, coef, tlo, thi, vst, eps2, y, h, target, kk, kmax, val, der, tau, k1,
                 k2, k3, k4, tmp, ys, yq, out):
    """
    The partial step from y to s = target, of about h, in sub-steps of h / NSUB, the last one
    by Newton onto target (_step_to): for a step to the end of a shot in which the control
    law switches (one RK4 step across the switch errs by the step's length times the jump
    of the control). The end state in out; returns (length, interval hint, ok): not ok
    (out unchanged) where the sub-steps come to rest first.
    """
    for i in range(5):
        ys[i] = y[i]
    hsub = h / NSUB
    done = 0.0
    for _ in range(2 * NSUB):
        _, _, _, kk, _ = rhs(grid, coef, tlo, thi, vst, eps2, ys, kk, kmax, val, der, tau, k1)
        kk = _rk4(grid, coef, tlo, thi, vst, eps2, ys, hsub, kk, kmax, val, der, tau, k1, k2,
                  k3, k4, tmp, yq)
        if yq[1] <= 0.0:
            return h, kk, False
        if yq[0] >= target:
            break
        for i in range(5):
            ys[i] = yq[i]
        done += hsub
    if yq[0] < target:
        return h, kk, False
    # k1 = f(ys) from the loop's last rhs
    hl, kk = _step_to(grid, coef, tlo, thi, vst, eps2, ys, hsub, yq[0], target, kk, kmax, val,
                      der, tau, k1, k2, k3, k4, tmp, yq)
    if yq[1] <= 0.0:
        return h, kk, False
    for i in range(5):
        out[i] = yq[i]
    return done + hl, kk, True


@njit(cache=True, error_model='numpy')
def shoot(grid, coef, tau_lo, tau_hi, vst, eps2, s_f, breaks, s0, sd0, lam1_0, lam2_0, dt,
          max_steps, record, rec_t, rec_y, rec_dy, rec_u, rec_arc, rec_H):
    """
    Integrate from (s0, sd0) with costates (lam1_0, lam2_0) until s_f.

    From rest (sd0 = 0) the first control must move forward (else BAD_START).

    breaks: increasing s values inside (0, s_f) where the path dynamics are only
    C0 in s (the waypoints); a step that would cross one is cut there, so RK4
    keeps its order.

    Steps are dt, or shorter where the local error indicator asks (STEP_TOL). Stops
    when sd returns to 0, when s reaches s_f, when the state leaves the admissible
    region, or after max_steps steps. With record, fills the
    rec_* arrays (length >= max_steps + 2) at every node, the end point last.

    Returns (status, n_nodes, t_end, s_end, sd_end, u_end, E, max|H|, lam1_end,
    lam2_end).
    """
    tlo, thi = tau_lo, tau_hi  # short names for the many calls below
    n = tau_lo.shape[0]
    vst = vst.copy()          # the boundary joint is cleared when the shot leaves it
    mode = int(vst[n + 1])
    detect = (mode & DETECT) != 0
    soft = (mode & SOFT) != 0
    val = np.empty(5 * n)
    der = np.empty(5 * n)
    tau = np.empty(n)
    y = np.zeros(5)
    y[0] = s0
    y[1] = sd0
    y[2] = lam1_0
    y[3] = lam2_0
    k1 = np.empty(5)
    k2 = np.empty(5)
    k3 = np.empty(5)
    k4 = np.empty(5)
    tmp = np.empty(5)
    yn = np.empty(5)
    ye = np.empty(5)
    ys = np.empty(5)
    yq = np.empty(5)
    sk1 = np.empty(5)
    kk = 0
    KMAX = grid.shape[0] - 2
    t = 0.0
    u, arc, H, kk, jj = rhs(grid, coef, tlo, thi, vst, eps2, y, kk, KMAX, val, der, tau, k1)
    hmax = abs(H)
    nodes = 0
    if record:
        _store(rec_t, rec_y, rec_dy, rec_u, rec_arc, rec_H, nodes, t, y, k1, u, arc, H)
    nodes += 1
    if (sd0 <= 0.0 and u <= 0.0) or (arc == INADMISSIBLE and not soft):
        return BAD_START, nodes, t, y[0], y[1], u, y[4], hmax, y[2], y[3]
    n_breaks = breaks.shape[0]
    nb = np.searchsorted(breaks, s0, side='right')
    break_idx = np.searchsorted(grid, breaks)
    # step size control: hs <= dt, cut where the local error indicator of the step, the
    # difference between RK4's last stage and the derivative at the step's end (h / 6 |k4 -
    # f(y_n+1)|, third order in h: it overestimates RK4's own error), exceeds STEP_TOL of the
    # state; where the costate dynamics are fast (low inertia along the path) a fixed step
    # would not resolve them
    hs = dt
    hmin = dt / 4096.0
    k5 = np.empty(5)
    atol = np.empty(4)
    atol[0] = 1e-9 * max(abs(s_f), 1e-300)
    atol[1] = atol[0] / dt
    atol[2] = 1e-9 * (abs(lam1_0) + abs(lam2_0) / dt) + 1e-300
    atol[3] = 1e-9 * (abs(lam2_0) + abs(lam1_0) * dt) + 1e-300
    for step in range(max_steps):
        err = 0.0
        fresh = False        # u5, arc5, H5, j5, k5: the right-hand side at yn
        while True:
            kk = _rk4(grid, coef, tlo, thi, vst, eps2, y, hs, kk, KMAX, val, der, tau,
                      k1, k2, k3, k4, tmp, yn)
            # a step that ends past s_f or at sd <= 0 is cut below (at s_f, at rest): its
            # error is checked too, against CROSS_TOL, or a short shot in fast dynamics takes
            # one wild step (against STEP_TOL the residual of multiple shooting would jump
            # where a perturbation flips a last step between accepted and cut)
            u5, arc5, H5, kk, j5 = rhs(grid, coef, tlo, thi, vst, eps2, yn, kk, KMAX, val, der,
                                       tau, k5)
            fresh = yn[1] > 0.0 and yn[0] < s_f
            if hs <= hmin:
                break
            err = 0.0
            for i in range(4):
                err = max(err, abs(hs / 6.0 * (k4[i] - k5[i])) / (abs(y[i]) + abs(yn[i])
                                                                   + atol[i]))
            if not err > (STEP_TOL if fresh else CROSS_TOL):
                break
            hs = max(hmin, hs * max(0.2, 0.9 * (STEP_TOL / err) ** (1.0 / 3.0)))
        status = -1
        h = hs
        if nb < n_breaks and yn[0] > breaks[nb] and yn[1] > 0.0 and yn[0] < s_f:
            # cut the step at the waypoint: Newton on the sub-step length
            target = breaks[nb]
            kb = break_idx[nb] - 1  # the interval that ends on the waypoint
            h, kk = _step_to(grid, coef, tlo, thi, vst, eps2, y, hs, yn[0], target, kk, kb,
                             val, der, tau, k1, k2, k3, k4, tmp, yn)
            nb += 1
            fresh = False
            if yn[1] <= 0.0:  # stopped before the waypoint: redo the full step below
                h = hs
                kk = _rk4(grid, coef, tlo, thi, vst, eps2, y, hs, kk, KMAX, val, der, tau,
                          k1, k2, k3, k4, tmp, yn)
                nb -= 1
        elif yn[1] > 0.0 and yn[0] < s_f:
            # the control law switches inside the step (interior <-> bound, or another
            # joint's limit becomes the binding one): the right-hand side is only C0 or
            # even C-1 there, so redo the step in NSUB sub-steps to keep the error small
            if arc5 != arc or j5 != jj:
                fresh = False
                hsub = hs / NSUB
                for i in range(5):
                    ys[i] = y[i]
                for _ in range(NSUB):
                    _, _, _, kk, _ = rhs(grid, coef, tlo, thi, vst, eps2, ys, kk, KMAX, val,
                                         der, tau, sk1)
                    kk = _rk4(grid, coef, tlo, thi, vst, eps2, ys, hsub, kk, KMAX, val, der,
                              tau, sk1, k2, k3, k4, tmp, yn)
                    for i in range(5):
                        ys[i] = yn[i]
        stop = yn[1] <= 0.0 and yn[0] <= s_f
        if yn[0] >= s_f:
            # s crosses s_f inside the step
            h, kk = _step_to(grid, coef, tlo, thi, vst, eps2, y, hs, yn[0], s_f, kk, KMAX,
                             val, der, tau, k1, k2, k3, k4, tmp, ye)
            if ye[1] > 0.0:
                _, arc_e, _, kk, j_e = rhs(grid, coef, tlo, thi, vst, eps2, ye, kk, KMAX, val,
                                           der, tau, k5)
                if arc_e != arc or j_e != jj:
                    # the law switches inside this last step: in sub-steps, as a full step
                    # with a switch is redone (k1 = f(y) is recomputed: sk1 is the scratch)
                    h2, kk, ok = _substeps_to(grid, coef, tlo, thi, vst, eps2, y, h, s_f, kk,
                                              KMAX, val, der, tau, sk1, k2, k3, k4, tmp, ys,
                                              yq, ye)
                    if ok:
                        h = h2
            status = PASSED_END
            stop = ye[1] <= 0.0       # it stops first, before s_f or just past it
        if stop:
            # sd crosses zero inside the step: Newton on the sub-step length
            h = hs * y[1] / max(y[1] - yn[1], 1e-300)
            for _ in range(8):
                kk = _rk4(grid, coef, tlo, thi, vst, eps2, y, h, kk, KMAX, val, der, tau,
                          k1, k2, k3, k4, tmp, ye)
                uu, _, _, kk, _ = rhs(grid, coef, tlo, thi, vst, eps2, ye, kk, KMAX, val, der,
                                      tau, k2)
                if uu >= 0.0:
                    break
                dh = -ye[1] / uu
                h += dh
                if abs(dh) <= 1e-15 * hs:
                    break
            status = STOPPED
        if status >= 0:
            t += h
            for i in range(5):
                y[i] = ye[i]
            if status == STOPPED:
                # the rest point of the last step's polynomial to first order (the Newton
                # iteration above leaves sd at ~1e-10, not 0)
                uu, _, _, kk, _ = rhs(grid, coef, tlo, thi, vst, eps2, y, kk, KMAX, val, der,
                                      tau, k2)
                if uu < 0.0:
                    dt_stop = y[1] / -uu
                    t += dt_stop
                    y[0] += 0.5 * y[1] * dt_stop
                    for i in range(2, 5):
                        y[i] += k2[i] * dt_stop
                y[1] = 0.0
            u, arc, H, kk, jj = rhs(grid, coef, tlo, thi, vst, eps2, y, kk, KMAX, val, der, tau,
                                    k1)
            hmax = max(hmax, abs(H))
            if record:
                _store(rec_t, rec_y, rec_dy, rec_u, rec_arc, rec_H, nodes, t, y, k1, u, arc, H)
            nodes += 1
            return status, nodes, t, y[0], y[1], u, y[4], hmax, y[2], y[3]
        t += h
        for i in range(5):
            y[i] = yn[i]
        hs = min(dt, hs * min(2.0, 0.9 * (STEP_TOL / max(err, 1e-300)) ** (1.0 / 3.0)))
        if fresh:
            for i in range(5):
                k1[i] = k5[i]
            u, arc, H, jj = u5, arc5, H5, j5
        else:
            u, arc, H, kk, jj = rhs(grid, coef, tlo, thi, vst, eps2, y, kk, KMAX, val, der,
                                    tau, k1)
        if record:
            _store(rec_t, rec_y, rec_dy, rec_u, rec_arc, rec_H, nodes, t, y, k1, u, arc, H)
        nodes += 1
        if vst[n] >= 0 and arc != VELOCITY:
            vst[n] = -1.0       # left the velocity boundary
            u, arc, H, kk, jj = rhs(grid, coef, tlo, thi, vst, eps2, y, kk, KMAX, val,
                                    der, tau, k1)
        if detect and vst[n] < 0 and velocity_margin(grid, coef, vst, y[0], y[1], kk) > 0.0:
            return VEL_CROSSED, nodes, t, y[0], y[1], u, y[4], hmax, y[2], y[3]
        if arc == INADMISSIBLE and not soft:
            return ABOVE_MVC, nodes, t, y[0], y[1], u, y[4], hmax, y[2], y[3]
        hmax = max(hmax, abs(H))
    return OUT_OF_STEPS, nodes, t, y[0], y[1], u, y[4], hmax, y[2], y[3]


@njit(cache=True, error_model='numpy')
def _store(rec_t, rec_y, rec_dy, rec_u, rec_arc, rec_H, i, t, y, dy, u, arc, H):
    rec_t[i] = t
    for c in range(5):
        rec_y[i, c] = y[c]
        rec_dy[i, c] = dy[c]
    rec_u[i] = u
    rec_arc[i] = arc
    rec_H[i] = H


DENSE_CHUNKS = 64    # dense: runs of samples evaluated in parallel


@njit(cache=True, error_model='numpy', parallel=True)
def dense(grid, coef, tau_lo, tau_hi, vst, eps2, t_nodes, y_nodes, bjoint, t_out, s_out, sd_out,
          u_out):
    """
    States of a recorded shot at the times t_out (increasing): (s, sd, u) into s_out,
    sd_out, u_out; DENSE_CHUNKS runs of them in parallel (numba prange), each sample's
    state the same as evaluated alone (_dense_run).
    """
    m = t_out.shape[0]
    runs = min(m, DENSE_CHUNKS)
    for r in prange(runs):
        _dense_run(grid, coef, tau_lo, tau_hi, vst, eps2, t_nodes, y_nodes, bjoint, t_out,
                   s_out, sd_out, u_out, r * m // runs, (r + 1) * m // runs)


@njit(cache=True, error_model='numpy')
def _dense_run(grid, coef, tau_lo, tau_hi, vst, eps2, t_nodes, y_nodes, bjoint, t_out, s_out,
               sd_out, u_out, first, end):
    """
    dense for the samples first..end-1 of t_out.

    Each is integrated from the node before it, with the control law of that node's arc
    (bjoint: the velocity boundary it rides, -1: none), as the shot itself was: RK4
    steps of a DENSE_SUB-th of the node interval, or an NSUB-th where the law switches
    inside it (the law differs at its two nodes). Where two nodes share a time (a junction of shot
    pieces) the later one is used. A time at or after the last node gives that node. An
    interval with the same ridden boundary at both nodes is on it throughout (mode FORCE),
    one with FORCED_HI (FORCED_LO) at both on that torque bound (FORCE_HI, FORCE_LO); one
    whose first node's bjoint is ON_BRIDGE is on a singular slope (constant sdd).
    """
    n = tau_lo.shape[0]
    vst = vst.copy()
    val = np.empty(5 * n)
    der = np.empty(5 * n)
    tau = np.empty(n)
    y = np.empty(5)
    yn = np.empty(5)
    k1 = np.empty(5)
    k2 = np.empty(5)
    k3 = np.empty(5)
    k4 = np.empty(5)
    tmp = np.empty(5)
    K = t_nodes.shape[0]
    KMAX = grid.shape[0] - 2
    mode0 = vst[n + 1]
    node = 0
    kk = 0
    for i in range(first, end):
        t = t_out[i]
        while node < K - 2 and t_nodes[node + 1] <= t:
            node += 1
        last = t >= t_nodes[K - 1]
        base = K - 1 if last else node
        if not last and bjoint[node] == ON_BRIDGE:
            # the singular slope: sdd constant, the one between the interval's two nodes
            span = t - t_nodes[node]
            width = t_nodes[node + 1] - t_nodes[node]
            u = (y_nodes[node + 1, 1] - y_nodes[node, 1]) / width if width > 0.0 else 0.0
            s_out[i] = y_nodes[node, 0] + span * (y_nodes[node, 1] + 0.5 * u * span)
            sd_out[i] = max(y_nodes[node, 1] + u * span, 0.0)
            u_out[i] = u
            continue
        vst[n] = bjoint[base]
        # an interval that is on one ridden boundary at both its nodes rides it throughout,
        # as the shot did (FORCE: also where the boundary's control is at a torque limit,
        # as where the motion enters the boundary from that limit or exits onto it)
        vst[n + 1] = mode0
        if not last and bjoint[node] >= 0 and bjoint[node + 1] == bjoint[node]:
            vst[n + 1] = float(int(mode0) | FORCE)
        elif not last and bjoint[node] == FORCED_HI and bjoint[node + 1] == FORCED_HI:
            vst[n + 1] = float(int(mode0) | FORCE_HI)
        elif not last and bjoint[node] == FORCED_LO and bjoint[node + 1] == FORCED_LO:
            vst[n + 1] = float(int(mode0) | FORCE_LO)
        for c in range(5):
            y[c] = y_nodes[base, c]
        span = 0.0 if last else t - t_nodes[node]
        kmax = KMAX
        if span > 0.0:
            # the polynomial of the interval before the next node (a step may end on a
            # waypoint, where the derivatives of the path dynamics jump)
            kmax = min(max(np.searchsorted(grid, y_nodes[node + 1, 0]) - 1, 0), KMAX)
            _, arc0, _, kk, j0 = rhs(grid, coef, tau_lo, tau_hi, vst, eps2, y_nodes[node + 1],
                                     kk, kmax, val, der, tau, k1)
            u, arc, _, kk, j = rhs(grid, coef, tau_lo, tau_hi, vst, eps2, y, kk, kmax, val, der,
                                   tau, k1)
            # sub-steps of a quarter of the node interval (NSUB where the law switches): the
            # partial steps' error, which the sample's control law does not share, is then
            # 4^4 times below the step's own
            h = (t_nodes[node + 1] - t_nodes[node]) / DENSE_SUB
            if arc0 != arc or j0 != j:
                h = (t_nodes[node + 1] - t_nodes[node]) / NSUB
            while span > 0.0:
                step = min(h, span)
                kk = _rk4(grid, coef, tau_lo, tau_hi, vst, eps2, y, step, kk, kmax, val, der,
                          tau, k1, k2, k3, k4, tmp, yn)
                for c in range(5):
                    y[c] = yn[c]
                span -= step
                if span <= 1e-15 * h:
                    break
                _, _, _, kk, _ = rhs(grid, coef, tau_lo, tau_hi, vst, eps2, y, kk, kmax, val,
                                     der, tau, k1)
        u, _, _, kk, _ = rhs(grid, coef, tau_lo, tau_hi, vst, eps2, y, kk, kmax, val, der, tau,
                             k1)
        s_out[i] = y[0]
        sd_out[i] = max(y[1], 0.0)
        u_out[i] = u


# segment kinds of multiple shooting (see segments)
SEG_REST = 0       # from rest at s = 0, lam1 given, lam2 from H = 0 (given)
SEG_FIXED = 1      # from (s0, sd = a)
SEG_ENTRY = 2      # from joint j's velocity boundary at s0 = a (sd = V_j), riding it
SEG_BOUNDARY = 3   # from joint j's velocity boundary at a fixed s0, riding it
SEG_EXIT = 4       # from joint j's velocity boundary at s0 = a, leaving it (interior law)
SEG_TORQUE_HI = 5  # as SEG_FIXED, forced onto the upper torque bound (FORCE_HI)
SEG_TORQUE_LO = 6  # the same on the lower one


@njit(cache=True, error_model='numpy')
def start_lam1(grid, coef, tau_lo, tau_hi, vst, eps2, s0, sd0, lam2, joint):
    """
    lam1 at (s0, sd0 > 0) with lam2 from H = 0, with the control the law gives there
    (riding joint's velocity boundary if joint >= 0, as vst's mode says).
    """
    n = tau_lo.shape[0]
    v = vst.copy()
    v[n] = float(joint)
    val = np.empty(5 * n)
    der = np.empty(5 * n)
    tau = np.empty(n)
    k = locate(grid, s0, 0, grid.shape[0] - 2)
    u, _, _, _ = control(grid, coef, tau_lo, tau_hi, v, eps2, s0, sd0, lam2, k,
                         grid.shape[0] - 2, val, der, tau)
    tt = 0.0
    for i in range(n):
        tt += tau[i] * tau[i]
    return -(1.0 + eps2 * tt + lam2 * u) / sd0


@njit(cache=True, error_model='numpy')
def segment_start(grid, coef, tau_lo, tau_hi, vst, eps2, kind, joint, s0, a, lam2, lam1, soft):
    """
    The start of a multiple-shooting segment (kind SEG_*): its vst (boundary joint and
    mode: FORCE on a ridden boundary, SOFT if soft) and (s, sd, lam1, lam2), lam1 from
    H = 0 except at rest.
    """
    n = tau_lo.shape[0]
    v = vst.copy()
    riding = kind == SEG_ENTRY or kind == SEG_BOUNDARY
    v[n] = float(joint) if riding else -1.0
    v[n + 1] = ((FORCE if riding else 0) + (SOFT if soft else 0)
                + (FORCE_HI if kind == SEG_TORQUE_HI else 0)
                + (FORCE_LO if kind == SEG_TORQUE_LO else 0))
    if kind == SEG_REST:
        return v, 0.0, 0.0, lam1, lam2
    ss = a if kind == SEG_ENTRY or kind == SEG_EXIT else s0
    if kind == SEG_FIXED or kind == SEG_TORQUE_HI or kind == SEG_TORQUE_LO:
        sd = a
    else:
        sd, _ = boundary(grid, coef, vst, joint, ss)
    l1 = start_lam1(grid, coef, tau_lo, tau_hi, v, eps2, ss, sd, lam2, joint if riding else -1)
    return v, ss, sd, l1, lam2


@njit(cache=True, error_model='numpy', parallel=True)
def segments(grid, coef, breaks, rgrid, rcoef, rbreaks, tau_lo, tau_hi, vst, eps2, kind,
             backward, joint, s0, a, lam2, lam1, target, dt, max_steps, soft, out):
    """
    Multiple-shooting segments in one call, in parallel (numba prange, NUMBA_NUM_THREADS
    threads, by default one per core: each row is the one its segment gives alone, for any
    number of threads; test_pmp checks it bit for bit): segment i starts as kind[i] says
    (SEG_*, with costate lam2[i], and lam1 from H = 0 except from rest, where it is
    lam1[i]; on the reversed path where backward[i]) and runs to target[i] (on the
    reversed path: its own s), in mode SOFT if soft. out[i] = (status, s_end, sd_end,
    u_end, lam1_end, lam2_end): the kernel's end state, u and lam2 in the forward path's
    convention for backward segments; and where out has a seventh column, the shot's
    node count (record_segments' sizes).
    """
    for i in prange(kind.shape[0]):
        dummy_t = np.empty(1)
        dummy_y = np.empty((1, 5))
        dummy_i = np.empty(1, dtype=np.int64)
        if backward[i]:
            g, c, br = rgrid, rcoef, rbreaks
        else:
            g, c, br = grid, coef, breaks
        v, ss, sd, l1, l2 = segment_start(g, c, tau_lo, tau_hi, vst, eps2, kind[i], joint[i],
                                          s0[i], a[i], lam2[i], lam1[i], soft)
        res = shoot(g, c, tau_lo, tau_hi, v, eps2, target[i], br, ss, sd, l1, l2, dt,
                    max_steps, False, dummy_t, dummy_y, dummy_y, dummy_t, dummy_i, dummy_t)
        status, _, _, s_end, sd_end, u_end, _, _, l1e, l2e = res
        sign = -1.0 if backward[i] else 1.0
        out[i, 0] = status
        out[i, 1] = s_end
        out[i, 2] = sd_end
        out[i, 3] = sign * u_end
        out[i, 4] = l1e
        out[i, 5] = sign * l2e
        if out.shape[1] > 6:
            out[i, 6] = res[1]


@njit(cache=True, error_model='numpy', parallel=True)
def record_segments(grid, coef, breaks, rgrid, rcoef, rbreaks, tau_lo, tau_hi, vst, eps2,
                    kind, backward, joint, s0, a, lam2, lam1, target, dt, nodes, offsets,
                    rec_t, rec_y, rec_dy, rec_u, rec_arc, rec_H, out):
    """
    The segments of segments() (soft = False) shot again, recorded, in parallel: segment
    i's nodes in rows offsets[i]: offsets[i] + out[i, 1] of the rec_* arrays, its shot
    limited to nodes[i] steps (its node count in segments(), so that its offsets[i+1] -
    offsets[i] >= nodes[i] + 2 rows hold it whatever happens: a shot stores at most
    max_steps + 2 nodes). out[i] = (the kernel's 10 results, in the segment's own
    convention, then its start's s and lam2).
    """
    for i in prange(kind.shape[0]):
        if backward[i]:
            g, c, br = rgrid, rcoef, rbreaks
        else:
            g, c, br = grid, coef, breaks
        v, ss, sd, l1, l2 = segment_start(g, c, tau_lo, tau_hi, vst, eps2, kind[i], joint[i],
                                          s0[i], a[i], lam2[i], lam1[i], False)
        o, e = offsets[i], offsets[i + 1]
        res = shoot(g, c, tau_lo, tau_hi, v, eps2, target[i], br, ss, sd, l1, l2, dt,
                    nodes[i], True, rec_t[o:e], rec_y[o:e], rec_dy[o:e], rec_u[o:e],
                    rec_arc[o:e], rec_H[o:e])
        status, n_nodes, t_end, s_end, sd_end, u_end, E, hmax, l1e, l2e = res
        out[i, 0] = status
        out[i, 1] = n_nodes
        out[i, 2] = t_end
        out[i, 3] = s_end
        out[i, 4] = sd_end
        out[i, 5] = u_end
        out[i, 6] = E
        out[i, 7] = hmax
        out[i, 8] = l1e
        out[i, 9] = l2e
        out[i, 10] = ss
        out[i, 11] = l2


@njit(cache=True, error_model='numpy')
def exit_chain(grid, coef, breaks, tau_lo, tau_hi, vst, eps2, joint, s_x, lam2, targets, dt,
               max_steps, soft, out):
    """
    The segment leaving joint's velocity boundary at s_x (SEG_EXIT, costate lam2) to each
    of targets (increasing) in turn, each shot from where the one before ended: out[k] as
    segments' rows (status, s_end, sd_end, u_end, lam1_end, lam2_end). The rows after one
    that does not arrive moving are copies of it.
    """
    dummy_t = np.empty(1)
    dummy_y = np.empty((1, 5))
    dummy_i = np.empty(1, dtype=np.int64)
    v, ss, sd, l1, l2 = segment_start(grid, coef, tau_lo, tau_hi, vst, eps2, SEG_EXIT, joint,
                                      s_x, s_x, lam2, 0.0, soft)
    m = targets.shape[0]
    for k in range(m):
        res = shoot(grid, coef, tau_lo, tau_hi, v, eps2, targets[k], breaks, ss, sd, l1, l2,
                    dt, max_steps, False, dummy_t, dummy_y, dummy_y, dummy_t, dummy_i, dummy_t)
        status, _, _, s_end, sd_end, u_end, _, _, l1e, l2e = res
        out[k, 0] = status
        out[k, 1] = s_end
        out[k, 2] = sd_end
        out[k, 3] = u_end
        out[k, 4] = l1e
        out[k, 5] = l2e
        if status != PASSED_END or not sd_end > 0.0:
            for r in range(k + 1, m):
                for c in range(6):
                    out[r, c] = out[k, c]
            break
        ss, sd, l1, l2 = s_end, sd_end, l1e, l2e


# Scalar forms of the path-dynamics formulas that multiple shooting's residual rows use at
# one arrival (multiple.torque_bounds, interior_control, lam2_of_control): the same
# operations in the same order as the array forms, sums in numpy's order (_np_sum), so
# that the rows, and with them Newton's path, do not change with the form.

@njit(cache=True, error_model='numpy')
def _np_sum(x, lo, hi):
    """x[lo:hi] summed as numpy sums a contiguous row: in order below 8 terms, else with
    8 accumulators (numpy's pairwise_sum, which above 128 terms also halves the row: not
    done here, no arm has that many joints, and a recursive compiled function is not
    cached safely)."""
    m = hi - lo
    if m < 8:
        r = 0.0
        for i in range(lo, hi):
            r += x[i]
        return r
    r0, r1, r2, r3 = x[lo], x[lo + 1], x[lo + 2], x[lo + 3]
    r4, r5, r6, r7 = x[lo + 4], x[lo + 5], x[lo + 6], x[lo + 7]
    i = lo + 8
    end = hi - m % 8
    while i < end:
        r0 += x[i]
        r1 += x[i + 1]
        r2 += x[i + 2]
        r3 += x[i + 3]
        r4 += x[i + 4]
        r5 += x[i + 5]
        r6 += x[i + 6]
        r7 += x[i + 7]
        i += 8
    r = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < hi:
        r += x[i]
        i += 1
    return r


@njit(cache=True, error_model='numpy')
def _mbg(grid, coef, s, val):
    """m, b, g at s into val (3n), as PathDynamics.evaluate."""
    n = coef.shape[2] // 5
    k = _interval(grid, s)
    d = s - grid[k]
    for c in range(3 * n):
        val[c] = _column(coef, k, c, d)


@njit(cache=True, error_model='numpy')
def torque_bounds_at(grid, coef, tau_lo, tau_hi, s, sd):
    """(lowest, highest) sdd the torque limits allow at (s, sd): PathDynamics.u_bounds at
    one state (nan if a term is nan, as numpy's max and min)."""
    n = tau_lo.shape[0]
    val = np.empty(3 * n)
    _mbg(grid, coef, s, val)
    x = sd * sd
    lo, hi = -np.inf, np.inf
    nan = False
    for i in range(n):
        m = val[i]
        if m == 0.0:
            continue
        rest = val[n + i] * x + val[2 * n + i]
        r_hi = (tau_hi[i] - rest) / m
        r_lo = (tau_lo[i] - rest) / m
        up, down = (r_hi, r_lo) if m > 0.0 else (r_lo, r_hi)
        if up != up or down != down:
            nan = True
        hi = min(hi, up)
        lo = max(lo, down)
    if nan:
        return np.nan, np.nan
    return lo, hi


@njit(cache=True, error_model='numpy')
def _inertia_sums(grid, coef, s, sd):
    """(|m|^2, m . (b sd^2 + g)) at (s, sd), summed in numpy's order (_np_sum)."""
    n = coef.shape[2] // 5
    val = np.empty(3 * n)
    _mbg(grid, coef, s, val)
    mr = np.empty(n)
    mm = np.empty(n)
    x = sd * sd
    for i in range(n):
        mr[i] = val[i] * (val[n + i] * x + val[2 * n + i])
        mm[i] = val[i] * val[i]
    return _np_sum(mm, 0, n), _np_sum(mr, 0, n)


@njit(cache=True, error_model='numpy')
def interior_control_at(grid, coef, eps2, s, sd, lam2):
    """The interior control at (s, sd) with costate lam2 (multiple.interior_control)."""
    mm, mr = _inertia_sums(grid, coef, s, sd)
    return -(lam2 / (2.0 * eps2) + mr) / mm


@njit(cache=True, error_model='numpy')
def lam2_of_control_at(grid, coef, eps2, s, sd, u):
    """lam2 whose interior control at (s, sd) is u (multiple.lam2_of_control)."""
    mm, mr = _inertia_sums(grid, coef, s, sd)
    return -2.0 * eps2 * (mm * u + mr)
