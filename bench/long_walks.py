"""
Long random walks of the built-in arm (0.05 rad steps), where multiple shooting over the
whole path fails and pmp answers in pieces (te_planner.pmp.pieces), in-process
(Planner.plan, 1 ms samples), measured in one run: for each walk the TOPP-RA, pmp and
direct plans of the same path, pmp / toppra and pmp / direct, the strategy that answered
the pmp request and which rungs failed before it, and pmp's and direct's costs against
the direct optimum converged on fine uniform grids (the banded interior-point method on
K * 80, 160 and 320 intervals for K waypoints, Richardson-extrapolated; second order on
these walks).

Run: .venv/bin/python bench/long_walks.py [--walks K:SEED ...] [--eps 0.1]
     [--budget 300]     (default: 100:3 150:3 200:3 200:0 999:0)
"""

import argparse
import re
import time

import numpy as np

from te_planner.grid_ipm import solve_on_nodes
from te_planner.model import RobotModel
from te_planner.path import JointPath
from te_planner.path_dynamics import compute_path_dynamics
from te_planner.planner import Planner, PlannerSettings
from te_planner.pmp import warm_up

from accuracy import richardson


def walk(k, seed, step=0.05):
    """k waypoints of the built-in arm, a random walk of steps up to step rad per joint
    (test_reversal's)."""
    return np.cumsum(np.random.default_rng(seed).uniform(-step, step, (k, 2)), axis=0)


def converged(model, w, eps, k):
    """(limit, observed order, seconds): the direct optimum on uniform grids of k * 80,
    160 and 320 intervals (grid_ipm, limits at the grid points), extrapolated."""
    start = time.perf_counter()
    path = JointPath(w)
    J = []
    for n in (80 * k, 160 * k, 320 * k):
        pd = compute_path_dynamics(model, path, path.grid(n, per_turn=0))
        motion = solve_on_nodes(pd, eps, conic=False)
        J.append(motion.duration + eps ** 2 * motion.energy(pd))
    limit, order = richardson(np.array(J))
    return limit, order, time.perf_counter() - start


def failed_rungs(message):
    """The names of the rungs that failed before the answer, from a pmp answer's message."""
    before = message.split('before it: ', 1)
    if len(before) < 2:
        return []
    return re.findall(r'(?:^|; )([a-z][a-z ]+?): ', before[1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--walks', nargs='*', default=['100:3', '150:3', '200:3', '200:0', '999:0'])
    ap.add_argument('--eps', type=float, default=0.1)
    ap.add_argument('--budget', type=float, default=300.0)
    args = ap.parse_args()
    warm_up()
    model = RobotModel.builtin()
    names = model.joint_names
    settings = PlannerSettings(sample_period=0.001, planning_timeout=args.budget,
                               max_points=10_000_000)
    print(f'built-in arm, random walks of 0.05 rad steps, eps = {args.eps:g}, '
          f'planning_timeout {args.budget:g} s')
    print(f'{"walk":>9} {"toppra":>8} {"pmp":>8} {"direct":>8} {"/toppra":>8} {"/direct":>8} '
          f'{"pmp gap":>9} {"direct gap":>10} {"order":>5}  strategy (rungs failed before)')
    for spec in args.walks:
        k, seed = (int(v) for v in spec.split(':'))
        w = walk(k, seed)
        planner = Planner(model)
        t = {m: planner.plan(names, w, 0.0 if m == 'toppra' else args.eps, m, settings)
             for m in ('toppra', 'pmp', 'direct')}
        limit, order, _ = converged(model, w, args.eps, k)
        r = t['pmp']
        strategy = r.diagnostics.get('shooting') or f'({r.method} answered)'
        gap = {m: t[m].cost / limit - 1.0 for m in ('pmp', 'direct')}
        print(f'{spec:>9} {t["toppra"].planning_time:7.2f}s {r.planning_time:7.2f}s '
              f'{t["direct"].planning_time:7.2f}s '
              f'{r.planning_time / t["toppra"].planning_time:8.1f} '
              f'{r.planning_time / t["direct"].planning_time:8.2f} '
              f'{gap["pmp"]:9.1e} {gap["direct"]:10.1e} {order:5.2f}  {strategy} '
              f'({", ".join(failed_rungs(r.message)) or "none"})', flush=True)


if __name__ == '__main__':
    main()
