"""
What energy weights of 1 / tau_max_i^2 do on the Panda (its wrist limits are 12 N m, the
shoulder's 87 N m): the same motion time (time_factor) with and without them, and per
joint the peak torque and the largest torque change per 1 ms sample, both relative to the
joint's limit.

Run: .venv/bin/python bench/weights.py [time_factor ...]   (default 1.03 1.1 1.3)
"""

import sys

import numpy as np

from te_planner.examples import random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.planner import Planner, PlannerSettings
from te_planner.pmp import warm_up


def main(argv):
    factors = [float(x) for x in argv] or [1.03, 1.1, 1.3]
    warm_up()
    panda = RobotModel.from_urdf_file(example_robot_urdf('panda_description/urdf/panda.urdf'))
    names = panda.joint_names[:7]
    limits = panda.torque_limits
    w = random_walk_waypoints(panda, names, 5, 5)
    planner = Planner(panda)
    weighted = tuple(1.0 / limits ** 2)
    print('Panda, the 5-waypoint path of the real-arm test set, 1 ms samples; per joint: '
          'peak |tau| / tau_max and max |dtau| per sample / tau_max')
    print(f'{"f":>4} {"weights":>12} {"eps":>9} {"t_f/t_opt":>9} {"method":>6}  '
          + ' '.join(f'{"j" + str(i + 1):>11}' for i in range(7)))
    for f in factors:
        for label, weights in (('1', None), ('1/tau_max^2', weighted)):
            settings = PlannerSettings(sample_period=0.001, energy_weights=weights,
                                       planning_timeout=120.0)
            r = planner.plan(names, w, -1.0, 'pmp', settings, time_factor=f)
            if not r.success:
                print(f'{f:4g} {label:>12}  failed: {r.message}')
                continue
            tau = r.trajectory.tau
            lim = limits[:7]
            peak = np.max(np.abs(tau), axis=0) / lim
            step = np.max(np.abs(np.diff(tau, axis=0)), axis=0) / lim
            ratio = r.motion_time / r.time_optimal_time
            print(f'{f:4g} {label:>12} {r.epsilon:9.3g} {ratio:9.4f} {r.method:>6}  '
                  + ' '.join(f'{p:5.2f}/{s:5.3f}' for p, s in zip(peak, step)))


if __name__ == '__main__':
    main(sys.argv[1:])
