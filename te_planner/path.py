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

        Each waypoint segment is split uniformly into a number of intervals
        proportional to its length (at least min_per_segment).
        """
        seg = np.diff(self.knots)
        counts = np.maximum(min_per_segment, np.round(n_intervals * seg / self.length)).astype(int)
        parts = [np.linspace(self.knots[k], self.knots[k + 1], counts[k] + 1)[:-1]
                 for k in range(len(seg))]
        return np.concatenate(parts + [[self.length]])
