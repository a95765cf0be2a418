"""
Multiple shooting on the PMP boundary-value problem, seeded by a coarse direct solution.

The motion is cut at junctions s_1 < ... < s_M-1 along the path. Segment 0 starts at
rest at s = 0 (lam2(0) from H = 0, lam1(0) unknown); the last segment is shot backwards
from rest at s_f, as a forward shot on the reversed path (PathDynamics.reversed: its
lam2(t_f) from H = 0 there, lam1(t_f) unknown), and meets the forward chain at s_M-1.
Every other junction carries the start of its segment; lam1 there follows from H = 0
(the problem is autonomous with free final time, so H = 0 holds along every segment):

- fixed (s_i given): unknowns (sd, lam2); inside a torque-limit arc of the seed, its
  segment may be forced onto that bound (solve's torque: TORQUE_HI, TORQUE_LO);
- entry onto joint j's velocity boundary: unknowns (s_in, lam2); the segment starts on
  the boundary, sd = V_j(s_in), and rides it (kernel mode FORCE) to the next junction.
  Conditions on the arriving segment: it reaches the boundary, sd = V_j, with the
  boundary's control, u = V_j' V_j (a tangential entry: the control is continuous).
  H = 0 on both sides then puts the costate jump on (-V_j', 1), as the optimality
  conditions require; its size eta = lam2- - lam2+ >= 0 is checked;
- boundary (s_i given, inside a velocity arc of the seed): unknown lam2, condition: the
  arriving lam2;
- exit from the boundary: unknowns (s_out, lam2); conditions: the arriving lam2
  (the costate is continuous), and lam2 is the one whose interior control is the
  boundary's (the multiplier of the boundary vanishes: the control is continuous).

Each junction gives as many conditions as it has unknowns, the meeting junction two,
(sd, lam2) of both chains, for lam1(0) and lam1(t_f). All segments of a residual are
shot in one compiled call (kernel.segments); Newton's method runs on a sparse
finite-difference Jacobian (each segment depends on the unknowns of its own start), and
its iterates are shot in mode SOFT (through inadmissible states), the solution without.
Along every ridden boundary the interior control must stay at or above the boundary's
(a multiplier >= 0), or the seed's arc structure is not the optimum's.

Junctions sit at equal fractions of the seed's time, split where a segment of the
starting guess does not reach its end: the costate dynamics are unstable, fastest where
the path's inertia is low, so a segment must be short there.
"""

import time
import warnings
from dataclasses import dataclass, replace

import numpy as np
from scipy import sparse
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq
from scipy.sparse.linalg import MatrixRankWarning, spsolve

from . import kernel as K
from .common import (PmpFailure, PmpSolution, PlanningTimeout, ShotMotion, between_nodes,
                     boundaries, initial_costate, join, shot_motion, velocity_excesses)

FIXED, ENTRY, BOUNDARY, EXIT = 'fixed', 'entry', 'boundary', 'exit'
# a fixed junction inside a torque-limit arc of the seed: its segment is forced onto the
# upper (lower) torque bound (see solve, torque)
TORQUE_HI, TORQUE_LO = 'fixed, on the upper torque limit', 'fixed, on the lower torque limit'
FIXEDS = (FIXED, TORQUE_HI, TORQUE_LO)
# an exit from a velocity boundary where its control reaches the upper or lower torque limit
EXIT_HI, EXIT_LO = 'exit onto the upper torque limit', 'exit onto the lower torque limit'
EXITS = (EXIT, EXIT_HI, EXIT_LO)
_KIND = {FIXED: K.SEG_FIXED, TORQUE_HI: K.SEG_TORQUE_HI, TORQUE_LO: K.SEG_TORQUE_LO,
         ENTRY: K.SEG_ENTRY, BOUNDARY: K.SEG_BOUNDARY, EXIT: K.SEG_EXIT,
         EXIT_HI: K.SEG_EXIT, EXIT_LO: K.SEG_EXIT}
_FD_STEP = 1e-7           # finite-difference step, relative to each unknown's scale
_ON_BOUNDARY = 1e-4       # a forced segment arriving further off its boundary was pushed off
COARSE_NOISE = 4.0 ** 4   # the coarse pass's noise floor against the fine one's (4x dt, RK4)
MAX_GROWTH = 2.0          # e-folds of growth() a segment may span (a factor of 7.4)
DROP_ROOM = 0.25          # see _newton
END_GRADING = (0.5, 0.25, 0.125)   # junctions at these fractions of the last segment's
                                   # length from a piece's end at a singular point
CORNER_POINTS = 16        # points at which a corner's interior motion is compared with the
CORNER_ITERATIONS = 30    # next boundary, and iterations for the exit that touches it
CORNER_CLOSE = 4.0        # ratio of the close points' distances from the exit (see _corners)
FLAT_TRIES = 3            # equal arrivals in a row that make an end segment's lam1 free
CHORD_RATE = 0.25         # Newton keeps its Jacobian while the merit falls this fast a step
NEWTON_MOST = 3           # Newton: at most this many times max_iter Jacobians in all


class _Seed:
    """
    A grid motion as a smooth guess: sd(s), u(s) and its velocity arcs.

    x = sd^2 is a cubic spline through the grid's x, except in the intervals where that
    spline dips below OVERSHOOT of the smaller of the interval's two values (where x
    changes fast, as at a random walk's sharp turns, it went below zero, and a junction
    there started from rest): there x is the grid motion's own, linear in s, and u its
    interval's constant sdd.
    """

    OVERSHOOT = 0.5

    def __init__(self, guess, arcs):
        self.guess = guess
        self.h = float(np.max(np.diff(guess.s)))       # its longest interval
        self.fit = CubicSpline(guess.s, guess.x)
        self.arcs = arcs
        self.u_scale = float(np.max(np.abs(guess.a))) + 1e-9
        # the spline's lowest value in each interval, at its end points or its minimum
        c = self.fit.c                  # (4, N): x = c0 d^3 + c1 d^2 + c2 d + c3
        width = np.diff(guess.s)
        low = np.minimum(guess.x[:-1], guess.x[1:])
        with np.errstate(divide='ignore', invalid='ignore'):
            disc = c[1] ** 2 - 3.0 * c[0] * c[2]
            roots = [(-c[1] + sg * np.sqrt(np.maximum(disc, 0.0))) / (3.0 * c[0])
                     for sg in (1.0, -1.0)]
            roots.append(-c[2] / (2.0 * c[1]))         # where c0 = 0
        lowest = low.copy()
        for d in roots:
            inside = np.isfinite(d) & (d > 0.0) & (d < width)
            d = np.where(inside, d, 0.0)
            value = ((c[0] * d + c[1]) * d + c[2]) * d + c[3]
            lowest = np.where(inside, np.minimum(lowest, value), lowest)
        self.linear = lowest < self.OVERSHOOT * low

    def _linear_at(self, s):
        """Whether each s is in an interval where x is the grid motion's (see above), and
        that interval."""
        k = np.clip(np.searchsorted(self.guess.s, s, side='right') - 1, 0,
                    len(self.guess.s) - 2)
        return self.linear[k], k

    def sd(self, s):
        x = self.fit(s)
        on, k = self._linear_at(s)
        if np.any(on):
            x = np.where(on, np.interp(s, self.guess.s, self.guess.x), x)
        sd = np.sqrt(np.maximum(x, 1e-12))
        return float(sd) if np.ndim(s) == 0 else sd

    def u(self, s):
        u = 0.5 * self.fit(s, 1)
        on, k = self._linear_at(s)
        if np.any(on):
            u = np.where(on, self.guess.a[k], u)
        return float(u) if np.ndim(s) == 0 else u

    def arc_at(self, s):
        """The joint of the seed's velocity arc that holds s strictly inside, or -1."""
        for a, b, j in self.arcs:
            if a < s < b:
                return j
        return -1


def _columns(nodes):
    """(first, counts): the columns in Z of the unknowns of junctions 1..M-2 of a
    problem's nodes, counts (M-2,) of them (2 each, 1 for a boundary junction) and first
    (M-1,) the first column of each, then lam1_T's (lam2's at a piece's end)."""
    counts = np.array([1 if kind == BOUNDARY else 2 for _, kind, _ in nodes[:-1]], dtype=int)
    return np.cumsum(np.concatenate([[1], counts])), counts


