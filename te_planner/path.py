"""
Geometric joint paths q(s) through waypoints.

The path is a natural cubic spline (C2) through the waypoints in order,
parameterised by chord length in joint space: s_0 = 0 and
s_{k+1} = s_k + |w_{k+1} - w_k| (Euclidean norm of the joint displacement, in
rad or m). So |q'(s)| is close to 1 and s' is roughly a joint-space speed.
Two waypoints give a straight line.
"""

import numpy as np
from scipy.interpolate import CubicSpline


# the grid resolves every turn of the path: at least this many intervals per turning length
# |q'| / |q''| for every 1000 intervals asked for (a random walk's sharpest turns have |q'|
# down to 0.002 on a path of unit |q'| elsewhere; on the planner's 1000-interval grid
# without it their path dynamics were 1e-5 off and no shooting converged there)
TURN_INTERVALS = 2.0
MIN_INTERVAL = 1e-9      # of the path length: no interval is split below it
REFINE_SPLIT = 4         # parts an interval is split into in one round, at most
REFINE_ROUNDS = 20
REFINE_GROWTH = 8        # the refined grid has at most this many times the intervals,
REFINE_MOST = 50000      # and at most this many (more only where the grid had them before)


def turning_length_of(dq, ddq):
    """|q'| / |q''| of the derivatives dq, ddq (..., n) of a path (inf where q'' = 0)."""
    d1 = np.linalg.norm(dq, axis=-1)
    d2 = np.linalg.norm(ddq, axis=-1)
    with np.errstate(divide='ignore'):
        return np.where(d2 > 0.0, d1 / np.where(d2 > 0.0, d2, 1.0), np.inf)


