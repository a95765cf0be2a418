"""
Planning time of real arms against the number of waypoints and against eps^2, in-process
(Planner.plan, 1 ms samples), all measured in one run:

- table A: the Panda (7 arm joints) and the UR5 on a smooth path (each joint a sine about
  mid-range, te_planner.examples.panda_sine_waypoints) of 5 to 1000 waypoints, eps^2 from
  1e-2 to 1e-5: the TOPP-RA, pmp and direct plans of the same path (planned in turn, the
  median of each), pmp / toppra and direct / pmp, and the method that answered the pmp
  request;
- table B: where a pmp plan's time goes (path dynamics, TOPP-RA, the seed of multiple
  shooting, the shooting, sampling and its check), from the plan's diagnostics.

Run: .venv/bin/python bench/scaling.py [--waypoints 5 10 50 200 1000] [--eps2 ...]
"""

import argparse
import statistics

from te_planner.examples import panda_sine_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.planner import Planner, PlannerSettings
from te_planner.pmp import warm_up

ROBOTS = (('panda', 'panda_description/urdf/panda.urdf', 7),
          ('ur5', 'ur_description/urdf/ur5_robot.urdf', 6))


def timed(planner, names, w, requests, settings, repeats):
    """Median planning times [s] and last answers of requests [(eps, method)], planned in
    turn, repeats rounds (so that a change of the machine's speed meanwhile is shared by
    the ratios)."""
    times = [[] for _ in requests]
    last = [None] * len(requests)
    for _ in range(repeats):
        for k, (eps, method) in enumerate(requests):
            last[k] = planner.plan(names, w, eps, method, settings)
            times[k].append(last[k].planning_time)
    return [statistics.median(t) for t in times], last


def sine_cases(waypoints):
    """(robot, planner, joint names, K, waypoints) of table A's paths: each robot's smooth
    path of K waypoints for each K of waypoints."""
    for robot, urdf, n in ROBOTS:
        model = RobotModel.from_urdf_file(example_robot_urdf(urdf))
        names = model.joint_names[:n]
        planner = Planner(model)
        for k in waypoints:
            yield robot, planner, names, k, panda_sine_waypoints(model.subset(names), k)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--waypoints', type=int, nargs='*', default=[5, 10, 50, 200, 1000])
    ap.add_argument('--eps2', type=float, nargs='*', default=[1e-2, 1e-3, 1e-4, 1e-5])
    ap.add_argument('--repeats', type=int, default=3)
    args = ap.parse_args()
    warm_up()
    settings = PlannerSettings(sample_period=0.001, planning_timeout=120.0)
    stages = []
    print('A. planning time [ms] against waypoints and eps^2 (in-process, 1 ms samples, '
          f'median of {args.repeats}; 1 run above 200 waypoints)')
    print(f'{"robot":>6} {"K":>5} {"eps^2":>7} {"toppra":>8} {"pmp":>8} {"direct":>8} '
          f'{"pmp/toppra":>10} {"direct/pmp":>10}  answered by')
    for robot, planner, names, k, w in sine_cases(args.waypoints):
        reps = args.repeats if k <= 200 else 1
        for eps2 in args.eps2:
            eps = eps2 ** 0.5
            (t_to, t_pmp, t_dir), (_, r, _) = timed(
                planner, names, w, [(0.0, 'toppra'), (eps, 'pmp'), (eps, 'direct')],
                settings, reps)
            how = f' ({r.diagnostics["shooting"]})' if r.method == 'pmp' else ''
            print(f'{robot:>6} {k:5d} {eps2:7g} {1e3 * t_to:8.0f} {1e3 * t_pmp:8.0f} '
                  f'{1e3 * t_dir:8.0f} {t_pmp / t_to:10.2f} {t_dir / t_pmp:10.2f}  '
                  f'{r.method}{how}', flush=True)
            if r.success:
                stages.append((robot, k, eps2, r.method, r.diagnostics['stage_times']))
    print('\nB. where the time of a pmp request goes [ms] (the same runs)')
    keys = ('path dynamics', 'toppra', 'seed', 'pmp', 'direct', 'sampling and its check')
    print(f'{"robot":>6} {"K":>5} {"eps^2":>7} ' + ' '.join(f'{k:>13}' for k in keys)
          + '  answered by')
    for robot, k, eps2, method, times in stages:
        print(f'{robot:>6} {k:5d} {eps2:7g} '
              + ' '.join(f'{1e3 * times.get(key, 0.0):13.1f}' for key in keys) + f'  {method}')


if __name__ == '__main__':
    main()