class _Problem:
    """The junctions, the unknowns and the residual of one multiple-shooting problem."""

    def __init__(self, pd, rpd, eps2, nodes, dt, max_steps, deadline, start=None, end=None):
        """
        nodes: [(s, kind, joint)] sorted by s; the last one (fixed) is the meeting. start,
        end: None (the motion starts, ends at rest at s = 0, the path's end), or (s, sd), the
        state at or next to a singular point where a piece of the path starts or ends
        (singular_points): segment 0 then starts there with the unknown lam2 (lam1 from
        H = 0), the last one is shot backwards from there.
        """
        self.pd, self.rpd, self.eps2 = pd, rpd, eps2
        self.start, self.end = start, end
        self.nodes = list(nodes)
        self.M = len(nodes) + 1                    # segments
        self.dt, self.max_steps, self.deadline = dt, int(max_steps), deadline
        self.lam2_0 = initial_costate(pd, eps2)[0]
        self.lam2_T = initial_costate(rpd, eps2)[0]
        self.vst = pd.velocity_state()
        self.shots = 0
        # Z = [lam1_0, unknowns of junctions 1..M-2, lam1_T] (lam2 at a singular start or
        # end instead of lam1, in the forward path's convention); cols[i - 1] = (first, count)
        first, counts = _columns(self.nodes)
        self.cols = list(zip(first[:-1].tolist(), counts.tolist()))
        self.nz = int(first[-1]) + 1
        # the junction each residual row belongs to (rows are in junction order)
        self.row_junction = np.concatenate([np.full(n, i) for i, (_, n) in
                                            enumerate(self.cols, start=1)] +
                                           [np.full(2, self.M - 1)]).astype(int)
        # per junction 1..M-2 (the start of segments 1..M-2) for arrays(): kernel kind,
        # s, joint, the column of a (s_in for an entry or exit, sd for a fixed junction;
        # none for a boundary one) and of lam2; per junction 1..M-1: s, and the column
        # of its position where it moves (an entry or exit), else -1
        kinds = [kind for _, kind, _ in self.nodes[:-1]]
        first = np.array([c for c, _ in self.cols], dtype=int)
        on = np.array([kind == BOUNDARY for kind in kinds], dtype=bool)
        self._kind = np.array([_KIND[kind] for kind in kinds], np.int64)
        self._s0 = np.array([s for s, _, _ in self.nodes[:-1]], dtype=float)
        self._joint = np.array([j for _, _, j in self.nodes[:-1]], np.int64)
        self._a_seg, self._a_col = 1 + np.flatnonzero(~on), first[~on]
        self._lam2_col = np.where(on, first, first + 1)
        self._s = np.array([s for s, _, _ in self.nodes], dtype=float)
        # per junction 1..M-1 (residual, jacobian): the column of its first unknown (0 for
        # the meeting, which has none of its own), whether it is a boundary junction,
        # and its residual rows (the first; the second where it has two); fixed: per
        # junction 1..M-2
        self._first = np.append(first, 0)
        self._boundary = np.append(on, False)
        self._fixed = np.array([kind in FIXEDS for kind in kinds], dtype=bool)
        self._two = ~self._boundary
        self._row_first = np.append(first - 1, self.nz - 2)
        self._row_second = self._row_first[self._two] + 1
        moves = np.array([kind == ENTRY or kind in EXITS for kind in kinds] + [False])
        self._pos_col = np.where(moves, self._first, -1)
        # per column: its junction (0 for lam1_0, M-1 for lam1_T), and whether it is an
        # entry's or exit's position (which is the previous segment's target too)
        self._col_junction = np.concatenate([[0], self.row_junction[:-2], [self.M - 1]])
        self._is_pos = np.zeros(self.nz, dtype=bool)
        self._is_pos[self._pos_col[moves]] = True

    def column_junction(self, c):
        """Junction (1..M-2) whose unknown column c is; 0 and M-1 for lam1_0, lam1_T."""
        return int(self._col_junction[c])

    def position(self, i, Z):
        """s of junction i (1..M-1) at Z."""
        c = self._pos_col[i - 1]
        return Z[c] if c >= 0 else self._s[i - 1]

    def junction_positions(self, Z):
        """s of junctions 1..M-1 at Z."""
        pos = self._s.copy()
        moves = self._pos_col >= 0
        pos[moves] = Z[self._pos_col[moves]]
        return pos

    def arrays(self, Z):
        """The per-segment arrays of kernel.segments at Z."""
        M = self.M
        kind = np.empty(M, np.int64)
        back = np.zeros(M, np.bool_)
        joint = np.full(M, -1, np.int64)
        s0, a, lam2, lam1, target = (np.zeros(M) for _ in range(5))
        if self.start is None:
            kind[0], lam1[0], lam2[0] = K.SEG_REST, Z[0], self.lam2_0
        else:
            kind[0], (s0[0], a[0]), lam2[0] = K.SEG_FIXED, self.start, Z[0]
        kind[1:M - 1], s0[1:M - 1], joint[1:M - 1] = self._kind, self._s0, self._joint
        a[self._a_seg] = Z[self._a_col]
        lam2[1:M - 1] = Z[self._lam2_col]
        target[:M - 1] = self.junction_positions(Z)
        L = self.pd.length
        back[M - 1] = True
        if self.end is None:
            kind[M - 1], lam1[M - 1], lam2[M - 1] = K.SEG_REST, Z[-1], self.lam2_T
        else:       # on the reversed path, lam2 changes sign
            kind[M - 1], s0[M - 1], a[M - 1], lam2[M - 1] = (K.SEG_FIXED, L - self.end[0],
                                                             self.end[1], -Z[-1])
        target[M - 1] = L - self.nodes[-1][0]
        return kind, back, joint, s0, a, lam2, lam1, target

    def shoot(self, arrays, soft=True, nodes=False):
        """Arrival rows (status, s, sd, u, lam1, lam2) of the segments given by arrays; with
        nodes, each shot's node count as a seventh column."""
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise PlanningTimeout('planning_timeout reached during multiple shooting')
        out = np.empty((len(arrays[0]), 7 if nodes else 6))
        pd, rpd = self.pd, self.rpd
        K.segments(pd.s, pd.coef, pd.breaks, rpd.s, rpd.coef, rpd.breaks, pd.tau_lo, pd.tau_hi,
                   self.vst, self.eps2, *arrays, self.dt, self.max_steps, soft, out)
        self.shots += len(out)
        return out

    def record(self, arrays, nodes):
        """The segments of arrays shot again (not SOFT), recorded (kernel.record_segments;
        nodes: their node counts in shoot(arrays, soft=False, nodes=True)): ([(t, y, dy, u,
        arc, H)] of each, views of one allocation; the kernel's end rows). Not counted in
        shots: the same shots again."""
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise PlanningTimeout('planning_timeout reached during multiple shooting')
        offsets = np.concatenate([[0], np.cumsum(nodes + 2)])
        size = int(offsets[-1])
        rec = (np.empty(size), np.empty((size, 5)), np.empty((size, 5)), np.empty(size),
               np.empty(size, dtype=np.int64), np.empty(size))
        ends = np.empty((len(nodes), 12))
        pd, rpd = self.pd, self.rpd
        K.record_segments(pd.s, pd.coef, pd.breaks, rpd.s, rpd.coef, rpd.breaks, pd.tau_lo,
                          pd.tau_hi, self.vst, self.eps2, *arrays, self.dt, nodes, offsets,
                          *rec, ends)
        n = ends[:, 1].astype(np.int64)
        return [tuple(r[o:o + k] for r in rec) for o, k in zip(offsets[:-1], n)], ends

    def exit_chain(self, joint, s_x, lam2, targets):
        """Arrival rows of the motion leaving joint's boundary at s_x (costate lam2) at each
        of targets (increasing), in one shot cut there (kernel.exit_chain)."""
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise PlanningTimeout('planning_timeout reached during multiple shooting')
        out = np.empty((len(targets), 6))
        pd = self.pd
        K.exit_chain(pd.s, pd.coef, pd.breaks, pd.tau_lo, pd.tau_hi, self.vst, self.eps2,
                     int(joint), float(s_x), float(lam2), np.asarray(targets, float), self.dt,
                     self.max_steps, True, out)
        self.shots += len(out)
        return out

    @staticmethod
    def reached(out):
        """Which arrival rows reached their end moving (finite, sd > 0)."""
        return (out[:, 0] == K.PASSED_END) & (out[:, 2] > 0) & np.all(np.isfinite(out), axis=1)

    def rows(self, i, arr, Z, back):
        """Residual rows of junction i (1..M-1) from the arrival of segment i-1 (at the
        meeting junction against the backward segment's, back); None if it is pushed off
        the boundary it rides."""
        if i == self.M - 1:
            return np.array([arr[2] - back[2], arr[5] - back[5]])
        s, kind, j = self.nodes[i - 1]
        c, _ = self.cols[i - 1]
        if kind in FIXEDS:
            return np.array([arr[2] - Z[c], arr[5] - Z[c + 1]])
        if kind == ENTRY:
            V, dV = K.boundary(self.pd.s, self.pd.coef, self.vst, j, Z[c])
            return np.array([arr[2] - V, _arriving_control(self.pd, self.eps2, arr, dV * V)
                             - dV * V])
        V, dV = K.boundary(self.pd.s, self.pd.coef, self.vst, j, arr[1])
        if not abs(arr[2] / V - 1.0) < _ON_BOUNDARY:
            return None
        if kind == EXIT:
            return np.array([arr[5] - Z[c + 1],
                             Z[c + 1] - lam2_of_control(self.pd, self.eps2, arr[1], V, dV * V)])
        if kind in EXITS:       # the boundary's control at the torque limit
            return np.array([arr[5] - Z[c + 1],
                             dV * V - torque_bounds(self.pd, arr[1], V)[kind == EXIT_HI]])
        return np.array([arr[5] - Z[c]])

    def positions(self, Z):
        """s of the piece's start, of junctions 1..M-1 at Z and of the piece's end."""
        s_a, s_b = _span(self.pd, self.start, self.end)
        return np.concatenate([[s_a], self.junction_positions(Z), [s_b]])

    def ordered(self, Z):
        """Whether the junctions at Z are in increasing s: an entry or exit moved onto or
        past a neighbour would make a segment run backwards to its target."""
        return bool(np.all(np.diff(self.positions(Z)) > 0.0))

    def room(self, Z, step):
        """
        (alpha, pair, i, beta) for the step from Z: alpha, the largest step length for
        which no two neighbouring entries or exits change places, pair, those two
        junctions (i, i + 1) if they may be removed together (an arc that shrinks to
        nothing, a dip between two arcs of one joint that closes), else None; i, the fixed
        or boundary junction that an entry or exit reaches first, at beta (None, inf if
        none does).
        """
        # the piece's start, junctions 1..M-1, its end
        moving = np.concatenate([[False], self._pos_col >= 0, [False]])
        pos = self.positions(Z)
        vel = np.zeros(len(pos))
        vel[moving] = step[self._pos_col[self._pos_col >= 0]]
        gap, closing = np.diff(pos), -np.diff(vel)
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.where(closing > 0, gap / closing, np.inf)
        both = np.flatnonzero(moving[:-1] & moving[1:])
        alpha, pair = np.inf, None
        if both.size and np.isfinite(np.min(ratio[both])):
            k = int(both[np.argmin(ratio[both])])
            alpha = float(ratio[k])
            (_, k_a, j_a), (_, k_b, j_b) = self.nodes[k - 1], self.nodes[k]
            if j_a == j_b and (k_a == ENTRY) != (k_b == ENTRY):
                pair = (k, k + 1)
        one = np.flatnonzero(moving[:-1] != moving[1:])
        still = np.where(moving[one], one + 1, one)
        inner = (still > 0) & (still < self.M - 1)        # not the ends or the meeting
        one, still = one[inner], still[inner]
        if not one.size or not np.isfinite(np.min(ratio[one])):
            return alpha, pair, None, np.inf
        k = int(np.argmin(ratio[one]))
        return alpha, pair, int(still[k]), float(ratio[one[k]])

    def without(self, *junctions):
        """The problem with those junctions removed (the segments between them joined),
        and the mask of the unknowns (and residual rows) kept."""
        keep = np.array([self.column_junction(c) not in junctions for c in range(self.nz)])
        nodes = [n for i, n in enumerate(self.nodes, start=1) if i not in junctions]
        prob = _Problem(self.pd, self.rpd, self.eps2, nodes, self.dt, self.max_steps,
                        self.deadline, self.start, self.end)
        prob.shots = self.shots
        return prob, keep

    def _batch_rows(self, I, A, B, Z1, Z2, Zfull):
        """
        Residual rows (P, 2) of junctions I (P,) from the arrivals A (P, 6) of their
        segments I - 1, with B the backward segment's (for the meeting) and Z1, Z2 the
        junction's unknowns (second: none for a boundary junction); the same as rows(),
        elementwise for the fixed junctions and the meeting, by rows() for the others
        (Zfull(p): the whole Z of pair p). Rows of a pair pushed off its boundary are NaN.
        """
        out = np.empty((len(I), 2))
        meet = I == self.M - 1
        fixed = np.zeros(len(I), dtype=bool)
        fixed[~meet] = self._fixed[I[~meet] - 1]
        out[fixed, 0] = A[fixed, 2] - Z1[fixed]
        out[fixed, 1] = A[fixed, 5] - Z2[fixed]
        out[meet, 0] = A[meet, 2] - B[meet, 2]
        out[meet, 1] = A[meet, 5] - B[meet, 5]
        for p in np.flatnonzero(~fixed & ~meet):
            r = self.rows(int(I[p]), A[p], Zfull(p), B[p])
            out[p] = np.nan if r is None else (r[0], r[-1])
        return out

    def residual(self, Z, out=None):
        """(R, arrivals); R is None if a segment does not reach its end."""
        if out is None:
            out = self.shoot(self.arrays(Z))
        if not np.all(self.reached(out)):
            return None, out
        first = self._first
        rows = self._batch_rows(np.arange(1, self.M), out[:-1],
                                np.broadcast_to(out[-1], (self.M - 1, 6)), Z[first],
                                Z[np.minimum(first + 1, self.nz - 1)], lambda p: Z)
        if np.isnan(rows).any():
            return None, out
        R = np.empty(self.nz)
        R[self._row_first] = rows[:, 0]
        R[self._row_second] = rows[self._two, 1]
        return R, out

    def jacobian(self, Z, out, R, zscale):
        """
        Finite differences of R in every unknown (forward, or backward where a forward
        step makes a segment fail), all perturbed segments shot in one call.

        Column c (of junction i, 0 for lam1_0, M-1 for lam1_T) moves segment i (and
        segment i-1, whose target it is, where it is an entry's or exit's position), so
        it changes the rows of junctions i and i+1 only (those in 1..M-1).
        """
        M, nz, first = self.M, self.nz, self._first
        base = self.arrays(Z)
        lam_end = {0: self.start is None, M - 1: self.end is None}
        done_r, done_c, done_v = [], [], []
        todo = np.arange(nz)
        for sign in (1.0, -1.0):
            i, pos = self._col_junction[todo], self._is_pos[todo]
            h = sign * _FD_STEP * zscale[todo]
            Zc = Z[todo] + h
            # the runs: per column, segment i-1 (positions only), then segment i
            nr = 1 + pos.astype(int)
            off = np.concatenate([[0], np.cumsum(nr)[:-1]])
            own, prev = off + pos, off
            seg = np.empty(int(nr.sum()), dtype=int)
            seg[own], seg[prev[pos]] = i, i[pos] - 1
            col = np.repeat(np.arange(len(todo)), nr)      # index into todo of each run
            arrays = tuple(x[seg].copy() for x in base)
            _, _, _, _, a, lam2, lam1, target = arrays
            rc, ri, rz = todo[col], i[col], Zc[col]
            ends = (ri == 0) | (ri == M - 1)
            for e in (0, M - 1):
                at = ri == e
                if lam_end[e]:
                    lam1[at] = rz[at]
                else:
                    lam2[at] = rz[at] if e == 0 else -rz[at]
            inner = ~ends
            tgt = inner & (seg == ri - 1)
            bnd = inner & ~tgt & self._boundary[np.clip(ri - 1, 0, M - 2)]
            c0 = first[np.clip(ri - 1, 0, M - 2)]
            at_a = inner & ~tgt & ~bnd & (rc == c0)
            at_l = inner & ~tgt & (bnd | (rc != c0))
            target[tgt], a[at_a], lam2[at_l] = rz[tgt], rz[at_a], rz[at_l]
            res = self.shoot(arrays)
            ok = self.reached(res)
            good = ok[own] & np.where(pos, ok[prev], True)
            # pairs (column, junction j): j = i (not for lam1_0), j = i + 1 (up to M-1)
            k1 = np.flatnonzero(i >= 1)
            k2 = np.flatnonzero(i <= M - 2)
            K_ = np.concatenate([k1, k2])
            J_ = np.concatenate([i[k1], i[k2] + 1])
            order = np.lexsort((J_, K_))
            K_, J_ = K_[order], J_[order]
            A = np.where(((J_ == i[K_]) & pos[K_])[:, None], res[prev[K_]], out[J_ - 1])
            A = np.where((J_ == i[K_] + 1)[:, None], res[own[K_]], A)
            last = todo[K_] == nz - 1
            B = np.where(last[:, None], res[own[K_]], out[M - 1])
            fj = first[np.clip(J_ - 1, 0, M - 2)]
            cK = todo[K_]
            Z1 = np.where(cK == fj, Zc[K_], Z[fj])
            Z2 = np.where(cK == fj + 1, Zc[K_], Z[np.minimum(fj + 1, nz - 1)])

            def full(p):
                Zp = Z.copy()
                Zp[cK[p]] = Zc[K_[p]]
                return Zp
            rows = self._batch_rows(J_, A, B, Z1, Z2, full)
            bad = np.zeros(len(todo), dtype=bool)
            bad[K_[np.isnan(rows).any(axis=1)]] = True
            good &= ~bad
            keep = good[K_]
            K_, J_, rows = K_[keep], J_[keep], rows[keep]
            two = self._two[J_ - 1]
            r0 = self._row_first[J_ - 1]
            # rows in order: each pair's first, then its second where it has one
            rr = np.stack([r0, r0 + 1], axis=1)
            mask = np.stack([np.ones_like(two), two], axis=1)
            rr, vv = rr[mask], ((rows - R[np.minimum(np.stack([r0, r0 + 1], axis=1),
                                                   nz - 1)]) / h[K_][:, None])[mask]
            cc = np.repeat(todo[K_], mask.sum(axis=1))
            nonzero = vv != 0.0
            done_r.append(rr[nonzero])
            done_c.append(cc[nonzero])
            done_v.append(vv[nonzero])
            todo = todo[~good]
            if not todo.size:
                return sparse.csc_matrix((np.concatenate(done_v), (np.concatenate(done_r),
                                                                   np.concatenate(done_c))),
                                         shape=(nz, nz))
        raise PmpFailure('a segment fails on both sides of the current iterate')


