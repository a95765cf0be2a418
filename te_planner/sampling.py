"""
Motions along the path, their cost, and sampled joint trajectories.

A *motion* is s(t) on [0, t_f] from rest to rest. Two kinds:

- :class:`GridMotion`: sd^2 given on the s grid with constant sdd on each
  interval (TOPP-RA and the direct method). Time is exact for that profile:
  dt_k = 2 h_k / (sd_k + sd_k+1).
- :class:`te_planner.pmp.ShotMotion`: the nodes of the PMP integration (t, s,
  sd, lam1, lam2, E and their time derivatives). A state between nodes is
  integrated from the node before it with that node's control law (interior,
  torque bound, velocity boundary), so sdd is the PMP control of the arc the
  motion is on.

:func:`sample_trajectory` turns a motion into joint positions, velocities,
accelerations and efforts, the efforts from inverse dynamics of the model at
each sample (not from the path-dynamics splines).
"""

from dataclasses import dataclass

import numpy as np

# the fractions of a grid interval where the direct method and TOPP-RA bound the speed of
# an answer from the start (the velocity limit curve bends, and has kinks where the binding
# joint changes, between the grid points)
EIGHTHS = np.arange(1, 8) / 8.0
# how far (relative) a direct or TOPP-RA answer may be beyond a limit between its grid
# points before the limits are added there and it is solved again
LIMIT_TOLERANCE = 1e-4
# where inside every grid interval a direct or TOPP-RA answer's torques and speeds are
# checked against the limits
CHECK_POINTS = np.arange(1, 32) / 32.0

# Gauss-Legendre nodes and weights on [0, 1] for the energy quadrature
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


