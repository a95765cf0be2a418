"""
Benchmarks of te_planner, all measured in one run on this machine.

1. Service round trips (the node started as a user does): median wall time of
   toppra, pmp and direct plans for a few paths and eps^2, their costs, and the
   ratios pmp/toppra and direct/pmp; the built-in arm (a), the Panda from its
   URDF (b), the UR5 (d); time_factor requests against one pmp plan (c).
2. Planning cost against the grid size (in-process Planner), N = 100 .. 2000, and
   (2b) of pmp against its RK4 steps.
3. Convergence of the direct method with the grid against the pmp cost (from above on
   the built-in arm, from below where velocity limits are active: the Panda).

Run: scripts/bench   (or .venv/bin/python bench/benchmark.py [--repeats 7])
"""

import argparse
import os
import random
import statistics
import sys
import time

import numpy as np

from te_planner.client import PlanClient, start_node, stop_node
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.direct import solve_direct
from te_planner.examples import panda_sine_waypoints, random_walk_waypoints
from te_planner.planner import Planner, PlannerSettings
from te_planner.sampling import sample_trajectory

ARM_CASES = [
    ('arm bend', ['joint1', 'joint2'], [[0.0, 0.0], [1.0, 0.5], [1.5, 1.5]]),
    ('arm s-curve', ['joint1', 'joint2'],
     [[0.0, 0.0], [0.6, -0.4], [1.2, 0.3], [1.6, 1.2], [2.2, 1.0]]),
]


def _arm_200():
    """200 waypoints on the built-in arm: along the s-curve's spline, and a random walk."""
    path = JointPath(ARM_CASES[1][2])
    smooth = path(np.linspace(0.0, path.length, 200))
    walk = np.cumsum(np.random.default_rng(7).uniform(-1.0, 1.0, (200, 2)) * 0.02, axis=0)
    return [('arm 200 wp', ['joint1', 'joint2'], smooth.tolist()),
            ('arm walk 200', ['joint1', 'joint2'], walk.tolist())]


def _median_calls(client, names, w, requests, repeats):
    """Median round trips [s] and last answers of requests [(eps, method, time_factor)],
    called in turn, repeats rounds: a change of the machine's speed during the rounds (its
    timings vary by 20-50 % between runs, and sometimes within one) is shared by all of
    them, so the ratios between them hold."""
    times = [[] for _ in requests]
    last = [None] * len(requests)
    for _ in range(repeats):
        for k, (eps, method, factor) in enumerate(requests):
            t0 = time.perf_counter()
            last[k] = client.plan(names, w, eps, method, time_factor=factor)
            times[k].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times], last


def _start(ros_args):
    """A node of the benchmark's own (localhost discovery, a random domain)."""
    env = os.environ.copy()
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(random.randint(30, 90)))
    os.environ.update(env)
    return start_node(ros_args, env=env, stdout=open(os.devnull, 'w'),
                      stderr=open(os.devnull, 'w'))


def service_table(title, ros_args, cases, eps2s, repeats):
    """Median service round trips of toppra, pmp and direct plans on one node."""
    proc = _start(ros_args)
    try:        # the node is stopped whatever happens, a closed stdout included
        print(f'\n{title} (median of {repeats}), ms')
        print(f'{"case":>12} {"eps^2":>7} {"toppra":>8} {"pmp":>8} {"direct":>8} '
              f'{"pmp/toppra":>10} {"direct/pmp":>10} {"J pmp":>10} {"J direct":>10} '
              f'{"pmp used":>9}')
        with PlanClient(wait=60) as client:
            for name, names, w in cases:
                for eps2 in eps2s:
                    eps = eps2 ** 0.5
                    (t_to, t_pmp, t_dir), (_, r_pmp, r_dir) = _median_calls(
                        client, names, w, [(0.0, 'toppra', 0.0), (eps, 'pmp', 0.0),
                                           (eps, 'direct', 0.0)], repeats)
                    print(f'{name:>12} {eps2:7g} {t_to * 1e3:8.1f} {t_pmp * 1e3:8.1f} '
                          f'{t_dir * 1e3:8.1f} {t_pmp / t_to:10.2f} {t_dir / t_pmp:10.2f} '
                          f'{r_pmp.cost:10.6f} {r_dir.cost:10.6f} {r_pmp.method:>9}')
    finally:
        stop_node(proc)