SINGULAR_OFFSET = 1e-4    # pieces end and start this far (of the path's length) from one
BRIDGE_NODES = 9          # nodes of the motion between them
# a zero-inertia point counts as one the optimum passes through where the seed rides the
# joint's torque limit at the grid points either side (within RIDE_MARGIN; the seed holds
# its limits at its grid points) and its speed there is within SINGULAR_MARGIN of the
# singular speed (between grid points the seed may pass the dip either way)
SINGULAR_MARGIN = 0.05
RIDE_MARGIN = 1e-3
TOUCH_BELOW = 1e-9        # a touch point's x below the curve's (relative), see touch_points


def singular_points(pd, guess):
    """
    The singular points of pd that the grid motion ``guess`` (the seed) passes through,
    increasing in s.

    Where joint j's inertia term m_j(s) crosses zero, its torque b_j x + g_j (x = sd^2)
    does not depend on sdd, so its limit bounds x there: x <= x*. A motion riding joint j's
    torque limit through that point must pass it at x* exactly, with the singular slope
    u*, and no other motion on that limit does: along the limit, x' = 2 (tau_lim - b_j x -
    g_j) / m_j, whose solutions near the point leave x* like |s - s*|^p with
    p = -2 b_j / m_j'; for real arms p is about -2 (b = M q'' + C(q') q' and m' = M' q' +
    M q'' nearly agree), so every other solution runs off towards the point. The costates
    have the opposite modes (|s - s*|^2), so shooting through the point cannot work, and
    shooting away from it can. Such a point is listed where x* is admissible (the other
    joints' torques and the velocity limits allow it), the seed rides joint j's limit on
    one side of it or both, and its x there is within SINGULAR_MARGIN of x*, and it is
    more than a seed interval from another listed point and from the ends of the path:
    [(s*, x*, u*, j, before, after)], before and after: whether it rides the limit there
    (on the other side the optimum reaches or leaves the point on another arc).
    """
    found = []
    for s, x, u, j in zero_inertia_points(pd):
        sides = _rides_limit(pd, guess, s, j)
        if float(np.interp(s, guess.s, guess.x)) >= (1.0 - SINGULAR_MARGIN) * x and any(sides):
            found.append((s, x, u, j) + sides)
    # points closer than a seed interval to another or to an end of the path: the first
    kept, h = [], float(np.max(np.diff(guess.s)))
    for point in found:
        if h < point[0] < pd.length - h and (not kept or point[0] - kept[-1][0] > h):
            kept.append(point)
    return kept


def touch_points(pd, near, h):
    """
    The points where the optimum may touch the maximum velocity curve of the torque limits,
    within h of one of the path parameters near (where a failed solve's iterates left the
    admissible region: PmpFailure.above), as singular_points lists them: [(s_c, x_c, u_c,
    -1, False, False)], increasing in s_c.

    On that curve, x = x_mvc(s), the torque limits leave one sdd, u_mvc(s). A motion
    below it can reach it only where it arrives with x' = 2 u <= x_mvc' and leaves with
    2 u >= x_mvc' while u -> u_mvc on both sides: where 2 u_mvc = x_mvc', at a point
    where u_mvc - x_mvc' / 2 changes sign from + to - (the tangent points of the
    time-optimal switching structure; also a convex corner of the curve). Near the time
    optimum the optimum touches it there (its costate lam2 jumps there by eta 2 sd,
    eta >= 0, as at a velocity boundary's entry), and shooting past such a point does not
    keep its iterates below the curve: the path is cut there like at a singular point,
    the pieces ending and starting at the point itself. Listed where the velocity limits
    allow x_c and the point is more than h from the ends of the path.
    """
    x = pd.max_velocity_curve(velocity_limits=False) ** 2
    lo, hi = pd.u_bounds(pd.m, pd.b, pd.g, x)
    with np.errstate(invalid='ignore'):
        f = 0.5 * (lo + hi) - 0.5 * np.gradient(x, pd.s)
    near = np.asarray(near, dtype=float)
    found = []
    for k in np.flatnonzero((f[:-1] > 0) & (f[1:] <= 0)):
        a, b = pd.s[k], pd.s[k + 1]
        if not (h < a and b < pd.length - h and np.any(np.abs(near - a) <= h + b - a)):
            continue
        ds = 1e-6 * (b - a)

        def slope_gap(s):
            x3 = pd.max_velocity_at(np.array([s - ds, s, s + ds]), velocity_limits=False) ** 2
            lo, hi = pd.u_bounds(*pd.evaluate(np.array([s])), x3[1:2])
            return 0.5 * (lo[0] + hi[0]) - (x3[2] - x3[0]) / (4.0 * ds)
        if slope_gap(a + ds) > 0 >= slope_gap(b - ds):
            s_c = brentq(slope_gap, a + ds, b - ds, xtol=1e-14 * pd.length)
        else:       # the grid's differences and the splines' disagree: between them
            s_c = a + (b - a) * f[k] / (f[k] - f[k + 1])
        # a hair below the curve, where the compiled bounds (the same splines, other
        # rounding) leave an sdd too
        x_c = (1.0 - TOUCH_BELOW) * float(
            pd.max_velocity_at(np.array([s_c]), velocity_limits=False)[0] ** 2)
        if x_c > float(pd.x_max_velocity(np.array([s_c]))[0]):
            continue                    # a velocity limit binds first
        lo, hi = pd.u_bounds(*pd.evaluate(np.array([s_c])), np.array([x_c]))
        found.append((s_c, x_c, 0.5 * float(lo[0] + hi[0]), -1, False, False))
    return found


def with_touch_points(pd, singular, touches, h):
    """singular_points and touch_points merged in order, a touch point more than h from
    every zero-inertia point (whose dip of the curve is the singular point's)."""
    zero = [p[0] for p in zero_inertia_points(pd)] + [p[0] for p in singular]
    far = [t for t in touches if all(abs(t[0] - z) > h for z in zero)]
    return sorted(list(singular) + far)


def zero_inertia_points(pd):
    """
    [(s*, x*, u*, j)], increasing in s*: the zeros s* of each joint's inertia term m_j(s)
    where its torque limit bounds the speed at an admissible x* > 0 (the velocity limits
    and the other joints' torque limits allow it), with the singular slope u* there.
    """
    found = []
    for j in range(pd.n):
        mj = pd.m[:, j]
        for k in np.flatnonzero(mj[:-1] * mj[1:] < 0):
            s = brentq(_spline_at, pd.s[k], pd.s[k + 1], args=(pd, j),
                       xtol=1e-14 * pd.length)
            m, b, g = (v[0] for v in pd.evaluate(np.array([s])))
            if b[j] == 0.0:
                continue
            x = ((pd.tau_hi[j] if b[j] > 0 else pd.tau_lo[j]) - g[j]) / b[j]
            if not 0.0 < x <= float(pd.x_max_velocity(np.array([s]))[0]):
                continue
            m_others = m.copy()
            m_others[j] = 0.0           # joint j bounds x here, not sdd
            lo, hi = pd.u_bounds(m_others[None], b[None], g[None], np.array([x]))
            if lo[0] <= hi[0]:
                # the singular slope: d/ds (m_j u + b_j x + g_j) = 0 at m_j = 0, x' = 2 u
                dm, db, dg = (v[0, j] for v in pd.evaluate(np.array([s]), True)[3:])
                found.append((s, x, -(db * x + dg) / (dm + 2.0 * b[j]), j))
    return sorted(found)


def _spline_at(x, pd, col):
    """Column col of pd's splines at the scalar x: PathDynamics.evaluate's value (the same
    arithmetic) without its array overhead."""
    k = min(max(int(np.searchsorted(pd.s, x, side='right')) - 1, 0), len(pd.s) - 2)
    c = pd.coef[k, :, col]
    d = x - pd.s[k]
    return c[0] + d * (c[1] + d * (c[2] + d * c[3]))


def _rides_limit(pd, guess, s, j):
    """(before, after): whether the grid motion guess has joint j at its torque limit
    (within RIDE_MARGIN) at the grid point before s, and at the one after (on one side of
    each)."""
    k = int(np.clip(np.searchsorted(guess.s, s) - 1, 0, len(guess.a) - 1))
    m, b, g = (v[:, j] for v in pd.evaluate(guess.s[k:k + 2]))
    sides = []
    for node in (0, 1):
        a = guess.a[max(k + node - 1, 0):k + node + 1]       # the intervals either side
        tau = m[node] * a + b[node] * guess.x[k + node] + g[node]
        sides.append(bool(np.max(np.abs(tau)) >= (1.0 - RIDE_MARGIN) * pd.tau_hi[j]))
    return tuple(sides)


def _arriving_control(pd, eps2, arr, u_b):
    """
    The control of an arrival row (status, s, sd, u, lam1, lam2) as the entry condition
    u = u_b (the boundary's control) compares it: the arriving control u_a, clipped to the
    torque bounds [lo, hi] of the arrival, plus w (u_i - u_a), u_i the interior control of
    its lam2 (the unclipped minimiser of H), w = min(1, d / ((hi - lo) / 2)) and d >= 0 the
    distance by which u_b keeps inside the bound that clips u_i (0 where it does not).

    The roots are the entry's: where the arrival is interior, u_a = u_i; where it is
    clipped at lo (u_i < lo) and lo < u_b, both terms of u_a - u_b + w (u_i - u_a) are
    negative, so a clipped arrival meets the condition only where u_b is at that bound
    itself (w = 0: an entry from a torque limit). Without the second term, a segment that
    arrives on a torque limit has an arrival that does not depend on the costates (a
    torque-bound arc fixes the state whatever they are): the entry's two conditions are
    then on the state alone, and the Jacobian loses the columns of the costate unknowns
    before it (a segment from rest on a torque limit up to the entry: lam1(0) has no
    effect; Newton's step is then anything).
    """
    s, sd, lam2, u_a = arr[1], arr[2], arr[5], arr[3]
    lo, hi = torque_bounds(pd, s, sd)
    u_i = K.interior_control_at(pd.s, pd.coef, eps2, float(s), float(sd), float(lam2))
    if lo <= u_i <= hi or not lo < hi:      # interior (u_a = u_i), or no admissible u
        return u_a
    d = u_b - lo if u_i < lo else hi - u_b
    w = min(1.0, max(d, 0.0) / (0.5 * (hi - lo)))
    return u_a + w * (u_i - u_a)


