"""
How the pmp requests of the real-arm test set are answered, and at what cost.

For the Panda (7 arm joints) and the UR5, the test set's paths (5/10/20 waypoints, a
random walk reproducible from its seed) and the benchmark's Panda path, at the eps^2
asked for: the method that answered, the strategy, planning time in-process and its
ratio to the TOPP-RA plan of the same path, and the gap to the time-optimal time.

Run: .venv/bin/python bench/real_arms.py [eps^2 ...]   (default 0.01 0.001)
"""

import sys

from te_planner.examples import panda_sine_waypoints, random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.planner import Planner
from te_planner.pmp import warm_up


def main(argv):
    eps2s = [float(x) for x in argv] or [0.01, 0.001]
    warm_up()
    models = {robot: RobotModel.from_urdf_file(example_robot_urdf(f))
              for robot, f in (('panda', 'panda_description/urdf/panda.urdf'),
                               ('ur5', 'ur_description/urdf/ur5_robot.urdf'))}
    print(f'{"robot":>6} {"path":>6} {"eps^2":>7} {"method":>7} {"ms":>7} {"/toppra":>8} '
          f'{"gap":>7}  strategy')
    for robot, model in models.items():
        names = model.joint_names[:7] if robot == 'panda' else model.joint_names
        paths = [(f'{k} wp', random_walk_waypoints(model, names, k, seed=k)) for k in (5, 10, 20)]
        if robot == 'panda':
            paths.append(('sine', panda_sine_waypoints(model.subset(names))))
        for label, w in paths:
            planner = Planner(model)
            t_topp = planner.plan(names, w, 0.0, 'toppra').planning_time
            for eps2 in eps2s:
                r = planner.plan(names, w, eps2 ** 0.5, 'pmp')
                print(f'{robot:>6} {label:>6} {eps2:7g} {r.method:>7} '
                      f'{r.planning_time * 1e3:7.0f} {r.planning_time / t_topp:8.1f} '
                      f'{100 * r.diagnostics.get("gap_to_time_optimal", 0.0):6.1f}%  '
                      f'{r.diagnostics.get("shooting", "(shooting failed)")}')


if __name__ == '__main__':
    main(sys.argv[1:])
