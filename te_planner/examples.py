"""Example paths shared by the benchmarks and the tests (no ROS here)."""

import numpy as np


def panda_sine_waypoints(model, k=10):
    """
    k waypoints for a 7-joint arm (the benchmark's Panda path): joint i follows
    mid + span/4 * sin((i + 1) * phase), phase from 0 to 2 rad, about the middle of its
    range (span: half the range). model: the RobotModel of those 7 joints.
    """
    mid = 0.5 * (model.position_lower + model.position_upper)
    span = 0.5 * (model.position_upper - model.position_lower)
    phase = np.linspace(0.0, 2.0, k)[:, None] * (1 + np.arange(model.n))
    return mid + 0.25 * span * np.sin(phase)


def random_walk_waypoints(model, names, k, seed):
    """
    k waypoints of the joints ``names`` of ``model`` inside their limits (and +-pi): a
    smooth random walk from mid-range, reproducible from ``seed`` (the real-arm test
    set).
    """
    sub = model.subset(names)
    lo, hi = sub.position_lower, sub.position_upper
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    rng = np.random.default_rng(seed)
    steps = rng.uniform(-1, 1, (k, len(names))) * 0.6 / np.sqrt(k)
    return np.clip(mid + half * np.cumsum(steps, axis=0), lo + 0.1 * half, hi - 0.1 * half)