def torque_bounds(pd, s, sd):
    """(lowest, highest) sdd the torque limits allow at (s, sd) (PathDynamics.u_bounds)."""
    return K.torque_bounds_at(pd.s, pd.coef, pd.tau_lo, pd.tau_hi, float(s), float(sd))


def interior_control(pd, eps2, s, sd, lam2):
    """The interior control (the unclipped minimiser of H) at (s, sd) with costate lam2
    (arrays of one shape): the inverse of lam2_of_control."""
    m, b, g = pd.evaluate(s)
    return -(lam2 / (2.0 * eps2) + np.sum(m * (b * (sd ** 2)[:, None] + g), axis=1)) / \
        np.sum(m * m, axis=1)


def lam2_of_control(pd, eps2, s, sd, u):
    """lam2 whose interior control (the unclipped minimiser of H) at (s, sd) is u; s, sd
    and u scalars or arrays of one shape."""
    if np.ndim(s) == 0 and np.ndim(sd) == 0 and np.ndim(u) == 0:
        return K.lam2_of_control_at(pd.s, pd.coef, eps2, float(s), float(sd), float(u))
    m, b, g = pd.evaluate(np.atleast_1d(np.asarray(s, dtype=float)))
    x = np.atleast_1d(np.asarray(sd, dtype=float)) ** 2
    lam2 = -2.0 * eps2 * (np.sum(m * m, axis=1) * u
                          + np.sum(m * (b * x[:, None] + g), axis=1))
    return float(lam2[0]) if np.ndim(s) == 0 else lam2


def _place(pd, seed, n_seg, s_a=0.0, s_b=None, limit_exits=None, singular=(False, False)):
    """
    Junctions [(s, kind, joint)] at equal fractions of the seed's time between s_a and s_b
    (default: the whole path): an entry and an exit for each velocity arc of the seed,
    boundary junctions inside it, fixed ones elsewhere (none within half a seed interval
    of an arc's ends); the last one fixed (the meeting).

    limit_exits: {(joint, s_last): kind}, the arcs whose exit is onto a torque limit
    (EXIT_HI, EXIT_LO). singular: whether s_a, s_b are next to singular points.
    """
    g = seed.guess
    s_b = pd.length if s_b is None else s_b
    t_a, t_b = np.interp([s_a, s_b], g.s, g.t)
    s_q = list(g.state(t_a + (t_b - t_a) * np.arange(1, n_seg) / n_seg)[0])
    margin = 0.5 * seed.h
    nodes = []
    for a, b, j in seed.arcs:
        nodes += [(a, ENTRY, j), (b, (limit_exits or {}).get((j, b), EXIT), j)]
    s_q += _steadying(pd, seed, sorted([s_a, s_b] + s_q + [n[0] for n in nodes]))
    for s in s_q:
        if any(a - margin < s < b + margin for a, b, _ in seed.arcs):
            if any(a + margin < s < b - margin for a, b, _ in seed.arcs):
                nodes.append((s, BOUNDARY, seed.arc_at(s)))
            continue
        nodes.append((s, FIXED, -1))
    nodes = sorted(nodes)
    # next to a piece's end at a singular point (singular_points) the costates are as
    # sensitive as its arrival is to lam2 there, a near jump between the torque limits
    # close to the time optimum: junctions at halving distances to that end
    if singular[1] and nodes and (nodes[-1][1] == FIXED or nodes[-1][1] in EXITS):
        last = nodes[-1][0]
        nodes += [(s_b - (s_b - last) * f, FIXED, -1) for f in END_GRADING]
    if singular[0] and nodes and nodes[0][1] in (FIXED, ENTRY):
        first = nodes[0][0]
        nodes += [(s_a + (first - s_a) * f, FIXED, -1) for f in END_GRADING]
    return _with_meeting(s_b, sorted(nodes))


def growth(pd, guess):
    """
    (s, E): E(s) = integral of lambda dt from 0 along the grid motion guess (a seed's, or
    the TOPP-RA motion), on a grid 8 times pd's: the e-folds by which a perturbation of
    the costates grows on an interior arc.

    At a fixed s, the interior law u = -(m.(b x + g) + lam2 / (2 eps^2)) / |m|^2 makes
    (sd, lam2) a Hamiltonian pair whose linearisation has eigenvalues +-lambda,
    lambda^2 = 2 b.(tau + 2 b x) / |m|^2 (tau = m u + b x + g; the absolute value is taken:
    an oscillation that fast is as hard to follow). It is large where |m| is small: where the
    path nearly turns back (a sharp turn of a random walk, |q'(s)| near 0) and where the
    arm's inertia along the path is small.

    Computed once for each pd (kept on guess: every piece of a long path places its
    junctions by it, _steadying).
    """
    kept = getattr(guess, '_growth', None)
    if kept is not None and kept[0] is pd:
        return kept[1]
    t = (np.arange(8) + 0.5) / 8.0
    s = (pd.s[:-1, None] + np.diff(pd.s)[:, None] * t).ravel()     # midpoints of the grid
    # the grid motion itself: x = sd^2 linear, u = x' / 2 constant on its intervals
    gs, gx = guess.s, guess.x
    k = np.clip(np.searchsorted(gs, s) - 1, 0, len(gs) - 2)
    u = 0.5 * (gx[k + 1] - gx[k]) / (gs[k + 1] - gs[k])
    x = np.maximum(gx[k] + 2.0 * u * (s - gs[k]), 1e-300)
    m, b, g = pd.evaluate(s)
    tau = m * u[:, None] + b * x[:, None] + g
    lam = np.sqrt(np.abs(2.0 * np.sum(b * (tau + 2.0 * b * x[:, None]), axis=1)) /
                  np.maximum(np.sum(m * m, axis=1), 1e-300))
    edges = np.concatenate([[pd.s[0]], 0.5 * (s[1:] + s[:-1]), [pd.s[-1]]])
    out = edges, np.concatenate([[0.0], np.cumsum(lam / np.sqrt(x) * np.diff(edges))])
    guess._growth = pd, out
    return out


def _steadying(pd, seed, pos):
    """Junctions to add between the sorted positions pos so that no segment spans more
    than MAX_GROWTH e-folds of growth(pd, seed), at equal fractions of it."""
    s, E = growth(pd, seed.guess)
    e = np.interp(pos, s, E)
    extra = []
    for ea, eb in zip(e[:-1], e[1:]):
        k = int(np.ceil((eb - ea) / MAX_GROWTH))
        extra += list(np.interp(ea + (eb - ea) * np.arange(1, k) / max(k, 1), E, s))
    return extra


def torque_runs(pd, guess):
    """
    The torque-limit arcs of the grid motion guess (a direct solution, which holds its
    limits at its grid points): [(s_first, s_last, side)], side +1 where its control is at
    the upper bound of sdd, -1 at the lower one: runs of its intervals where at either
    node a joint's torque is at its limit (within RIDE_MARGIN) on that side of sdd (the
    upper limit of a joint with m_j > 0 bounds sdd from above, with m_j < 0 from below).
    """
    s, x, a = guess.s, guess.x, guess.a
    m, b, g = pd.evaluate(s)
    side = np.zeros(len(a), dtype=int)
    for node in (0, 1):
        k = np.arange(len(a)) + node
        tau = m[k] * a[:, None] + b[k] * x[k, None] + g[k]
        at_hi = tau >= pd.tau_hi - RIDE_MARGIN * np.abs(pd.tau_hi)
        at_lo = tau <= pd.tau_lo + RIDE_MARGIN * np.abs(pd.tau_lo)
        up = np.any((at_hi & (m[k] > 0)) | (at_lo & (m[k] < 0)), axis=1)
        down = np.any((at_lo & (m[k] > 0)) | (at_hi & (m[k] < 0)), axis=1)
        side = np.where(side == 0, np.where(up & ~down, 1, np.where(down & ~up, -1, 0)),
                        np.where((side == 1) & down | (side == -1) & up, 2, side))
    runs, k = [], 0
    while k < len(side):
        if side[k] not in (1, -1):
            k += 1
            continue
        e = k
        while e + 1 < len(side) and side[e + 1] == side[k]:
            e += 1
        runs.append((float(s[k]), float(s[e + 1]), int(side[k])))
        k = e + 1
    return runs


def _forced(nodes, runs, margin, unforced=()):
    """nodes with each fixed junction whose segment (up to the next junction) lies inside a
    torque-limit run of the seed, margin away from its ends, made TORQUE_HI or TORQUE_LO
    (the meeting, the last, stays fixed); not those of the segments in unforced
    [(s_start, s_end)], where that was tried and its multiplier came out negative."""
    out = list(nodes)
    for i in range(len(nodes) - 1):
        s, kind, j = nodes[i]
        s_next = nodes[i + 1][0]
        if kind != FIXED or any(a < s_next and s < b for a, b in unforced):
            continue
        for a, b, side in runs:
            if a + margin <= s and s_next <= b - margin:
                out[i] = (s, TORQUE_HI if side > 0 else TORQUE_LO, j)
                break
    return out


def _with_meeting(s_b, nodes):
    if nodes[-1][1] != FIXED:
        nodes.append((0.5 * (nodes[-1][0] + s_b), FIXED, -1))
    return nodes


def _split(seed, nodes, bad, s_a, s_b):
    """The junctions with one more in the middle of each failing segment."""
    pos = [s_a] + [s for s, _, _ in nodes] + [s_b]
    new = list(nodes)
    for i in bad:
        s = 0.5 * (pos[i] + pos[i + 1])
        j = seed.arc_at(s)
        new.append((s, FIXED if j < 0 else BOUNDARY, j))
    return _with_meeting(s_b, sorted(new))


def lam2_scale(pd, eps2, u_scale):
    """The scale of lam2: 2 eps^2 |m|^2 u_scale with the path's mean |m|^2."""
    return 2.0 * eps2 * float(np.mean(np.sum(pd.m ** 2, axis=1))) * u_scale


def _initial(prob, seed):
    """
    Unknowns, their scales and the residual scales from the seed: a junction's lam2 is the
    one whose interior control is the seed's control there (on a velocity boundary: the
    boundary's). lam2 is scaled by 2 eps^2 |m|^2 u_scale with the path's mean |m|^2 (the
    local |m|^2 can be near zero, where the control is cheap).
    """
    pd, eps2 = prob.pd, prob.eps2
    Z, zscale, rscale = np.zeros(prob.nz), np.ones(prob.nz), np.ones(prob.nz)
    us = seed.u_scale
    ls = lam2_scale(pd, eps2, us)
    s = np.array([n[0] for n in prob.nodes[:-1]])
    c = np.array([col for col, _ in prob.cols], dtype=int)
    kind = [n[1] for n in prob.nodes[:-1]]
    fixed = np.array([k in FIXEDS for k in kind], dtype=bool)
    # fixed junctions: the seed's speed, and lam2 of its control
    if fixed.any():
        sd, cf = seed.sd(s[fixed]), c[fixed]
        Z[cf], Z[cf + 1] = sd, lam2_of_control(pd, eps2, s[fixed], sd, seed.u(s[fixed]))
        zscale[cf], zscale[cf + 1] = sd, ls
        rscale[cf - 1], rscale[cf] = sd, ls
    # on a velocity boundary: lam2 of the boundary's control
    on = np.flatnonzero(~fixed)
    if on.size:
        V, dV = np.array([K.boundary(pd.s, pd.coef, prob.vst, prob.nodes[i][2], s[i])
                          for i in on]).T
        lam2 = lam2_of_control(pd, eps2, s[on], V, dV * V)
    for k, i in enumerate(on):
        ci = c[i]
        if kind[i] == BOUNDARY:
            Z[ci] = lam2[k]
            zscale[ci] = rscale[ci - 1] = ls
        else:
            Z[ci], Z[ci + 1] = s[i], lam2[k]
            zscale[ci], zscale[ci + 1] = pd.length / prob.M, ls
            rscale[ci - 1], rscale[ci] = {ENTRY: (V[k], us), EXIT: (ls, ls)}.get(kind[i],
                                                                                (ls, us))
    s_m = prob.nodes[-1][0]
    rscale[-2], rscale[-1] = seed.sd(s_m), ls
    # lam1 at both ends: each end segment alone brought to the seed's speed at its junction;
    # at a singular end, lam2 whose interior control is the seed's (the control is
    # continuous through a singular point, on its torque bound and at the minimiser of H)
    for col, seg, s_j, end in ((0, 0, prob.nodes[0][0], prob.start),
                               (prob.nz - 1, prob.M - 1, s_m, prob.end)):
        if end is None:
            Z[col] = _end_lam1(prob, Z, col, seg, seed.sd(s_j))
            zscale[col] = abs(Z[col]) + 1e-9
        else:
            Z[col], zscale[col] = lam2_of_control(pd, eps2, end[0], end[1], seed.u(end[0])), ls
    return Z, zscale, rscale


