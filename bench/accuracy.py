"""
pmp against direct at the accuracy pmp reaches (real arms, in-process, 1 ms samples).

For the Panda (7 arm joints) and the UR5 on table A's smooth paths (10 and 200
waypoints), eps^2 = 1e-3 and 1e-5: the pmp answer (default grid_points 1000) and the
direct answers on grid_points 1000, 2000, 4000, 8000, each with its planning time. The
reference optimum is the Richardson limit of the direct answers on the last three grids
(with their observed order); each answer's cost error is relative to it. The last columns
give the finest grid's error and time against pmp's: direct on a grid fine enough to be
as accurate as pmp is at least that much slower (it converges to pmp's accuracy only
beyond these grids).

Run: .venv/bin/python bench/accuracy.py [--grids 1000 2000 4000 8000]
"""

import argparse
from dataclasses import replace

import numpy as np

from te_planner.planner import PlannerSettings
from te_planner.pmp import warm_up

from scaling import sine_cases


def richardson(costs):
    """The limit of the last three costs (grids doubling) with their observed order."""
    d1, d2 = costs[-3] - costs[-2], costs[-2] - costs[-1]
    order = float(np.clip(np.log2(d1 / d2), 0.5, 4.0)) if d1 * d2 > 0 else 1.0
    return costs[-1] - d2 / (2.0 ** order - 1.0), order


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--grids', type=int, nargs='*', default=[1000, 2000, 4000, 8000])
    ap.add_argument('--waypoints', type=int, nargs='*', default=[10, 200])
    ap.add_argument('--eps2', type=float, nargs='*', default=[1e-3, 1e-5])
    args = ap.parse_args()
    warm_up()
    print('C. pmp against direct at the accuracy pmp reaches (in-process, 1 ms samples); '
          'errors relative to the Richardson limit of direct on the last three grids')
    print(f'{"robot":>6} {"K":>4} {"eps^2":>7} {"pmp ms":>7} {"pmp err":>9} '
          + ' '.join(f'{"d" + str(g) + " ms":>9} {"err":>8}' for g in args.grids)
          + f' {"order":>5} {"finest/pmp":>10}  pmp used')
    for robot, planner, names, k, w in sine_cases(args.waypoints):
        for eps2 in args.eps2:
            eps = eps2 ** 0.5
            base = PlannerSettings(sample_period=0.001, planning_timeout=600.0)
            p = planner.plan(names, w, eps, 'pmp', base)
            d = [planner.plan(names, w, eps, 'direct', replace(base, grid_points=g))
                 for g in args.grids]
            if not (p.success and all(r.success for r in d)):
                print(f'{robot:>6} {k:4d} {eps2:7g}  failed: '
                      + '; '.join(r.message[:80] for r in [p] + d if not r.success))
                continue
            limit, order = richardson(np.array([r.cost for r in d]))
            err = [abs(r.cost / limit - 1.0) for r in d]
            print(f'{robot:>6} {k:4d} {eps2:7g} {1e3 * p.planning_time:7.0f} '
                  f'{abs(p.cost / limit - 1.0):9.1e} '
                  + ' '.join(f'{1e3 * r.planning_time:9.0f} {e:8.1e}'
                             for r, e in zip(d, err))
                  + f' {order:5.2f} {d[-1].planning_time / p.planning_time:10.1f}  '
                  f'{p.method}', flush=True)


if __name__ == '__main__':
    main()
