"""
How closely each method's published trajectory keeps the limits, on the real-arm paths of
test/test_trajectory.py (Panda: 5- and 20-waypoint walks, the 200-waypoint sine path; UR5:
10- and 20-waypoint walks), in-process, 1 ms samples.

Per plan: the method that answered, planning time, the largest torque and speed relative
to their limits minus 1 (> 0: beyond), measured on the samples (efforts from inverse
dynamics), the cost from the samples against the reported one, the largest difference
between the sampled accelerations and the central differences of the sampled velocities
(relative to the largest acceleration; a grid motion's sdd jumps at its grid points),
and how many check rounds direct or TOPP-RA needed to keep the limits between their grid
points.

Run: .venv/bin/python bench/limits.py METHOD [eps^2 ...]   (METHOD: pmp, direct, toppra;
default eps^2 1e-5 1e-4 1e-3 1e-2, ignored for toppra)
"""

import sys
import time

import numpy as np

from te_planner.examples import panda_sine_waypoints, random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.planner import Planner, PlannerSettings
from te_planner.pmp import warm_up


def paths():
    """(robot, label, model, joint names, waypoints) of test/test_trajectory.py's paths."""
    panda = RobotModel.from_urdf_file(example_robot_urdf('panda_description/urdf/panda.urdf'))
    ur5 = RobotModel.from_urdf_file(example_robot_urdf('ur_description/urdf/ur5_robot.urdf'))
    arm = panda.joint_names[:7]
    return [('panda', 'walk 5', panda, arm, random_walk_waypoints(panda, arm, 5, 5)),
            ('panda', 'walk 20', panda, arm, random_walk_waypoints(panda, arm, 20, 20)),
            ('panda', 'sine 200', panda, arm, panda_sine_waypoints(panda.subset(arm), 200)),
            ('ur5', 'walk 10', ur5, ur5.joint_names,
             random_walk_waypoints(ur5, ur5.joint_names, 10, 10)),
            ('ur5', 'walk 20', ur5, ur5.joint_names,
             random_walk_waypoints(ur5, ur5.joint_names, 20, 20))]


def main(argv):
    method = argv[0] if argv else 'direct'
    eps2s = [float(x) for x in argv[1:]] or [1e-5, 1e-4, 1e-3, 1e-2]
    if method == 'toppra':
        eps2s = [0.0]
    warm_up()
    settings = PlannerSettings(sample_period=0.001, planning_timeout=120.0)
    print(f'{"robot":>6} {"path":>9} {"eps^2":>7} {"method":>7} {"ms":>6} {"torque":>9} '
          f'{"speed":>9} {"J/cost-1":>9} {"central":>8} {"rounds":>6}')
    for robot, label, model, names, w in paths():
        sub = model.subset(names)
        planner = Planner(model)
        for eps2 in eps2s:
            start = time.perf_counter()
            r = planner.plan(names, w, eps2 ** 0.5, method, settings=settings)
            ms = 1e3 * (time.perf_counter() - start)
            tr = r.trajectory
            torque = np.max(np.abs(tr.tau) / sub.torque_limits) - 1.0
            speed = np.max(np.abs(tr.qd) / sub.velocity_limits) - 1.0
            J = tr.t[-1] + eps2 * np.trapezoid(np.sum(tr.tau ** 2, axis=1), tr.t)
            central = (np.max(np.abs(np.gradient(tr.qd, tr.t, axis=0) - tr.qdd))
                       / np.max(np.abs(tr.qdd)))
            rounds = r.diagnostics.get('direct_check_rounds',
                                       r.diagnostics.get('toppra_check_rounds', '-'))
            print(f'{robot:>6} {label:>9} {eps2:7.0e} {r.method:>7} {ms:6.0f} {torque:+9.1e} '
                  f'{speed:+9.1e} {J / r.cost - 1:+9.1e} {central:8.3f} {rounds!s:>6}',
                  flush=True)
    print('BENCHDONE')


if __name__ == '__main__':
    main(sys.argv[1:])
