"""
pmp's fallback answer: the direct problem on the plan's whole grid with its limits held
between the grid points (the check rounds of direct.within_limits), by the banded
interior-point method (grid_ipm.solve_within_limits, what the planner uses where the
shooting fails, from the TOPP-RA baseline's motion) and by the conic solver
(solve_direct with exact_limits, method direct's and the fallback's where the banded
method does not converge), on the grid of the planner's own request, measured in one
run: the TOPP-RA baseline's solve time, each solver's time and ratio to it, the check
rounds each needed, and the banded answer's cost against the conic one's.

Run: .venv/bin/python bench/fallback.py
"""

import time

import numpy as np

from te_planner import grid_ipm
from te_planner import planner as planner_module
from te_planner.direct import solve_direct
from te_planner.examples import random_walk_waypoints
from te_planner.model import RobotModel, example_robot_urdf
from te_planner.planner import Planner, PlannerSettings
from te_planner.pmp import warm_up

from long_walks import walk


class _Base(BaseException):
    """Carries the planner's prepared path (its grid, path dynamics, TOPP-RA baseline)
    out of a pmp request (a BaseException: the planner answers any Exception)."""


def _grab(self, base, *args):
    raise _Base(base)


def prepared(model, names, w, eps):
    """The planner's _Base of a pmp request (its pd_e, topp_seconds)."""
    real = planner_module.Planner._pmp
    planner_module.Planner._pmp = _grab
    try:
        Planner(model).plan(names, w, eps, 'pmp', PlannerSettings(planning_timeout=0.0))
    except _Base as got:
        return got.args[0]
    finally:
        planner_module.Planner._pmp = real
    raise RuntimeError('the request did not reach pmp')


def main():
    warm_up()
    arm = RobotModel.builtin()
    cases = [(f'arm walk {k}:{seed}', arm, arm.joint_names, walk(k, seed), e2)
             for k, seed in ((40, 1), (200, 3), (999, 0)) for e2 in (0.09, 1e-3)]
    for robot, urdf in (('panda', 'panda_description/urdf/panda.urdf'),
                        ('ur5', 'ur_description/urdf/ur5_robot.urdf'),
                        ('xarm7', 'xarm_description/urdf/xarm7.urdf')):
        model = RobotModel.from_urdf_file(example_robot_urdf(urdf))
        names = model.joint_names[:7]
        for e2 in (1e-2, 1e-4, 1e-5):
            cases.append((f'{robot} walk 40:1', model, names,
                          random_walk_waypoints(model, names, 40, 1), e2))
    print(f'{"case":>18} {"eps^2":>6} {"N":>6} {"toppra":>7} {"conic":>7} {"banded":>7} '
          f'{"conic/t":>7} {"banded/t":>8} {"conic/banded":>12} rounds  dJ (rel)')
    for label, model, names, w, e2 in cases:
        base = prepared(model, names, w, e2 ** 0.5)
        pd = base.pd_e
        start = time.perf_counter()
        ref = solve_direct(pd, e2 ** 0.5, exact_limits=True)
        t_conic = time.perf_counter() - start
        start = time.perf_counter()
        m = grid_ipm.solve_within_limits(pd, e2 ** 0.5, start=base.topp)
        t_banded = time.perf_counter() - start
        J = [x.duration + e2 * x.energy(pd) for x in (m, ref)]
        t = base.topp_seconds
        print(f'{label:>18} {e2:6.0e} {len(pd.s) - 1:6d} {t * 1e3:7.0f} {t_conic * 1e3:7.0f} '
              f'{t_banded * 1e3:7.0f} {t_conic / t:7.1f} {t_banded / t:8.1f} '
              f'{t_conic / t_banded:12.1f} {ref.check_rounds:>3}/{m.check_rounds:<3} '
              f'{(J[0] - J[1]) / J[1]:+.1e}', flush=True)
    print('(ms; toppra: the baseline\'s solve on the same grid; rounds: conic/banded)')


if __name__ == '__main__':
    np.seterr(all='ignore')
    main()