def _corners(prob, Z, short):
    """
    Each exit followed directly by an entry less than ``short`` after it (a corner: no
    junction between them, closer than the seed resolves) placed where the optimum has
    it, in Z: the interior motion from an exit at s_x is fixed by
    s_x (on the boundary, lam2 the exit's, lam1 from H = 0), so the exit is the s_x from
    which that motion touches the next boundary tangentially, the entry where it does.
    Near the time optimum the two are close, below the seed's resolution (on the Panda's
    20-waypoint walk at eps^2 = 1e-5, a path 9.0 long, the optimum's gaps are 0.010-0.013
    and the 150-interval seed's 0.075-0.077, 6-7 times as wide), and Newton from the
    seed's gap wanders off.

    Brent's method on s_x between the junction before the exit and half way from the entry
    to the junction after it, for a zero of the largest sd / V_next - 1 of the motion from
    s_x (CORNER_POINTS points up to that junction, the largest at the vertex of a parabola
    through the largest point and its neighbours); the entry at that vertex.

    Closer to the time optimum (the SO-100, whose torque limits are large against its
    inertia, at eps^2 = 1e-4) the interior control leaves the boundary's within a sliver
    of path and runs on to a torque limit: the optimum's gaps are 2e-7 to 1e-6 of s on a
    path 2.6 long, its 150-interval seed's 0.028, and the motion from any
    exit braked to rest before the first of those points, so that no exit had a margin and
    Newton started from the seed's gap, whose segments stop (every seed segment there
    failed after 6 refinements). Where the even points give no sign change, the points are
    placed at distances from the exit that grow by CORNER_CLOSE, the first
    CORNER_CLOSE^-(CORNER_POINTS - 1) of the way, a motion that came to rest counts as
    below the boundary (margin -1), and the entry is the point of the largest margin
    (Newton places it). A corner without a sign change either way is left as the seed
    has it. Returns the exits (junction indices) of the corners between two arcs of the
    same joint whose motion from the latest exit stays below the boundary: there the
    optimum rides on through the seed's dip.
    """
    through = []
    for i in range(1, prob.M - 2):
        (_, k_x, j_a), (_, k_e, j_b) = prob.nodes[i - 1], prob.nodes[i]
        if k_x != EXIT or k_e != ENTRY:
            continue
        lo = prob.position(i - 1, Z) if i > 1 else _span(prob.pd, prob.start, None)[0]
        s_e = prob.position(i + 1, Z)
        if s_e - prob.position(i, Z) > short:
            continue
        far = prob.position(i + 2, Z)
        hi = s_e + 0.5 * (far - s_e)
        a, b = lo + 1e-9 * prob.pd.length, hi
        close = False
        top_a, top_b = (_corner_margin(prob, j_a, j_b, x, far)[0] for x in (a, b))
        if not (top_a < 0.0 < top_b):
            if j_a == j_b and top_b <= 0.0:
                through.append(i)
                continue
            close = True
            top_a, top_b = (_corner_margin(prob, j_a, j_b, x, far, close)[0] for x in (a, b))
            if not (top_a < 0.0 < top_b):
                continue
        try:
            x = brentq(lambda x: _corner_margin(prob, j_a, j_b, x, far, close)[0], a, b,
                       xtol=1e-12 * prob.pd.length, maxiter=CORNER_ITERATIONS)
        except (ValueError, RuntimeError):       # nan on the way, or no convergence
            continue
        _, where, lam2 = _corner_margin(prob, j_a, j_b, x, far, close)
        (cx, _), (ce, _) = prob.cols[i - 1], prob.cols[i]
        Z[cx], Z[cx + 1], Z[ce] = x, lam2, where
    return through


def _corner_margin(prob, j_a, j_b, s_x, far, close=False):
    """
    The interior motion leaving joint j_a's boundary at s_x (lam2 the exit's: its interior
    control is the boundary's), compared with joint j_b's boundary at CORNER_POINTS
    points up to far (one shot, cut at each: _Problem.exit_chain): (largest sd / V_b - 1
    and where, both at the vertex of a parabola through the largest point and its
    neighbours, lam2 at the exit); nan where no point is reached. close: the points at
    distances growing by CORNER_CLOSE up to far, -1 where the motion came to rest before
    a point, the largest point itself (see _corners).
    """
    pd = prob.pd
    V, dV = K.boundary(pd.s, pd.coef, prob.vst, j_a, s_x)
    lam2 = lam2_of_control(pd, prob.eps2, s_x, V, dV * V)
    n = CORNER_POINTS
    if close:
        at = s_x + (far - s_x) * CORNER_CLOSE ** (np.arange(n) - (n - 1.0))
    else:
        at = s_x + (far - s_x) * np.arange(1, n + 1) / n
    out = prob.exit_chain(j_a, s_x, lam2, at)
    Vb = boundaries(pd, j_b, at)[0]
    margin = np.where(prob.reached(out), out[:, 2] / Vb - 1.0, np.nan)
    if close:
        rest = (out[:, 0] == K.STOPPED) & np.all(np.isfinite(out), axis=1)
        margin = np.where(rest, -1.0, margin)
    if np.all(np.isnan(margin)):
        return np.nan, np.nan, lam2
    k = int(np.nanargmax(margin))
    top, where = margin[k], at[k]
    if not close and 0 < k < n - 1 and np.all(np.isfinite(margin[k - 1:k + 2])):
        m0, m1, m2 = margin[k - 1:k + 2]
        curv = m0 - 2.0 * m1 + m2
        if curv < 0.0:
            where += 0.5 * (m0 - m2) / curv * (at[1] - at[0])
            top = m1 - 0.125 * (m2 - m0) ** 2 / curv
    return float(top), float(where), lam2


def _end_lam1(prob, Z, col, seg, sd_target):
    """
    lam1 of an end segment (from rest) that reaches its junction at sd_target. Where the
    segment arrives at the same speed for every lam1 tried (it rides a torque limit from
    rest to the junction: the seed's speed, 0.2 % above that at eps^2 = 1e-5 on the
    UR5's 5-waypoint sine path, is beyond its reach), the first of them: its lam1 is
    then Newton's to find, from the costate rows.
    """
    T = prob.dt * prob.max_steps / 3.0
    guess = 2.0 * (prob.lam2_0 if seg == 0 else prob.lam2_T) / max(T, 1e-9)
    one = tuple(v[seg:seg + 1].copy() for v in prob.arrays(Z))

    def f(x):
        one[6][0] = x                   # lam1 of the segment from rest
        row = prob.shoot(one, soft=False)[0]
        if row[0] == K.PASSED_END and np.isfinite(row[2]):
            return row[2] / sd_target - 1.0
        return -1.0 if row[0] == K.STOPPED else 1.0
    a, fa = guess, f(guess)
    step = 0.05 * abs(guess) + 1e-9
    flat, first = 0, guess       # the run of equal arrivals, and where it starts
    for _ in range(60):
        b = a + step if fa < 0 else a - step
        fb = f(b)
        if (fb > 0) != (fa > 0):
            return brentq(f, min(a, b), max(a, b), xtol=1e-12 * (abs(a) + 1e-12), maxiter=100)
        flat, first = (flat + 1, first) if fb == fa else (0, b)
        if flat == FLAT_TRIES and -1.0 < fb < 0.0:
            return first
        a, fa = b, fb
        step *= 2.0
    raise PmpFailure("no lam1 brings an end segment to the seed's speed")


def _newton(prob, Z, zscale, rscale, tol, J=None, max_iter=25, keep_junctions=False,
            stall=0.0):
    """
    Damped Newton on the junction conditions; returns (prob, Z, zscale, rscale, J,
    arrivals, merit). A given J serves the first step, and every Jacobian the next steps
    while the merit falls by at least CHORD_RATE a step (a Jacobian costs two shots of
    each segment per unknown, a step about one): max_iter bounds the Jacobians after
    the merit last halved (far from the solution the damped steps can be short for many
    iterations, each still descending: the built-in arm's 30-waypoint walk at eps = 0.1
    halves its merit every 2-8 Jacobians from 2.2 and converges after 34), and
    NEWTON_MOST max_iter all of them. Where an
    entry or exit heads for a fixed or boundary junction next to it (it would meet it
    within DROP_ROOM of the step), that junction is removed, its two segments made one,
    and so are an arc's entry and exit that head for each other, and the exit and entry
    of a dip between two arcs of one joint (the problem returned is then a new one); not
    with keep_junctions (a warm start keeps them). Below a merit of stall, an iterate from
    which no step descends, or after a step that did not halve the merit, is returned as
    it is (the noise floor of the shots).
    """
    R, out = prob.residual(Z)
    if R is None:
        raise PmpFailure('a segment of the starting guess does not reach its end')
    last, jacobians, since, mark = None, 0, 0, np.inf
    # steps on a kept Jacobian follow a fall of the merit by CHORD_RATE at least: a few
    # between two new ones at most, so 3 NEWTON_MOST max_iter steps is no bound in practice
    for it in range(3 * NEWTON_MOST * max_iter):
        merit = float(np.max(np.abs(R / rscale)))
        if merit < tol or (merit < stall and last is not None and merit > 0.5 * last):
            return prob, Z, zscale, rscale, J, out, merit
        if merit < 0.5 * mark:        # progress: max_iter more Jacobians from here
            since, mark = 0, merit
        stale = J is not None and (it == 0 or merit < CHORD_RATE * last)
        last = merit
        step = _descent(prob, Z, R, J, rscale, not keep_junctions) if stale else None
        if step is None:          # no Jacobian yet, or the kept one no longer serves
            if since == max_iter or jacobians == NEWTON_MOST * max_iter:
                break
            J, jacobians, since = prob.jacobian(Z, out, R, zscale), jacobians + 1, since + 1
            step = _descent(prob, Z, R, J, rscale, not keep_junctions)
        if isinstance(step, _Remove):
            new, keep = prob.without(*step)
            Rn, out_n = new.residual(Z[keep])
            if Rn is not None:
                prob, Z, zscale, rscale, R, out, J = (new, Z[keep], zscale[keep],
                                                      rscale[keep], Rn, out_n, None)
                continue
            # the joined segment does not reach its end: the step with the junction kept
            step = _descent(prob, Z, R, J, rscale, drop=False)
        if step is None:
            if merit < stall:
                return prob, Z, zscale, rscale, J, out, merit
            raise _failure(prob, Z, f'Newton found no descent at iteration {it} (junction '
                           f'residual {merit:.2e})')
        Z, R, out = step
    raise _failure(prob, Z, f'no convergence in {jacobians} Newton iterations (the last '
                   f'{since} without halving the junction residual)')


def _above_curve(prob, strict):
    """The path parameters where the strict shots (rows as _Problem.shoot's) left the
    admissible region (above the maximum velocity curve; the last one is backward)."""
    s = strict[:, 1].copy()
    s[-1] = prob.pd.length - s[-1]
    return list(s[strict[:, 0] == K.ABOVE_MVC])


def _failure(prob, Z, reason):
    """PmpFailure(reason) with above: where the strict shots of Z leave the admissible
    region (_above_curve)."""
    exc = PmpFailure(reason)
    exc.above = _above_curve(prob, prob.shoot(prob.arrays(Z), soft=False))
    return exc


class _Remove(tuple):
    """Junctions for _newton to remove."""


