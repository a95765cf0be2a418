"""
Time-energy optimal motion by Pontryagin shooting (Shiller 1994).

Minimises J = t_f + eps^2 * integral(tau^T tau) dt along the path, rest to rest, under
the torque and velocity limits, by solving the optimality conditions of Pontryagin's
principle. One module per strategy, one list that tries them in turn:

- :mod:`.single`: single shooting on lam1(0), and the paper's continuation in eps;
- :mod:`.multiple`: multiple shooting from a coarse direct solution, with its velocity
  boundary arcs;
- :mod:`.pieces`: multiple shooting in pieces on long paths, Newton on the cuts' speeds;
- :mod:`.phases`: velocity boundary arcs joined phase by phase;
- :mod:`.ladder`: the rungs and the order they are tried in (:func:`solve`);
- :mod:`.common`: the solution, the motion, one shot and the shared checks;
- :mod:`.kernel`: the compiled integrator (numba).
"""

import numpy as np

from .common import (ARC_NAMES, PlanningTimeout, PmpFailure, PmpSolution, ShotMotion,
                     initial_costate, reaches_velocity_limit, seed_arcs)
from .ladder import RUNGS, Problem, solve

__all__ = ['ARC_NAMES', 'PlanningTimeout', 'PmpFailure', 'PmpSolution', 'Problem', 'RUNGS',
           'ShotMotion', 'initial_costate', 'reaches_velocity_limit', 'seed_arcs', 'solve',
           'warm_up']


def warm_up():
    """Compile (or load from numba's cache) the kernel on a one-joint problem."""
    from ..path_dynamics import PathDynamics
    from . import kernel as K
    from .multiple import solve as multiple_solve
    from ..sampling import GridMotion
    s = np.linspace(0.0, 1.0, 5)
    coef = np.zeros((4, 4, 5))
    coef[:, 0, 0] = 1.0  # m = 1, b = g = 0, q' = 1, q'' = 0
    coef[:, 0, 3] = 1.0
    ones = np.ones((5, 1))
    pd = PathDynamics(s=s, q=s[:, None], dq=ones, ddq=0 * ones, m=ones, b=0 * ones,
                      g=0 * ones, tau_lo=np.array([-1e3]), tau_hi=np.array([1e3]),
                      v_max=np.array([1e3]), coef=coef, breaks=np.array([0.5]))
    from ..grid_ipm import solve_x
    solve_x(pd, 0.25, np.arange(5))    # the seeds' interior-point method
    sol = solve(Problem(pd, 0.25, 1.0, n_steps=200))
    sol.motion.state(sol.motion.t[:3])
    # multiple shooting's kernel functions, from the exact one-joint optimum (a cubic s(t))
    t_f = (36 * 0.25) ** 0.25
    tt = np.linspace(0, t_f, 9)
    sg = 3 * tt ** 2 / t_f ** 2 - 2 * tt ** 3 / t_f ** 3
    try:
        multiple_solve(pd, 0.25, GridMotion(sg, (6 * tt / t_f ** 2 - 6 * tt ** 2 / t_f ** 3) ** 2),
                       [], n_seg=4, n_steps=200)
    except PmpFailure:
        pass
    K.boundary(pd.s, pd.coef, pd.velocity_state(), 0, 0.5)
    K.exit_chain(pd.s, pd.coef, pd.breaks, pd.tau_lo, pd.tau_hi, pd.velocity_state(), 0.25, 0,
                 0.25, -1.0, np.array([0.5, 0.75]), 0.01, 1000, True, np.empty((2, 6)))
    # the one-state formulas of multiple shooting's residual rows, which this small problem's
    # solve does not reach (compiled inside a plan, they made one of the fuzz test's plans
    # overrun its 0.5 s budget by 2 s)
    K.torque_bounds_at(pd.s, pd.coef, pd.tau_lo, pd.tau_hi, 0.5, 1.0)
    K.interior_control_at(pd.s, pd.coef, 0.25, 0.5, 1.0, -1.0)
    K.lam2_of_control_at(pd.s, pd.coef, 0.25, 0.5, 1.0, 0.5)