class JointPath:
    """
    A C2 joint path through waypoints.

    waypoints: array (K, n), K >= 2, with no two consecutive waypoints equal.
    """

    def __init__(self, waypoints):
        w = np.array(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[0] < 2:
            raise ValueError('a path needs at least two waypoints')
        steps = np.linalg.norm(np.diff(w, axis=0), axis=1)
        if np.any(steps <= 0.0):
            raise ValueError(f'waypoints {int(np.argmin(steps))} and {int(np.argmin(steps)) + 1} '
                             'are equal')
        self.waypoints = w
        self.knots = np.concatenate([[0.0], np.cumsum(steps)])
        self.length = float(self.knots[-1])
        self.n = w.shape[1]
        self._spline = CubicSpline(self.knots, w, bc_type='natural')
        self._d = [self._spline.derivative(k) for k in (1, 2)]

    def __call__(self, s, order=0):
        """q(s) (order 0), q'(s) (1) or q''(s) (2); s scalar or (N,) -> (n,) or (N, n)."""
        if order == 0:
            return self._spline(s)
        return self._d[order - 1](s)

    def segment_of(self, s):
        """Index k of the waypoint segment [w_k, w_{k+1}] that contains s."""
        return int(np.clip(np.searchsorted(self.knots, s, side='right') - 1, 0,
                           len(self.knots) - 2))

    def grid(self, n_intervals, min_per_segment=4, per_turn=None):
        """
        A grid of about n_intervals intervals on [0, length] with every knot on it, and
        finer where the path turns sharply.

        Points are spaced as s = L (1 - cos(pi xi)) / 2 for uniform xi, so they
        cluster at both ends, where a motion from or to rest has sd ~ sqrt(s) and
        s ~ t^2: the intervals there are then about uniform in time. Every knot is
        added, points closer than a third of the local spacing to a knot are
        dropped, and each waypoint segment gets at least min_per_segment intervals.
        Then every interval longer than 1/per_turn of the path's turning length
        |q'| / |q''| (the least at its ends and middle) is split evenly (refine_turns;
        per_turn None: TURN_INTERVALS per 1000 of n_intervals, so that a finer grid is finer
        at the turns too; 0: not refined).
        """
        L = self.length
        xi = np.linspace(0.0, 1.0, max(int(n_intervals), 2) + 1)
        base = 0.5 * L * (1.0 - np.cos(np.pi * xi))
        spacing = np.gradient(base)
        keep = np.ones(len(base), dtype=bool)
        for kn in self.knots[1:-1]:
            keep &= np.abs(base - kn) > spacing / 3.0
        pts = [base[keep]]
        for k in range(len(self.knots) - 1):
            a, b = self.knots[k], self.knots[k + 1]
            inside = np.count_nonzero((pts[0] > a) & (pts[0] < b))
            if inside + 1 < min_per_segment:
                pts.append(np.linspace(a, b, min_per_segment + 1))
        grid = np.unique(np.concatenate(pts + [self.knots]))
        grid[0], grid[-1] = 0.0, L
        per_turn = TURN_INTERVALS * n_intervals / 1000.0 if per_turn is None else per_turn
        return self.refine_turns(grid, per_turn) if per_turn else grid

    def turning_length(self, s):
        """|q'(s)| / |q''(s)|: how far along s the tangent turns by about a radian (small at
        a sharp turn, where |q'| nearly vanishes; inf on a straight line)."""
        return turning_length_of(self(s, 1), self(s, 2))

    def refine_turns(self, grid, per_turn):
        """
        grid with every interval longer than 1/per_turn of the turning length (the least
        of it at the interval's ends and middle) split into equal parts, at most
        REFINE_SPLIT per round, until none is (at a sharp turn the speed along s rises and
        falls within a few turning lengths: docs/method.md, the grid). The rounds stop
        before an interval would fall below MIN_INTERVAL of the path length or the grid
        would exceed REFINE_GROWTH times its size or REFINE_MOST intervals, and after
        REFINE_ROUNDS (at an exact cusp the turning length falls to zero: the intervals
        there shrink geometrically).
        """
        g = np.asarray(grid, dtype=float)
        floor = MIN_INTERVAL * self.length
        most = max(min(REFINE_GROWTH * (len(g) - 1), REFINE_MOST), len(g) - 1)
        for _ in range(REFINE_ROUNDS):
            a, b = g[:-1], g[1:]
            at = self.turning_length(np.concatenate([g, 0.5 * (a + b)]))
            rho = np.minimum(np.minimum(at[:len(a)], at[1:len(g)]), at[len(g):])
            with np.errstate(divide='ignore', invalid='ignore'):
                parts = np.ceil((b - a) * per_turn / rho)
            parts = np.clip(np.nan_to_num(parts, nan=1.0), 1.0, REFINE_SPLIT)
            parts[(b - a) / parts < floor] = 1.0
            if not np.any(parts > 1.0) or len(g) - 1 + np.sum(parts - 1.0) > most:
                break
            new = [a[j < parts] + (b - a)[j < parts] * (j / parts[j < parts])
                   for j in range(1, REFINE_SPLIT)]
            g = np.unique(np.concatenate([g] + new))
        return g


# a waypoint where the chords before and after it point in opposite directions (their
# cosine within this of -1: a reversal up to rounding) is where the path turns straight back
REVERSAL_TOLERANCE = 1e-9


def reversals(waypoints):
    """
    Indices k (0 < k < K-1) of the waypoints where the path turns straight back: the chord
    to the next waypoint points opposite to the chord from the one before (A, B, A; a
    there-and-back list). A spline through such a waypoint either has a cusp there (its
    tangent vanishes for every joint, the path dynamics are singular) or overshoots it;
    the arm must stop there either way, so the path is split there (JointPaths).
    """
    w = np.asarray(waypoints, dtype=float)
    d = np.diff(w, axis=0)
    d /= np.linalg.norm(d, axis=1)[:, None]
    cos = np.sum(d[:-1] * d[1:], axis=1)
    return [int(k) + 1 for k in np.flatnonzero(cos <= -1.0 + REVERSAL_TOLERANCE)]


class JointPaths:
    """
    Paths end to end, each from where the one before ends (the pieces of a path split at
    its reversals), as one path in s: piece k runs over s in [offsets[k], offsets[k+1]].
    At a junction the next piece's derivatives are taken (a motion is at rest there and
    leaves along the next piece).
    """

    def __init__(self, paths):
        self.paths = list(paths)
        self.offsets = np.concatenate([[0.0], np.cumsum([p.length for p in self.paths])])
        self.length = float(self.offsets[-1])
        self.n = self.paths[0].n
        self.waypoints = np.concatenate([self.paths[0].waypoints] +
                                        [p.waypoints[1:] for p in self.paths[1:]])
        self.knots = np.concatenate([self.paths[0].knots] +
                                    [o + p.knots[1:] for o, p in zip(self.offsets[1:],
                                                                     self.paths[1:])])

    def piece_of(self, s):
        """Index of the piece each s is on (the next one at a junction)."""
        return np.clip(np.searchsorted(self.offsets, s, side='right') - 1, 0,
                       len(self.paths) - 1)

    def __call__(self, s, order=0):
        scalar = np.ndim(s) == 0
        s = np.atleast_1d(np.asarray(s, dtype=float))
        k = self.piece_of(s)
        out = np.empty((len(s), self.n))
        for i in np.unique(k):
            on = k == i
            out[on] = self.paths[i](s[on] - self.offsets[i], order)
        return out[0] if scalar else out

    def segment_of(self, s):
        """Index of the waypoint segment that contains s (over all pieces)."""
        return int(np.clip(np.searchsorted(self.knots, s, side='right') - 1, 0,
                           len(self.knots) - 2))