def _descent(prob, Z, R, J, rscale, drop=True):
    """
    (Z, R, arrivals) after a damped Newton step on J that lowers |R / rscale|, None if
    there is none, or (if drop) the junctions to remove (a _Remove; _Problem.room): an
    arc that the step would shrink to nothing, or a dip between two arcs of one joint
    that it would close, within DROP_ROOM of its length; else a fixed or boundary
    junction that it would take an entry or exit onto within DROP_ROOM.
    """
    with warnings.catch_warnings():
        warnings.simplefilter('error', MatrixRankWarning)
        try:
            step = spsolve(J, -R)
        except (MatrixRankWarning, RuntimeError):    # singular (SuperLU: "failed to factorize")
            return None
    if not np.all(np.isfinite(step)):
        return None
    norm0 = np.linalg.norm(R / rscale)
    # entries and exits kept in order (an arc or a corner would run backwards): at most
    # 0.9 of the step that would bring one onto another; an entry or exit that would reach
    # a fixed or boundary junction within DROP_ROOM of the step: that junction removed
    alpha, pair, blocking, beta = prob.room(Z, step)
    if drop and pair is not None and alpha < DROP_ROOM:
        return _Remove(pair)
    if drop and blocking is not None and beta < DROP_ROOM:
        return _Remove((blocking,))
    alpha = min(1.0, 0.9 * alpha)
    for _ in range(12):
        Zn = Z + alpha * step
        Rn, out_n = prob.residual(Zn)
        # a trial far off can overflow the norm: inf, a step not taken
        with np.errstate(over='ignore'):
            if Rn is not None and np.linalg.norm(Rn / rscale) < norm0 * (1.0 - 1e-4 * alpha):
                return Zn, Rn, out_n
        alpha *= 0.5
    return None


def solve(pd, eps2, guess, arcs, n_seg=64, n_steps=2000, deadline=None, tol=1e-6,
          max_refine=6, singular=(), torque=False):
    """
    The optimum by multiple shooting from the grid motion ``guess`` (a coarse direct
    solution) with its velocity arcs ``arcs`` [(s_first, s_last, joint)]: Newton on a
    quarter of the steps, then on all (step T / n_steps, T the seed's duration; shorter
    where the kernel's error control asks). Returns a PmpSolution; raises PmpFailure.

    singular: singular points the optimum may pass through (singular_points), and touch
    points of the maximum velocity curve (touch_points, joint -1): the path is cut there
    into pieces solved one by one, each from and to its ends' states. Where the pieces show
    that the optimum passes below a point, it is solved again without that cut (not
    without the last touch point: PmpFailure, the caller has solved it without them).

    torque: the segments of fixed junctions inside the seed's torque-limit arcs
    (torque_runs) are forced onto that torque bound: the state there does not depend on
    the costates, and near the time optimum the interior control is so sensitive to lam2
    that the unforced segments' iterates jump from one limit to the other (the arc's exit
    is then in the segment of the last junction inside it, which is not forced). After
    convergence each forced segment's multiplier is checked (the interior control beyond
    the bound); where it is not, that segment is solved again unforced.
    """
    arcs = solved_arcs(guess, arcs)
    singular = list(singular)
    runs = torque_runs(pd, guess) if torque else None
    if torque and not runs:
        raise PmpFailure('the seed has no torque-limit arcs')
    pieces = {}     # the pieces solved so far, for the solves after a cut is dropped
    while True:
        try:
            return _solve_cut(pd, eps2, guess, arcs, n_seg, n_steps, deadline, tol, max_refine,
                              singular, runs, pieces)
        except _NotThrough as exc:
            touch = singular[exc.index][3] < 0
            del singular[exc.index]
            if touch and not any(p[3] < 0 for p in singular):
                # the caller has solved it without the touch points (ladder._from_seed)
                raise PmpFailure('the optimum passes below the maximum velocity curve where '
                                 'it was cut at its touch points') from None
        except _AtPoint as exc:
            if singular[exc.index][3] < 0:      # a touch point (touch_points)
                raise PmpFailure(f'the piece {"from" if exc.after else "to"} the touch of '
                                 'the maximum velocity curve at s = '
                                 f'{singular[exc.index][0]:.4g}: {exc}') from None
            # a ride of the limit shorter than the seed's interval next to the point: the
            # piece from (or to) the point itself was a shot through it, which cannot be
            # steered; solved again with the limit ridden on that side too
            point = list(singular[exc.index])
            point[5 if exc.after else 4] = True
            singular[exc.index] = tuple(point)


def solved_arcs(guess, arcs):
    """The velocity arcs of the seed guess as the pieces start from them: a touch of the
    seed (an arc of one node) is where a short ride of the limit is, shorter than the seed
    resolves, or none: it starts as an arc of half a seed interval either side (_new_arc),
    so that it is not solved once without it first (a solve that breaks the limit there,
    after which _piece adds the arc); where the optimum does not ride it, Newton takes its
    entry and exit to each other and removes them (_descent). Sorted, overlaps merged."""
    h = float(np.max(np.diff(guess.s)))
    ridden = [(a, b, j) for a, b, j in arcs if b > a]
    for a, b, j in arcs:
        if b == a:
            ridden.append(_new_arc(ridden, a, j, 0.5 * h))
    return _merged(ridden)


def passes_through(point, left, left_arc, right, right_arc):
    """
    Whether the optimum passes the singular point (singular_points) as the pieces either
    side of it do, from their costates lam2 left (arriving) and right (leaving) and their
    arcs there. The costate jump through the point, lam2 before - lam2 after, is >= 0 where
    the optimum is as fast as it can be there (a higher speed would lower the cost), as at
    the entry of a velocity boundary; and it passes the point on the singular slope only
    where it rides the torque limit next to it on one side at least: with interior arcs on
    both sides the pieces' ends on the slope are two more constraints, and the jump their
    sum (the built-in arm's 60-waypoint walk, seed 1, at eps = 0.1 was planned through such
    a cut 1.1e-3 above the optimum, which passes below the point).
    """
    if left - right < -1e-9 * (abs(left) + abs(right)):
        return False
    return point[3] < 0 or left_arc in (K.UPPER, K.LOWER) or right_arc in (K.UPPER, K.LOWER)


class _AtPoint(PmpFailure):
    """A piece that starts (after) or ends (not after) at singular point index itself, where
    the seed does not ride its limit, failed."""

    def __init__(self, index, after, reason):
        super().__init__(reason)
        self.index, self.after = index, after


class _NotThrough(PmpFailure):
    """The optimum passes below singular point index (the cost falls with a lower speed
    there)."""

    def __init__(self, index):
        super().__init__(f'the optimum does not pass through singular point {index}')
        self.index = index


def _solve_cut(pd, eps2, guess, arcs, n_seg, n_steps, deadline, tol, max_refine, singular,
               runs=None, pieces=None):
    """solve, cut at every point of singular. pieces: a dict of the pieces solved before
    (answers and failures) by their ends, arcs and segments, filled in: a piece between
    the same two cuts is the same problem after another cut is dropped or changed (the
    TIAGo's 40-waypoint walk, seed 1, at eps^2 = 1e-2 solved each of its pieces three
    times)."""
    pieces = {} if pieces is None else pieces
    h = float(np.max(np.diff(guess.s)))
    # the pieces end and start SINGULAR_OFFSET (of the path's length) before and after each
    # singular point, on its singular slope, and a bridge joins them
    d = SINGULAR_OFFSET * pd.length
    sides = [_singular_state(p, -d if p[4] else 0.0) for p in singular]
    ends = [None] + [_singular_state(p, d if p[5] else 0.0) for p in singular]
    sides.append(None)
    parts, hmax, merit, shots, M, n_arcs = [], 0.0, 0.0, 0, 0, 0
    for k, (start, end) in enumerate(zip(ends, sides)):
        s_a, s_b = _span(pd, start, end)
        n_piece, piece = piece_of(guess, arcs, n_seg, s_a, s_b)
        n_piece = n_piece if singular else n_seg        # (the whole path: s_a, s_b its ends)
        key = (start, end, tuple(piece), n_piece)
        if key not in pieces:
            try:
                pieces[key] = _piece(pd, eps2, guess, piece, h, n_piece, n_steps, deadline,
                                     tol, max_refine, start, end, runs)
            except PmpFailure as exc:
                pieces[key] = exc
        try:
            if isinstance(pieces[key], PmpFailure):
                raise pieces[key]
            prob, Z, out, pmerit, warm, pparts, phmax = pieces[key]
        except PmpFailure as exc:
            # where the seed does not ride the limit on a side of a point, the piece starts or
            # ends at the point itself; the optimum may still ride it there, for less than a
            # seed interval (the Panda's 10-waypoint walk at 1e-5, for 0.021 after s = 3.16, the
            # 150-interval seed's next grid point 0.035 after it)
            if k and not singular[k - 1][5]:
                raise _AtPoint(k - 1, True, str(exc)) from None
            if k < len(singular) and not singular[k][4]:
                raise _AtPoint(k, False, str(exc)) from None
            raise
        if k:
            if not passes_through(singular[k - 1], left, left_arc, Z[0], pparts[0][4][0]):
                raise _NotThrough(k - 1)
            if start[0] > sides[k - 1][0]:
                parts.append(_bridge(pd, eps2, singular[k - 1], sides[k - 1][0], start[0]))
        left, left_arc = Z[-1], pparts[-1][4][-1]
        parts += pparts
        hmax, merit = max(hmax, phmax), max(merit, pmerit)
        shots, M = shots + prob.shots, M + prob.M
        n_arcs += _entries(prob)
        if k == 0:
            lam1 = float(Z[0])
    sol = PmpSolution(motion=shot_motion(pd, eps2, *join(parts)), lam1=lam1,
                      lam2=prob.lam2_0, residual=merit, max_abs_H=hmax, shots=shots,
                      method=_method(M, n_arcs, singular))
    sol.restart = None if singular else warm
    return sol


def piece_of(guess, arcs, n_seg, s_a, s_b):
    """(segments, arcs) of the piece from s_a to s_b of a path whose seed guess gets n_seg
    segments: its share of the seed's time (at least 8), and the arcs clipped to it."""
    n = max(8, int(round(n_seg * np.ptp(np.interp([s_a, s_b], guess.s, guess.t)) /
                         guess.duration)))
    return n, [(max(a, s_a), min(b, s_b), j) for a, b, j in arcs if a < s_b and b > s_a]


def _span(pd, start, end):
    """(s_a, s_b) of a piece from start to end ((s, sd), or None: the path's ends)."""
    return 0.0 if start is None else start[0], pd.length if end is None else end[0]


def _singular_state(point, ds):
    """(s, sd) ds from the singular point (s*, x*, u*, ...), on its singular slope."""
    s, x, u = point[:3]
    return s + ds, float(np.sqrt(x + 2.0 * u * ds))


def _bridge(pd, eps2, point, s_a, s_b):
    """
    The motion from s_a to s_b around the singular point, as a recorded piece for
    common.join: on the singular slope (x = x* + 2 u* (s - s*), sdd = u*), at BRIDGE_NODES
    nodes, each with the costates whose interior control is u* (H = 0).
    """
    s_star, x_star, u_star = point[:3]
    s = np.linspace(s_a, s_b, BRIDGE_NODES)
    sd = np.sqrt(x_star + 2.0 * u_star * (s - s_star))
    t = np.concatenate([[0.0], np.cumsum(2.0 * np.diff(s) / (sd[:-1] + sd[1:]))])
    m, b, g = pd.evaluate(s)
    tau = m * u_star + b * (sd ** 2)[:, None] + g
    tt = np.sum(tau ** 2, axis=1)
    lam2 = -2.0 * eps2 * np.sum(m * tau, axis=1)          # dH/du = 0
    lam1 = -(1.0 + eps2 * tt + lam2 * u_star) / sd         # H = 0
    E = np.concatenate([[0.0], np.cumsum(0.5 * (tt[:-1] + tt[1:]) * np.diff(t))])
    y = np.column_stack([s, sd, lam1, lam2, E])
    u = np.full(len(s), u_star)
    dy = np.column_stack([sd, u, np.zeros(len(s)), np.zeros(len(s)), tt])
    return t, y, dy, u, np.full(len(s), K.BRIDGE), np.zeros(len(s)), -1