class GridMotion:
    """
    Piecewise-constant sdd on the s grid.

    s: (N+1,) grid; x: (N+1,) sd^2 at the nodes, x[0] = x[N] = 0 for rest to rest.
    slowed: the factor of sd^2 of slowed_to_limits that made it (1: not slowed).
    """

    def __init__(self, s, x):
        self.s = np.asarray(s, dtype=float)
        self.x = np.maximum(np.asarray(x, dtype=float), 0.0)
        h = np.diff(self.s)
        self.sd_nodes = np.sqrt(self.x)
        self.a = np.diff(self.x) / (2.0 * h)
        speed = self.sd_nodes[:-1] + self.sd_nodes[1:]
        with np.errstate(divide='ignore'):
            self.dt = np.where(speed > 0, 2.0 * h / speed, np.inf)
        self.t = np.concatenate([[0.0], np.cumsum(self.dt)])
        self.slowed = 1.0

    @property
    def duration(self):
        return float(self.t[-1])

    def state(self, t):
        """(s, sd, sdd) at times t (K,)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        k = np.clip(np.searchsorted(self.t, t, side='right') - 1, 0, len(self.a) - 1)
        tau = t - self.t[k]
        a = self.a[k]
        sd = np.maximum(self.sd_nodes[k] + a * tau, 0.0)
        s = self.s[k] + self.sd_nodes[k] * tau + 0.5 * a * tau ** 2
        return s, sd, a

    def limit_excess(self, pd, theta):
        """
        How far the torques and speeds are beyond the limits of pd inside every interval,
        at the fractions theta (P,) of it: (N, P), relative (<= 0 where they are kept).
        Inside interval k, x = sd^2 is linear in s and sdd constant; the torque is from the
        path-dynamics splines of pd (on a grid holding this one's).
        """
        k, s, x = self.inside(theta)
        m, b, g = pd.evaluate(s)
        tau = m * self.a[k][:, None] + b * x[:, None] + g
        over = np.max(np.maximum(tau / pd.tau_hi, tau / pd.tau_lo), axis=1)
        return (np.maximum(over, x / pd.x_max_velocity(s)) - 1.0).reshape(len(self.a), -1)

    def inside(self, theta):
        """(k, s, x) at the fractions theta (P,) of every interval, interval by interval
        (N P,): the interval, the path parameter and x = sd^2 (linear in s there)."""
        N = len(self.a)
        k = np.repeat(np.arange(N), len(theta))
        th = np.tile(theta, N)
        return (k, self.s[k] + th * np.diff(self.s)[k],
                (1.0 - th) * self.x[k] + th * self.x[k + 1])

    def slowed_to_limits(self, pd, theta=CHECK_POINTS):
        """
        This motion slowed uniformly by the least that keeps the limits of pd at the
        fractions theta of every interval: x = sd^2 times c < 1 makes every torque
        c (tau - g) + g, which a limit passed by tau brings back onto it (where gravity g
        alone is inside it), and every speed sqrt(c) times its own. The same path, about
        (1 - c) / 2 slower. Returns that motion, its slowed = c and limit_excess set (the
        largest excess left at theta); this motion itself where it keeps its limits, or
        where gravity alone passes a limit along the path.
        """
        k, s, x = self.inside(theta)
        m, b, g = pd.evaluate(s)
        d = m * self.a[k][:, None] + b * x[:, None]            # tau - g
        hi, lo, xv = pd.tau_hi - g, pd.tau_lo - g, pd.x_max_velocity(s)
        with np.errstate(divide='ignore', invalid='ignore'):
            c = np.where(d > hi, hi / d, np.where(d < lo, lo / d, 1.0))
            c_v = np.where(x > xv, xv / x, 1.0)
        c = min(float(np.min(c)), float(np.min(c_v)), 1.0)
        if not (0.0 < c < 1.0 and np.all(hi > 0.0) and np.all(lo < 0.0)):
            return self
        slowed = GridMotion(self.s, c * self.x)
        slowed.slowed = c
        slowed.limit_excess = float(max(np.max(slowed.limit_excess(pd, theta)), 0.0))
        return slowed

    def energy(self, pd):
        """Integral of tau^T tau dt [N^2 m^2 s] with tau from the path-dynamics splines."""
        tq = self.t[:-1, None] + self.dt[:, None] * _GL_X[None, :]
        s, sd, sdd = self.state(tq.ravel())
        m, b, g = pd.evaluate(s)
        tau = m * sdd[:, None] + b * (sd ** 2)[:, None] + g
        e = np.sum(tau ** 2, axis=1).reshape(tq.shape)
        return float(np.sum(self.dt[:, None] * _GL_W[None, :] * e))


class JoinedMotion:
    """
    Motions end to end along the pieces of a JointPaths, each from rest to rest: piece k
    starts at time starts[k] and runs over path parameters [offsets[k], offsets[k+1]].
    At a junction (at rest) the next piece's state is taken, as JointPaths takes the next
    piece's derivatives; before it, s stays below the junction (a piece's s rounded up
    onto the junction would take the next piece's direction, the reverse of its own).
    pds: each piece's path dynamics, for its energy.
    """

    def __init__(self, motions, offsets, pds):
        self.motions, self.pds = list(motions), list(pds)
        self.offsets = np.asarray(offsets, dtype=float)
        self._below = np.nextafter(self.offsets[1:], -np.inf)
        self._below[-1] = self.offsets[-1]
        self.starts = np.concatenate([[0.0], np.cumsum([m.duration for m in self.motions])])

    @property
    def duration(self):
        return float(self.starts[-1])

    def state(self, t):
        """(s, sd, sdd) at times t (K,)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        k = np.clip(np.searchsorted(self.starts, t, side='right') - 1, 0,
                    len(self.motions) - 1)
        s, sd, sdd = (np.empty(len(t)) for _ in range(3))
        for i in np.unique(k):
            on = k == i
            si, sdi, sddi = self.motions[i].state(t[on] - self.starts[i])
            s[on] = np.minimum(self.offsets[i] + si, self._below[i])
            sd[on], sdd[on] = sdi, sddi
        return s, sd, sdd

    def energy(self, pd=None):
        """The pieces' energies, each from its own path dynamics."""
        return float(sum(m.energy(p) for m, p in zip(self.motions, self.pds)))


@dataclass
class SampledTrajectory:
    """
    A joint trajectory sampled in time.

    t: (K,) [s], first 0, last t_f; q, qd, qdd, tau: (K, n) positions, velocities,
    accelerations and efforts (inverse dynamics) of the planned joints; s, sd,
    sdd: (K,) the path parameter and its derivatives.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray


def sample_times(duration, period):
    """0, period, 2 period, ... and exactly duration; strictly increasing."""
    t = np.arange(0.0, duration, period)
    if len(t) > 1 and duration - t[-1] < 1e-6 * period:
        t = t[:-1]
    return np.append(t, duration)


ROUNDING = 1e-12       # (relative, of max(1, |limit|)) a position past a limit by rounding


def rounding_slack(limit):
    """How far past a position limit (scalar or array) a position may be by rounding."""
    return ROUNDING * np.maximum(1.0, np.abs(limit))


def sample_trajectory(model, path, motion, period):
    """Sample ``motion`` along ``path`` every ``period`` seconds and at its end."""
    t = sample_times(motion.duration, period)
    s, sd, sdd = motion.state(t)
    s[0], sd[0] = 0.0, 0.0
    s[-1], sd[-1] = path.length, 0.0
    dq, ddq = path(s, 1), path(s, 2)
    q = path(s)
    # where a waypoint is on a position limit the spline can round past it (one ulp, the
    # Panda's joint 7 at 2.8973): on the limit, as the waypoint is
    lo, hi = model.position_lower, model.position_upper
    q = np.where((q > hi) & (q - hi <= rounding_slack(hi)), hi, q)
    q = np.where((q < lo) & (lo - q <= rounding_slack(lo)), lo, q)
    qd = dq * sd[:, None]
    qdd = dq * sdd[:, None] + ddq * (sd ** 2)[:, None]
    qd[-1] = 0.0
    tau = model.rnea_many(q, qd, qdd)
    return SampledTrajectory(t=t, q=q, qd=qd, qdd=qdd, tau=tau, s=s, sd=sd, sdd=sdd)


# the check run on every answer: accelerations against the velocity derivative within this
# fraction of each joint's largest acceleration; the cost from the samples within this
# relative error of the reported one (plus the quadrature's own error estimate)
ACCELERATION_TOLERANCE = 1e-3
COST_TOLERANCE = 2e-5
RESOLVED = 1e-3      # the largest quadrature bound of a cost check from the samples as sent


@dataclass
class SampleCheck:
    """
    How far a sampled trajectory is from the motion and the cost reported with it
    (:func:`check_samples`).

    cost: t_f + eps^2 * trapezoid(tau^T W tau) over the samples [s]; cost_error: its
    relative difference to the reported cost; cost_tolerance: the bound on that
    difference; acceleration_error: the largest |qdd - d(qd)/dt| over the samples,
    relative to that joint's largest |qdd|; at: (t [s], joint index) where it is;
    cost_period: the sample period [s] the cost was computed at; spline_error: how far
    (relative) the cost of the path-dynamics splines is from the inverse dynamics' over
    the same samples (part of the tolerance).
    """

    cost: float
    cost_error: float
    cost_tolerance: float
    acceleration_error: float
    at: tuple
    cost_period: float = 0.0
    spline_error: float = 0.0

    @property
    def ok(self):
        return (self.cost_error <= self.cost_tolerance
                and self.acceleration_error <= ACCELERATION_TOLERANCE)

    def describe(self, joint_names):
        t, j = self.at
        return (f'cost from the samples {self.cost:.9g} s is {self.cost_error:.2e} from the '
                f'reported cost (tolerance {self.cost_tolerance:.1e}); accelerations within '
                f'{self.acceleration_error:.2e} of the velocity derivative (tolerance '
                f'{ACCELERATION_TOLERANCE:.0e}; worst at t = {t:.6g} s, joint '
                f'{joint_names[j]!r})')


def check_samples(path, motion, traj, eps2, cost, weights=None, model=None, pds=None,
                  offsets=(0.0,)):
    """
    Check that ``traj`` (sampled from ``motion`` along ``path``) is that motion, with the
    reported ``cost`` = t_f + eps^2 * E.

    - Accelerations: each sample's qdd against the time derivative of the motion's joint
      velocity q'(s) sd at that instant, by differences over delta = 1e-7 t_f before and
      after it (central, or one-sided where the motion's acceleration jumps: the
      closest of the three counts, so a grid motion's switch between two samples is no
      error, but a sample with a wrong control law is); at the first and last sample,
      where only one side exists, a second-order one-sided difference too
      (_end_differences).
    - Cost: t_f + eps^2 * the trapezoidal rule of tau^T W tau over the samples (tau: the
      samples' efforts, inverse dynamics of q, qd, qdd), within COST_TOLERANCE of the
      reported cost plus three times the rule's own error bound (_trapezoid_error), so
      that a coarse sample period is not taken for an error. Where that bound exceeds
      RESOLVED (the samples do not resolve the torques: a few samples of a short motion),
      the same motion is sampled 8 times finer until it does (its samples at the
      published period are among those; model: the RobotModel, needed for that). This
      checks the reported time and energy; a single wrong sample is the acceleration
      check's to find. pds: the path dynamics (with the energy weights) the reported
      energy is from, one per piece of the path, starting at offsets: the same rule over
      the same samples with their torques m sdd + b sd^2 + g measures how far those
      splines' cost is from the inverse dynamics' (SampleCheck.spline_error; it counts
      in the tolerance: on a coarse grid, 50 grid_points on the Panda, 2.1e-4).

    weights: the energy weights W (n,), default 1. Returns a :class:`SampleCheck`.
    """
    t = traj.t
    n = traj.q.shape[1]
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    delta = 1e-7 * max(motion.duration, 1e-6)
    qd_of = {}
    for side, sign in (('-', -1.0), ('+', 1.0)):
        ts = t + sign * delta
        s, sd, _ = motion.state(np.clip(ts, 0.0, motion.duration))
        qd_of[side] = path(s, 1) * sd[:, None]
    left_ok = (t - delta >= 0.0)[:, None]
    right_ok = (t + delta <= motion.duration)[:, None]
    cands = [np.where(left_ok, (traj.qd - qd_of['-']) / delta, np.nan),
             np.where(right_ok, (qd_of['+'] - traj.qd) / delta, np.nan),
             np.where(left_ok & right_ok, (qd_of['+'] - qd_of['-']) / (2 * delta), np.nan),
             _end_differences(path, motion, traj, delta)]
    dev = np.nanmin(np.stack([np.abs(traj.qdd - c) for c in cands]), axis=0)
    scale = np.max(np.abs(traj.qdd), axis=0)
    scale = np.maximum(scale, 1e-6 * max(float(np.max(scale)), 1e-300))
    rel = dev / scale
    k, j = np.unravel_index(int(np.argmax(rel)), rel.shape)
    scale_J = max(abs(cost), 1e-300)
    period = float(np.max(np.diff(t))) if len(t) > 1 else motion.duration
    samples = traj
    while True:
        f = np.sum(w * samples.tau ** 2, axis=1)
        J = float(samples.t[-1] + eps2 * np.trapezoid(f, samples.t))
        quadrature = 3.0 * eps2 * _trapezoid_error(f, samples.t) / scale_J
        # samples too sparse to resolve the torques: the cost from the same motion sampled
        # finer (its samples at the published period are among those)
        if (quadrature <= RESOLVED or model is None or period <= 1e-4
                or motion.duration / period > 1e5):
            break
        period /= 8.0
        samples = sample_trajectory(model, path, motion, period)
    splines = 0.0
    if pds is not None:
        piece = np.clip(np.searchsorted(offsets, samples.s, side='right') - 1, 0,
                        len(pds) - 1)
        f_pd = np.zeros(len(samples.t))
        for k, pd in enumerate(pds):
            at = piece == k
            m, b, g = pd.evaluate(samples.s[at] - offsets[k])
            f_pd[at] = np.sum((m * samples.sdd[at, None] + b * samples.sd[at, None] ** 2
                               + g) ** 2, axis=1)
        splines = float(abs(eps2 * np.trapezoid(f_pd - f, samples.t)) / scale_J)
    return SampleCheck(cost=J, cost_error=abs(J - cost) / scale_J,
                       cost_tolerance=COST_TOLERANCE + quadrature + splines,
                       spline_error=splines,
                       acceleration_error=float(rel[k, j]), at=(float(t[k]), int(j)),
                       cost_period=period)


def _end_differences(path, motion, traj, delta):
    """
    d(qd)/dt at the first and last sample by second-order one-sided differences over
    delta and 2 delta into the motion, nan at the others. A motion may start or stop in
    a fraction of a millisecond (the SO-100's 30-waypoint sine path at eps^2 = 1e-3 brakes
    from sd = 1.06 to rest in 0.1 ms, at sdd = -3e4 and still changing fast): there the
    first-order difference is off by half the jerk times delta (4e-3 of that joint's
    largest acceleration), the second-order one by 4e-9.
    """
    out = np.full(traj.qd.shape, np.nan)
    for k, sign in ((0, 1.0), (len(traj.t) - 1, -1.0)):
        ts = np.clip(traj.t[k] + sign * delta * np.array([1.0, 2.0]), 0.0, motion.duration)
        s, sd, _ = motion.state(ts)
        v = path(s, 1) * sd[:, None]
        out[k] = sign * (4.0 * v[0] - v[1] - 3.0 * traj.qd[k]) / (2.0 * delta)
    return out


def _trapezoid_error(f, t):
    """
    An error bound of the trapezoidal rule of f over t: the differences between the rule
    on each pair of intervals and on the one interval they make, summed in absolute value
    (the larger of the two ways of pairing). For a smooth f each difference is three times
    that pair's error; summing them unsigned covers the jumps and kinks of f (a grid
    motion's torque jumps at every grid node) whose errors do not cancel.
    """
    best = 0.0
    for start in (0, 1):
        k = np.arange(start, len(t) - 2, 2)
        h1, h2 = t[k + 1] - t[k], t[k + 2] - t[k + 1]
        fine = 0.5 * h1 * (f[k] + f[k + 1]) + 0.5 * h2 * (f[k + 1] + f[k + 2])
        best = max(best, float(np.sum(np.abs(fine - 0.5 * (h1 + h2) * (f[k] + f[k + 2])))))
    return best
