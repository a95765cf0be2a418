"""
Simulated tracking of a reference trajectory by independent joint PD loops.

The set-up of Shiller's experiment, in simulation: each joint has a PD
controller on position and velocity error, *without* feed-forward; its torque
command passes through a first-order actuator lag (a current loop of finite
bandwidth) and saturates at the joint's torque limit; the arm's rigid-body
forward dynamics come from Pinocchio. Integration is RK4 at a fixed step
(default 1 kHz); the reference is the cubic Hermite interpolant of the sampled
trajectory (positions and velocities), held at its last point after t_f.

Gains are set per joint from a closed-loop natural frequency omega [rad/s] and
damping ratio zeta on the joint's inertia at the start (the diagonal of M(q0)):
Kp = I omega^2, Kd = 2 zeta I omega.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrackingSetup:
    """
    PD and actuator set-up.

    pd_bandwidth [Hz] and damping of each joint's closed loop; actuator_bandwidth
    [Hz] of the first-order torque lag; saturation: actuator torque limit as a
    multiple of the planning limit (1: the arm has no torque margin); dt [s]
    integration step; settle [s] simulated after t_f.
    """

    pd_bandwidth: float = 20.0
    damping: float = 1.0
    actuator_bandwidth: float = 100.0
    saturation: float = 1.0
    dt: float = 1e-3
    settle: float = 0.3


@dataclass
class TrackingResult:
    """Times (K,) [s], tip error (K,) [m], peak and RMS tip error over [0, t_f] [m]."""

    t: np.ndarray
    tip_error: np.ndarray
    joint_error: np.ndarray
    peak: float
    rms: float
    peak_after: float
    kp: np.ndarray
    kd: np.ndarray


def _hermite(t_ref, q, qd, t):
    t = min(max(t, t_ref[0]), t_ref[-1])
    k = min(max(int(np.searchsorted(t_ref, t, side='right')) - 1, 0), len(t_ref) - 2)
    h = t_ref[k + 1] - t_ref[k]
    r = (t - t_ref[k]) / h
    r2, r3 = r * r, r * r * r
    pos = ((2 * r3 - 3 * r2 + 1) * q[k] + (r3 - 2 * r2 + r) * h * qd[k]
           + (-2 * r3 + 3 * r2) * q[k + 1] + (r3 - r2) * h * qd[k + 1])
    vel = ((6 * r2 - 6 * r) * q[k] + (3 * r2 - 4 * r + 1) * h * qd[k]
           + (-6 * r2 + 6 * r) * q[k + 1] + (3 * r2 - 2 * r) * h * qd[k + 1]) / h
    return pos, vel


def pd_gains(model, q0, setup):
    """Kp, Kd (n,) from the closed-loop bandwidth on the joint inertias at q0."""
    inertia = np.diag(model.mass_matrix(q0))
    w = 2 * np.pi * setup.pd_bandwidth
    return inertia * w ** 2, 2 * setup.damping * inertia * w


def simulate_tracking(model, t_ref, q_ref, qd_ref, setup=TrackingSetup()):
    """
    Track (t_ref, q_ref, qd_ref) (arrays (K,), (K, n), (K, n)) from rest at q_ref[0].

    Returns a :class:`TrackingResult`; the tip is the model's tip frame.
    """
    n = model.n
    kp, kd = pd_gains(model, q_ref[0], setup)
    a = 2 * np.pi * setup.actuator_bandwidth
    lim = setup.saturation * model.torque_limits

    def f(t, x):
        q, qd, tau = x[:n], x[n:2 * n], x[2 * n:]
        qr, qdr = _hermite(t_ref, q_ref, qd_ref, t)
        cmd = np.clip(kp * (qr - q) + kd * (qdr - qd), -lim, lim)
        tau_out = np.clip(tau, -lim, lim)
        return np.concatenate([qd, model.forward_dynamics(q, qd, tau_out), a * (cmd - tau)])

    t_end = t_ref[-1] + setup.settle
    steps = int(np.ceil(t_end / setup.dt))
    x = np.concatenate([q_ref[0], np.zeros(2 * n)])
    ts = np.arange(steps + 1) * setup.dt
    err = np.empty(steps + 1)
    jerr = np.empty((steps + 1, n))
    dt = setup.dt
    for i, t in enumerate(ts):
        qr, _ = _hermite(t_ref, q_ref, qd_ref, t)
        err[i] = np.linalg.norm(model.tip_position(x[:n]) - model.tip_position(qr))
        jerr[i] = x[:n] - qr
        if i == steps:
            break
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    during = ts <= t_ref[-1] + 1e-12
    return TrackingResult(t=ts, tip_error=err, joint_error=jerr, peak=float(err[during].max()),
                          rms=float(np.sqrt(np.mean(err[during] ** 2))),
                          peak_after=float(err[~during].max()) if (~during).any() else 0.0,
                          kp=kp, kd=kd)