def _piece(pd, eps2, guess, arcs, h, n_seg, n_steps, deadline, tol, max_refine, start, end,
           runs=None):
    """
    One piece of the path (from start to end, None: rest): (problem, Z, arrivals, merit,
    Warm, parts, max |H|). Velocity arcs are added where its motion breaks a limit, and
    an arc whose control passes a torque limit before it exits gets its exit there.
    """
    tried, unforced = [], []
    # with torque runs: a velocity arc of the seed whose last node is on a torque-limit run
    # exits onto that limit
    limit_exits = {} if runs is None else {
        (j, b): EXIT_HI if side > 0 else EXIT_LO for a, b, j in arcs
        for r_a, r_b, side in runs if r_a <= b < r_b}
    derived = dict(limit_exits)
    for _ in range(4 if runs is None else 8):
        merged = _merged(arcs)
        try:
            prob, Z, out, merit, warm = _solve_arcs(pd, eps2, guess, merged, n_seg, n_steps,
                                                    deadline, tol, max_refine, start, end,
                                                    limit_exits, runs, unforced)
        except PmpFailure:
            # an exit onto a torque limit taken from the seed's runs where the optimum
            # leaves the boundary onto a short interior arc first (shorter than a seed
            # interval): those exits have no root nearby; once more with plain exits
            if not derived:
                raise
            limit_exits = {k: v for k, v in limit_exits.items() if k not in derived}
            derived = {}
            tried.append('plain exits')
            continue
        if not prob.ordered(Z):
            # an entry or exit moved onto or past a neighbouring junction (Newton's iterates
            # may; a motion, whose segments would run backwards, may not): the arcs where
            # they converged (in the order of merged), the junctions placed again around them
            moved = _moved_arcs(prob, Z)
            if moved == merged:
                raise PmpFailure('an entry or exit of a velocity boundary arc moves past a '
                                 'neighbouring junction')
            limit_exits = {(j, b_new): limit_exits[(j, b)]
                           for (_, b, j), (_, b_new, _) in zip(merged, moved)
                           if (j, b) in limit_exits}
            arcs = moved
            tried.append('arcs moved')
            continue
        try:
            parts, hmax = _strict_parts(prob, Z, out, warm.u_scale)
        except _Unforce as exc:
            unforced += exc.spans
            tried.append(f'{len(exc.spans)} segments unforced')
            continue
        except _Inadmissible as exc:
            exits = _limit_exits(prob, Z, exc.segments)
            if not exits or not exits.keys() - limit_exits.keys():
                raise
            limit_exits.update(exits)
            tried.append(f'{len(exits)} exits onto torque limits')
            continue
        over = parts_over(pd, eps2, parts, tol)
        if not over:
            return prob, Z, out, merit, warm, parts, hmax
        # the optimum rides limits the seed did not: add those arcs and solve again
        for s, joint in over:
            tried.append(f'{joint} at s = {s:.4g}')
            arcs = arcs + [_new_arc(arcs, s, joint, h)]
    raise PmpFailure('no admissible motion after ' + ', '.join(tried))


def parts_over(pd, eps2, parts, tol):
    """Where the motion of the recorded segments parts (for common.join) breaks velocity
    limits, between its nodes too: velocity_excesses."""
    *nodes, bjoint = join(parts)
    return velocity_excesses(pd, between_nodes(ShotMotion(*nodes, pd, eps2, bjoint), pd), tol)


def _moved_arcs(prob, Z):
    """The velocity arcs [(s_in, s_out, joint)] of prob, at their entries and exits at Z."""
    arcs = []
    for i, (_, kind, j) in enumerate(prob.nodes[:-1], start=1):
        if kind == ENTRY:
            arcs.append([prob.position(i, Z), None, j])
        elif kind in EXITS:
            next(a for a in reversed(arcs) if a[2] == j and a[1] is None)[1] = \
                prob.position(i, Z)
    return [tuple(a) for a in arcs]


def _limit_exits(prob, Z, segments):
    """
    {(joint, s_last of its seed arc): EXIT_HI or EXIT_LO} for the segments that ride a
    velocity boundary into an exit and leave the torque limits on the way: the boundary's
    control at the converged exit beyond the upper or lower limit.
    """
    found = {}
    for i in segments:
        if i >= len(prob.nodes) or prob.nodes[i][1] != EXIT:
            continue
        s0, _, j = prob.nodes[i]
        s = prob.position(i + 1, Z)
        V, dV = K.boundary(prob.pd.s, prob.pd.coef, prob.vst, j, s)
        lo, hi = torque_bounds(prob.pd, s, V)
        u = dV * V
        found[(j, s0)] = EXIT_HI if u - hi > lo - u else EXIT_LO
    return found


def _new_arc(arcs, s, joint, h):
    """
    The arc of joint's velocity limit to add where the motion breaks it at s: s +- h,
    but clear of the arcs of other joints (half an h, or half way to s, from their ends):
    overlapping, it would enter joint's boundary while the motion still rides another's
    (a corner, which the junctions do not model).
    """
    lo, hi = s - h, s + h
    for a, b, j in arcs:
        if j == joint or b <= lo or a >= hi or a < s < b:
            continue
        if b <= s:
            lo = max(lo, min(b + 0.5 * h, 0.5 * (b + s)))
        else:
            hi = min(hi, max(a - 0.5 * h, 0.5 * (a + s)))
    return lo, hi, joint


def _ridden_through(arcs, exits):
    """arcs (sorted, merged) with each arc whose exit node (s_last, kind, joint) is in
    exits joined to the next arc of the same joint."""
    out = list(arcs)
    for s_x, _, j in exits:
        k = next((k for k, (_, b, jk) in enumerate(out) if b == s_x and jk == j), None)
        n = None if k is None else next((n for n in range(k + 1, len(out))
                                         if out[n][2] == j), None)
        if n is not None:
            out[k:n + 1] = [(out[k][0], out[n][1], j)] + out[k + 1:n]
    return _merged(out)


def _merged(arcs):
    """Arcs sorted by s, overlapping ones of the same joint merged."""
    out = []
    for a, b, j in sorted(arcs):
        if out and out[-1][2] == j and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(b, out[-1][1]), j)
        else:
            out.append((a, b, j))
    return out


