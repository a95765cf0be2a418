"""
Motions along the path, their cost, and sampled joint trajectories.

A *motion* is s(t) on [0, t_f] from rest to rest. Two kinds:

- :class:`GridMotion`: sd^2 given on the s grid with constant sdd on each
  interval (TOPP-RA and the direct method). Time is exact for that profile:
  dt_k = 2 h_k / (sd_k + sd_k+1).
- :class:`ShotMotion`: the nodes of the PMP integration (t, s, sd, lam1, lam2,
  E and their time derivatives). A state between nodes is integrated from the
  node before it with that node's control law (interior, torque bound,
  velocity boundary), so sdd is the PMP control of the arc the motion is on.

:func:`sample_trajectory` turns a motion into joint positions, velocities,
accelerations and efforts, the efforts from inverse dynamics of the model at
each sample (not from the path-dynamics splines).
"""

from dataclasses import dataclass

import numpy as np

from . import pmp_kernel

# Gauss-Legendre nodes and weights on [0, 1] for the energy quadrature
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


class GridMotion:
    """
    Piecewise-constant sdd on the s grid.

    s: (N+1,) grid; x: (N+1,) sd^2 at the nodes, x[0] = x[N] = 0 for rest to rest.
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

    def energy(self, pd):
        """Integral of tau^T tau dt [N^2 m^2 s] with tau from the path-dynamics splines."""
        tq = self.t[:-1, None] + self.dt[:, None] * _GL_X[None, :]
        s, sd, sdd = self.state(tq.ravel())
        m, b, g = pd.evaluate(s)
        tau = m * sdd[:, None] + b * (sd ** 2)[:, None] + g
        e = np.sum(tau ** 2, axis=1).reshape(tq.shape)
        return float(np.sum(self.dt[:, None] * _GL_W[None, :] * e))


@dataclass
class ShotMotion:
    """
    Nodes of a PMP shot.

    t: (K,) times [s]; y: (K, 5) states (s, sd, lam1, lam2, E); dy: (K, 5) their
    time derivatives; u, arc, H: (K,). pd and eps2 are the path dynamics and eps^2
    the shot used (for the control law between nodes).
    """

    t: np.ndarray
    y: np.ndarray
    dy: np.ndarray
    u: np.ndarray
    arc: np.ndarray
    H: np.ndarray
    pd: object
    eps2: float
    bjoint: np.ndarray = None    # (K,) velocity boundary joint ridden at each node, -1: none

    @property
    def duration(self):
        return float(self.t[-1])

    def state(self, t):
        """
        (s, sd, sdd) at times t (K,), each integrated from the node before it with the
        control law of that node's arc (pmp_kernel.dense): the motion itself, not an
        interpolation of it, so every sample has the control of the arc it is on.
        """
        t = np.asarray(t, dtype=float)
        order = np.argsort(t, kind='stable')
        s, sd, u = np.empty(len(t)), np.empty(len(t)), np.empty(len(t))
        pd = self.pd
        bj = np.full(len(self.t), -1, dtype=np.int64) if self.bjoint is None else \
            self.bjoint.astype(np.int64)
        pmp_kernel.dense(pd.s, pd.coef, pd.tau_lo, pd.tau_hi, pd.velocity_state(), self.eps2,
                         self.t, self.y, bj, np.clip(t[order], 0.0, self.duration), s, sd, u)
        out = [np.empty(len(t)) for _ in range(3)]
        for o, v in zip(out, (s, sd, u)):
            o[order] = v
        return tuple(out)

    def energy(self, pd=None):
        return float(self.y[-1, 4])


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


def sample_trajectory(model, path, motion, period):
    """Sample ``motion`` along ``path`` every ``period`` seconds and at its end."""
    t = sample_times(motion.duration, period)
    s, sd, sdd = motion.state(t)
    s[0], sd[0] = 0.0, 0.0
    s[-1], sd[-1] = path.length, 0.0
    dq, ddq = path(s, 1), path(s, 2)
    q = path(s)
    qd = dq * sd[:, None]
    qdd = dq * sdd[:, None] + ddq * (sd ** 2)[:, None]
    qd[-1] = 0.0
    tau = model.rnea_many(q, qd, qdd)
    return SampledTrajectory(t=t, q=q, qd=qd, qdd=qdd, tau=tau, s=s, sd=sd, sdd=sdd)
