"""Example paths shared by the benchmark, the tests and the README (no ROS here)."""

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