ARM_200 = _arm_200()


def time_factor_table(title, ros_args, cases, repeats):
    """Round trips of time_factor requests against one pmp plan of the same path (at the
    eps found); a factor beyond the path's slowest optimum is refused (its time shown)."""
    proc = _start(ros_args)
    try:        # the node is stopped whatever happens, a closed stdout included
        print(f'\n{title} (median of {repeats}), ms')
        print(f'{"case":>12} {"f":>5} {"pmp(eps)":>9} {"factor":>8} {"ratio":>6} '
              f'{"t_f/t_opt":>9} {"eps found":>10} {"method":>7}')
        with PlanClient(wait=60) as client:
            for name, names, w in cases:
                for f in (1.05, 1.15, 1.5):
                    r = client.plan(names, w, -1.0, 'pmp', time_factor=f)   # the eps found
                    requests = [(-1.0, 'pmp', f)] + ([(r.epsilon, 'pmp', 0.0)] if r.success
                                                     else [])
                    ts, (r, *_) = _median_calls(client, names, w, requests, repeats)
                    t_f = ts[0]
                    if not r.success:
                        print(f'{name:>12} {f:5g} {"":>9} {t_f * 1e3:8.1f}  refused: '
                              f'{r.message[:60]}')
                        continue
                    t_one = ts[1]
                    print(f'{name:>12} {f:5g} {t_one * 1e3:9.1f} {t_f * 1e3:8.1f} '
                          f'{t_f / t_one:6.2f} {r.motion_time / r.time_optimal_time:9.5f} '
                          f'{r.epsilon:10.4g} {r.method:>7}')
    finally:
        stop_node(proc)


def panda_walks(panda, names):
    """The real-arm test set's Panda random walks of 5 and 10 waypoints."""
    return [(f'panda {k} wp', names, random_walk_waypoints(panda, names, k, seed=k).tolist())
            for k in (5, 10)]


def panda_case():
    """The Panda (7 arm joints, fingers held) and its 10-waypoint benchmark path."""
    urdf = example_robot_urdf('panda_description/urdf/panda.urdf')
    panda = RobotModel.from_urdf_file(urdf)
    names = panda.joint_names[:7]
    return urdf, panda, names, panda_sine_waypoints(panda.subset(names))


def inprocess_cases():
    """(name, model, joint names, waypoints) of the in-process tables: the built-in arm's
    S-curve and the Panda path."""
    _, panda, names, w = panda_case()
    return [('arm s-curve', RobotModel.builtin(), ARM_CASES[1][1], ARM_CASES[1][2]),
            ('panda 10 wp', panda, names, w)]


def grid_table():
    print('\n2. planning time [ms] against the grid size (in-process, median of 3)')
    cases = inprocess_cases()
    print(f'{"case":>12} {"N":>6} {"toppra":>8} {"pmp":>8} {"pmp/toppra":>10} {"pmp used":>9}')
    for name, model, names, w in cases:
        planner = Planner(model)
        for n in (100, 250, 500, 1000, 2000):
            s = PlannerSettings(grid_points=n)
            t = {}
            for method in ('toppra', 'pmp'):
                runs = []
                for _ in range(3):
                    r = planner.plan(names, w, 0.005 ** 0.5, method, s)
                    runs.append(r.planning_time)
                t[method] = statistics.median(runs)
            print(f'{name:>12} {n:6d} {t["toppra"] * 1e3:8.1f} {t["pmp"] * 1e3:8.1f} '
                  f'{t["pmp"] / t["toppra"]:10.2f} {r.method:>9}')


