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

    def grid(self, n_intervals, min_per_segment=4):
        """
        A grid of about n_intervals intervals on [0, length] with every knot on it.

        Points are spaced as s = L (1 - cos(pi xi)) / 2 for uniform xi, so they
        cluster at both ends, where a motion from or to rest has sd ~ sqrt(s) and
        s ~ t^2: the intervals there are then about uniform in time. Every knot is
        added, points closer than a third of the local spacing to a knot are
        dropped, and each waypoint segment gets at least min_per_segment intervals.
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
        return grid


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