def _solve_arcs(pd, eps2, guess, arcs, n_seg, n_steps, deadline, tol, max_refine,
                start=None, end=None, limit_exits=None, runs=None, unforced=()):
    """Newton on the junctions of one piece: (problem, Z, arrivals, merit, Warm); runs,
    unforced: see solve (torque) and _forced."""
    seed = _Seed(guess, arcs)
    rpd = pd.reversed()
    T = guess.duration
    s_a, s_b = _span(pd, start, end)
    singular = (start is not None, end is not None)
    nodes = _place(pd, seed, n_seg, s_a, s_b, limit_exits, singular)
    refined = 0
    while True:
        if runs is not None:
            nodes = _forced(nodes, runs, seed.h, unforced)
        prob = _Problem(pd, rpd, eps2, nodes, T / max(n_steps // 4, 100), 3 * n_steps + 100,
                        deadline, start, end)
        Z, zscale, rscale = _initial(prob, seed)
        through = _corners(prob, Z, 2.0 * seed.h)
        joined = _ridden_through(arcs, [prob.nodes[i - 1] for i in through])
        if joined != arcs:
            # a dip of the seed between two arcs of one joint that the optimum rides through
            arcs, seed = joined, _Seed(guess, joined)
            nodes = _place(pd, seed, n_seg, s_a, s_b, limit_exits, singular)
            continue
        ok = prob.reached(prob.shoot(prob.arrays(Z)))
        if np.all(ok):
            break
        if refined == max_refine:
            raise PmpFailure(f'segments of the seed still fail after {max_refine} refinements')
        refined += 1
        nodes = _split(seed, nodes, np.flatnonzero(~ok), s_a, s_b)
    # the coarse pass starts the fine one: where its Newton stalls below COARSE_NOISE tol
    # (on the noise of its coarser steps: the UR5's 1000-waypoint sine path at 1e-3, 6e-8
    # against its 1e-8; a piece of the Baxter's 4-waypoint walk, seed 1, at 1e-5, 1.7e-5),
    # the fine pass goes on from there; it stops the same way on its own steps' noise
    # below tol (the built-in arm's 0.02 rad 200-waypoint walk at eps^2 = 0.1: 2.2e-7 after
    # two steps, where eight more Jacobians went on to 1.03e-7)
    prob, Z, zscale, rscale, J, out, _ = _newton(prob, Z, zscale, rscale, 1e-2 * tol,
                                                 stall=COARSE_NOISE * tol)
    prob.dt = T / n_steps
    prob, Z, zscale, rscale, J, out, merit = _newton(prob, Z, zscale, rscale, 1e-3 * tol, J=J,
                                                     stall=tol)
    ls = lam2_scale(pd, eps2, seed.u_scale)
    # a warm start at another eps starts unforced (there the torque arcs are others; a
    # forced junction's unknowns are a fixed one's)
    nodes = [(s, FIXED if kind in FIXEDS else kind, j) for s, kind, j in prob.nodes]
    warm = Warm(nodes=nodes, Z=Z, J=J, zscale=zscale, rscale=rscale, lam2_z=zscale == ls,
                lam2_r=rscale == ls, T=T, eps2=eps2, u_scale=seed.u_scale)
    return prob, Z, out, merit, warm


@dataclass
class Warm:
    """
    A converged multiple-shooting solution, to start the same path at another eps from:
    its junctions, unknowns, Jacobian and scales (lam2_z, lam2_r: the unknowns and
    residual rows scaled like lam2, that is with eps^2), the seed's duration T and
    largest control u_scale.
    """

    nodes: list
    Z: np.ndarray
    J: object
    zscale: np.ndarray
    rscale: np.ndarray
    lam2_z: np.ndarray
    lam2_r: np.ndarray
    T: float
    eps2: float
    u_scale: float


def resolve(pd, eps2, warm, n_steps=2000, deadline=None, tol=1e-6):
    """
    The optimum at eps2 from ``warm``, the solution of the same path at a nearby eps: the
    same junctions, its unknowns (lam2 scaled with eps^2) and Newton from its Jacobian
    (what the time_factor search needs between its plans). PmpFailure where that does not
    converge to an admissible motion; the velocity limits are the caller's to check.
    """
    return _finish(*again(pd, pd.reversed(), eps2, warm, n_steps, deadline, tol))


def _fine(pd, rpd, eps2, nodes, T, n_steps, deadline, start=None, end=None):
    """The _Problem of nodes with the fine pass's steps: T / n_steps (T the seed's
    duration), at most 3 n_steps + 100 a segment (the coarse pass's cap, _solve_arcs)."""
    return _Problem(pd, rpd, eps2, nodes, T / n_steps, 3 * n_steps + 100, deadline, start,
                    end)


def again(pd, rpd, eps2, warm, n_steps, deadline, tol, start=None, end=None):
    """
    Newton from ``warm`` (a converged Warm) on the same junctions, at eps2 (its unknowns
    and scales that go with lam2 scaled by eps2 / warm.eps2) and from start to end (a
    piece's end states, as _Problem's; None: rest): (problem, Z, arrivals, merit, Warm).
    rpd: pd.reversed(). PmpFailure where Newton does not converge.
    """
    k = eps2 / warm.eps2
    prob = _fine(pd, rpd, eps2, warm.nodes, warm.T, n_steps, deadline, start, end)
    zscale = np.where(warm.lam2_z, k * warm.zscale, warm.zscale)
    rscale = np.where(warm.lam2_r, k * warm.rscale, warm.rscale)
    Z = np.where(warm.lam2_z, k * warm.Z, warm.Z)
    prob, Z, zscale, rscale, J, out, merit = _newton(prob, Z, zscale, rscale, 1e-3 * tol,
                                                     J=warm.J, keep_junctions=True, stall=tol)
    return prob, Z, out, merit, replace(warm, Z=Z, J=J, zscale=zscale, rscale=rscale,
                                        eps2=eps2)


def end_slopes(pd, rpd, eps2, warm, n_steps, deadline, start, end, fresh=False):
    """
    The slopes of a converged piece's end costates in its end speeds: S (2, 2), S[i, j] =
    d(Z[0], Z[-1])[i] / d(sd at start, sd at end)[j] (lam2 at either end where it starts or
    ends at a state; a column of zeros for an end at rest), by the implicit function
    theorem on its junction conditions F(Z; sd_a, sd_b) = 0: dZ = -F_Z^-1 dF/dsd. dF/dsd
    are finite differences of the shots from the two ends (segment 0 and the backward
    segment M-1: no other row depends on them); F_Z is warm's Jacobian (the last one its
    Newton used, at a nearby iterate), or (fresh) one at warm.Z. PmpFailure where a shot
    fails. warm: the converged Warm of the piece from start to end (again, _piece).
    """
    prob = _fine(pd, rpd, eps2, warm.nodes, warm.T, n_steps, deadline, start, end)
    Z = warm.Z
    R, out = prob.residual(Z)
    if R is None:
        raise PmpFailure('a segment of the converged piece does not reach its end')
    J = prob.jacobian(Z, out, R, warm.zscale) if fresh or warm.J is None else warm.J
    M = prob.M
    arrays = prob.arrays(Z)
    dF = np.zeros((prob.nz, 2))
    for j, (state, seg) in enumerate(((start, 0), (end, M - 1))):
        if state is None:
            continue
        h = _FD_STEP * state[1]
        moved = tuple(x[[seg]].copy() for x in arrays)
        moved[4][0] += h                     # a: the segment's start speed
        out_h = out.copy()
        out_h[seg] = prob.shoot(moved)[0]
        R_h, _ = prob.residual(Z, out_h)
        if R_h is None:
            raise PmpFailure('a shot from the piece\'s moved end fails')
        dF[:, j] = (R_h - R) / h
    with warnings.catch_warnings():
        warnings.simplefilter('error', MatrixRankWarning)
        try:
            dZ = -np.asarray(spsolve(J, dF)).reshape(prob.nz, 2)
        except (MatrixRankWarning, RuntimeError):
            raise PmpFailure('the piece\'s Jacobian is singular') from None
    S = dZ[[0, -1]]
    if not np.all(np.isfinite(S)):
        raise PmpFailure('the piece\'s end slopes are not finite')
    return S


def split_warm(warm, i):
    """
    The converged piece warm cut at its fixed junction i (2..M-2, junction i-1 fixed
    too): (left, right, (s_i, sd_i)), the Warm of the piece up to junction i (its end state
    there, its meeting at junction i-1) and from it (its start state there, lam2 from
    junction i's unknown). Both are converged solutions of their pieces up to the
    difference of the segment from i-1 to i shot backwards instead of forwards.
    """
    nodes = warm.nodes
    if nodes[i - 1][1] != FIXED or nodes[i - 2][1] != FIXED:
        raise ValueError(f'junctions {i - 1} and {i} of the piece are not both fixed')
    first = _columns(nodes)[0]
    c_i, c_m = first[i - 1], first[i - 2]          # columns of junctions i and i-1
    nz = len(warm.Z)

    def cut(cols, rows, nodes_kept):
        return replace(warm, nodes=nodes_kept, Z=warm.Z[cols], J=None, zscale=warm.zscale[cols],
                       lam2_z=warm.lam2_z[cols], rscale=warm.rscale[rows],
                       lam2_r=warm.lam2_r[rows])

    left = cut(np.r_[0:c_m, c_i + 1], np.r_[0:c_m + 1], nodes[:i - 1])
    after = first[i]             # junction i+1's first column (lam1_T's for the meeting)
    right = cut(np.r_[c_i + 1, after:nz], np.r_[after - 1:nz], nodes[i:])
    return left, right, (float(nodes[i - 1][0]), float(warm.Z[c_i]))


def _finish(prob, Z, out, merit, warm):
    """The solution of a whole path (rest to rest) at the converged Z."""
    parts, hmax = _strict_parts(prob, Z, out, warm.u_scale)
    sol = PmpSolution(motion=shot_motion(prob.pd, prob.eps2, *join(parts)), lam1=float(Z[0]),
                      lam2=prob.lam2_0, residual=merit, max_abs_H=hmax, shots=prob.shots,
                      method=_method(prob.M, _entries(prob)))
    sol.restart = warm
    return sol


def _entries(prob):
    """How many velocity arcs prob enters."""
    return sum(1 for _, kind, _ in prob.nodes if kind == ENTRY)


def _method(segments, arcs, singular=()):
    """The strategy's name, with its segments, velocity arcs, singular points and touch
    points (of singular: those with joint -1, touch_points)."""
    touches = sum(1 for p in singular if p[3] < 0)
    points = len(singular) - touches
    return (f'multiple shooting ({segments} segments' + (f', {arcs} velocity arcs' if arcs else '')
            + (f', {points} singular points' if points else '')
            + (f', {touches} touches of the maximum velocity curve' if touches else '') + ')')


class _Inadmissible(PmpFailure):
    """The converged motion leaves the admissible region in the given segments."""

    def __init__(self, segments, above):
        super().__init__('the converged motion leaves the admissible region (above the '
                         'maximum velocity curve, or a velocity arc beyond a torque limit)')
        self.segments, self.above = segments, above


def _strict_parts(prob, Z, out, u_scale):
    """
    The recorded segments of the converged Z, once its shots hold without SOFT mode, their
    multipliers checked: (parts for common.join, max |H|).
    """
    arrays = prob.arrays(Z)
    strict = prob.shoot(arrays, soft=False, nodes=True)
    bad = (~prob.reached(strict)
           | ~np.all(np.isclose(strict[:, :6], out, rtol=1e-7, atol=0), axis=1))
    if np.any(bad):
        raise _Inadmissible(np.flatnonzero(bad), _above_curve(prob, strict[:, :6]))
    pd, eps2 = prob.pd, prob.eps2
    recs, ends = prob.record(arrays, strict[:, 6].astype(np.int64))
    # a forced segment with a negative multiplier first (it is solved again unforced),
    # then the first other failure
    parts, hmax, negative, failure = [], 0.0, [], None
    for i in range(prob.M):
        kind, back, joint = arrays[0][i], arrays[1][i], arrays[2][i]
        res, ss, l2 = ends[i, :10], ends[i, 10], ends[i, 11]
        if res[0] != strict[i, 0] or res[1] != strict[i, 6]:
            raise PmpFailure(f'the recorded shot of segment {i} is not the one shot before it')
        t, y, dy, u, arc, H = recs[i]
        hmax = max(hmax, float(np.max(np.abs(H))))
        if kind in (K.SEG_ENTRY, K.SEG_BOUNDARY) and failure is None:
            try:
                _check_multiplier(pd, eps2, y, joint, u_scale)
            except PmpFailure as exc:
                failure = exc
        if kind in (K.SEG_TORQUE_HI, K.SEG_TORQUE_LO) and not _bound_multiplier_ok(
                pd, eps2, y, u, 1.0 if kind == K.SEG_TORQUE_HI else -1.0, u_scale):
            negative.append((prob.nodes[i - 1][0], prob.nodes[i][0]))
        if kind == K.SEG_ENTRY and failure is None:
            eta = out[i - 1][5] - l2           # lam2 before the entry - lam2 after
            if eta < -1e-9 * (abs(l2) + abs(out[i - 1][5])):
                failure = PmpFailure(f'the velocity boundary arc of joint {joint} entered at '
                                     f's = {ss:.4g} has a negative jump ({eta:.3g}): the '
                                     'seed\'s arc structure is not the optimum\'s')
        if back:
            t, y, dy, u, arc = _forward_time(pd.length, t, y, dy, u, arc)
            H = H[::-1]
        parts.append((t, y, dy, u, arc, H, joint if kind in (K.SEG_ENTRY, K.SEG_BOUNDARY)
                      else _FORCED_CODE.get(kind, -1)))
    if negative:
        raise _Unforce(negative)
    if failure is not None:
        raise failure
    return parts, hmax


_FORCED_CODE = {K.SEG_TORQUE_HI: K.FORCED_HI, K.SEG_TORQUE_LO: K.FORCED_LO}


class _Unforce(PmpFailure):
    """Forced torque segments [(s_start, s_end)] whose multiplier is negative: the
    optimum leaves the bound there."""

    def __init__(self, spans):
        super().__init__('a segment forced onto a torque limit has a negative multiplier')
        self.spans = spans


def _bound_multiplier_ok(pd, eps2, y, u, side, u_scale):
    """Whether a segment forced onto the upper (side +1) or lower (-1) torque bound of sdd,
    its nodes y and controls u, has the interior control beyond that bound throughout (the
    bound's multiplier >= 0: the forced control is the minimiser of H)."""
    u_int = interior_control(pd, eps2, y[:, 0], y[:, 1], y[:, 3])
    return bool(np.min(side * (u_int - u)) >= -1e-6 * u_scale)


def _check_multiplier(pd, eps2, y, joint, u_scale):
    """Riding a velocity boundary needs the interior control at or above the boundary's."""
    s, sd = y[:, 0], y[:, 1]
    u_int = interior_control(pd, eps2, s, sd, y[:, 3])
    low = u_int - boundaries(pd, joint, s)[1] * sd
    if np.min(low) < -1e-6 * u_scale:
        k = int(np.argmin(low))
        raise PmpFailure(f'the velocity boundary arc of joint {joint} has a negative multiplier '
                         f'at s = {s[k]:.4g}: the seed\'s arc structure is not the optimum\'s')


def _forward_time(L, t, y, dy, u, arc):
    """A recorded backward segment (a forward shot on the reversed path) in forward time."""
    t = t[-1] - t[::-1]
    y, dy, u, arc = y[::-1].copy(), dy[::-1].copy(), u[::-1], arc[::-1].copy()
    y[:, 0] = L - y[:, 0]
    y[:, 3] = -y[:, 3]
    y[:, 4] = y[0, 4] - y[:, 4]
    dy[:, 1] = -dy[:, 1]
    dy[:, 2] = -dy[:, 2]
    up = arc == K.UPPER
    arc[arc == K.LOWER] = K.UPPER
    arc[up] = K.LOWER
    return t, y, dy, -u, arc


def join_warms(pd, rpd, eps2, warms, ends, n_steps, deadline):
    """
    The whole path's multiple-shooting problem made of the converged pieces of a path cut
    at free cuts, from rest to rest: warms, the Warm of each piece in order; ends, its
    (start, end) states ((s, sd) at a cut; None at rest: the first piece's start and the
    last one's end). Each cut becomes a fixed junction (its speed, and lam2 the next
    piece's at its start), and so does each piece's meeting but the last one's (its speed
    and lam2 those of the forward arrival there): the segment from a meeting to the cut,
    shot backwards in the piece, is shot forwards here. Returns (problem, Z, zscale,
    rscale, lam2_z, lam2_r); at converged pieces the residual left is the costate jump at
    each cut (and RK4's difference of the segments now shot forwards).
    """
    if ends[0][0] is not None or ends[-1][1] is not None:
        raise ValueError('the joined pieces must start and end at rest')
    nodes, Z, zs, rs, lz, lr = [], [], [], [], [], []
    last = len(warms) - 1
    for k, (w, (start, end)) in enumerate(zip(warms, ends)):
        if k == 0:
            Z.append(w.Z[:1]), zs.append(w.zscale[:1]), lz.append(w.lam2_z[:1])
        else:                                   # the cut: a fixed junction
            nodes.append((float(start[0]), FIXED, -1))
            Z.append([start[1], w.Z[0]]), zs.append([start[1], w.zscale[0]])
            rs.append([start[1], w.zscale[0]])
            lz.append([False, True]), lr.append([False, True])
        nodes += w.nodes
        Z.append(w.Z[1:-1]), zs.append(w.zscale[1:-1]), lz.append(w.lam2_z[1:-1])
        rs.append(w.rscale[:-2]), lr.append(w.lam2_r[:-2])
        rs.append(w.rscale[-2:]), lr.append(w.lam2_r[-2:])
        if k == last:
            Z.append(w.Z[-1:]), zs.append(w.zscale[-1:]), lz.append(w.lam2_z[-1:])
            break
        # the meeting: a fixed junction at the forward arrival there
        prob = _fine(pd, rpd, eps2, w.nodes, w.T, n_steps, deadline, start, end)
        arr = prob.shoot(prob.arrays(w.Z))[prob.M - 2]
        if not prob.reached(arr[None])[0]:
            raise PmpFailure('a converged piece does not reach its meeting')
        Z.append([arr[2], arr[5]]), zs.append(w.rscale[-2:]), lz.append(w.lam2_r[-2:])
    prob = _fine(pd, rpd, eps2, nodes, warms[0].T, n_steps, deadline)
    Z, zs, rs = (np.concatenate([np.asarray(v, float) for v in x]) for x in (Z, zs, rs))
    lz, lr = (np.concatenate([np.asarray(v, bool) for v in x]) for x in (lz, lr))
    return prob, Z, zs, rs, lz, lr