def steps_table():
    print('\n2b. pmp planning time [ms] against pmp_steps (RK4 steps; in-process, N = 1000, '
          'median of 3)')
    cases = inprocess_cases()
    print(f'{"case":>12} {"steps":>6} {"pmp":>8} {"J pmp":>12} {"pmp used":>9}')
    for name, model, names, w in cases:
        planner = Planner(model)
        for steps in (500, 1000, 2000, 4000, 8000):
            s = PlannerSettings(pmp_steps=steps)
            runs = [planner.plan(names, w, 0.005 ** 0.5, 'pmp', s) for _ in range(3)]
            t = statistics.median(r.planning_time for r in runs)
            print(f'{name:>12} {steps:6d} {t * 1e3:8.1f} {runs[-1].cost:12.8f} '
                  f'{runs[-1].method:>9}')


def convergence_table():
    print('\n3. direct method: cost against grid size, built-in arm, s-curve, vs pmp')
    model = RobotModel.builtin()
    w = ARM_CASES[1][2]
    path = JointPath(w)
    planner = Planner(model)
    for eps2 in (0.005, 1e-4):
        r = planner.plan(ARM_CASES[1][1], w, eps2 ** 0.5, 'pmp')
        print(f'  eps^2 = {eps2:g}: pmp J = {r.cost:.8f} ({r.method})')
        print(f'  {"N":>6} {"J direct":>12} {"J/J_pmp - 1":>12} {"time [s]":>9}')
        for n in (100, 200, 400, 800, 1600):
            pd = compute_path_dynamics(model, path, path.grid(n))
            t0 = time.perf_counter()
            m = solve_direct(pd, eps2 ** 0.5)
            dt = time.perf_counter() - t0
            J = m.duration + eps2 * m.energy(pd)
            print(f'  {n:6d} {J:12.8f} {J / r.cost - 1:12.2e} {dt:9.2f}')
    print('\n3b. direct method with active velocity limits (Panda 10 wp, eps^2 = 0.005), vs pmp')
    _, panda, names, w = panda_case()
    sub = panda.subset(names)
    path = JointPath(w)
    r = Planner(panda).plan(names, w, 0.005 ** 0.5, 'pmp')
    print(f'  pmp J = {r.cost:.8f} ({r.method}, {r.diagnostics.get("shooting", "")})')
    print(f'  {"N":>6} {"J direct":>12} {"J/J_pmp - 1":>12} {"time [s]":>9} '
          f'{"max qd/v_max - 1 (1 ms samples)":>32}')
    for n in (250, 500, 1000, 2000):
        pd = compute_path_dynamics(sub, path, path.grid(n))
        t0 = time.perf_counter()
        m = solve_direct(pd, 0.005 ** 0.5)
        dt = time.perf_counter() - t0
        J = m.duration + 0.005 * m.energy(pd)
        qd = sample_trajectory(sub, path, m, 0.001).qd
        over = np.max(np.abs(qd) / sub.velocity_limits) - 1
        print(f'  {n:6d} {J:12.8f} {J / r.cost - 1:12.2e} {dt:9.2f} {over:32.2e}')


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument('--repeats', type=int, default=7)
    args = p.parse_args(argv)
    print(f'python {sys.version.split()[0]}, {os.cpu_count()} cores')
    service_table('1a. service round trips, built-in arm', [], ARM_CASES + ARM_200,
                  (0.1, 0.005, 1e-4), args.repeats)
    time_factor_table('1c. time_factor round trips, built-in arm', [], ARM_CASES, args.repeats)
    urdf, panda, names, w = panda_case()
    time_factor_table('1c. time_factor round trips, Panda', ['-p', f'urdf_file:={urdf}'],
                      panda_walks(panda, names) + [('panda sine', names, w.tolist())],
                      args.repeats)
    service_table('1b. service round trips, Panda (gravity, velocity limits)',
                  ['-p', f'urdf_file:={urdf}'], [('panda 10 wp', names, w.tolist())],
                  (0.01, 0.005, 0.001), args.repeats)
    ur5 = example_robot_urdf('ur_description/urdf/ur5_robot.urdf')
    model = RobotModel.from_urdf_file(ur5)
    service_table('1d. service round trips, UR5 (gravity)', ['-p', f'urdf_file:={ur5}'],
                  [('ur5 200 wp', model.joint_names,
                    panda_sine_waypoints(model, 200).tolist())], (0.01, 0.001, 1e-4),
                  args.repeats)
    grid_table()
    steps_table()
    convergence_table()


if __name__ == '__main__':
    main()
