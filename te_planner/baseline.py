"""
Time-optimal baseline (eps = 0) by TOPP-RA.

TOPP-RA (Pham and Pham, 2018; the ``toppra`` package) is given the path
dynamics already tabulated by :mod:`te_planner.path_dynamics` (the same
m, b, g that every method here uses) as a toppra ``LinearConstraint``, so the
inverse dynamics is evaluated once per grid point, not once per toppra call.
Velocity limits become a bound on sd^2. Interpolation discretisation is used
(constraints at both ends of each interval), which is the more accurate of
toppra's two schemes.
"""

import logging

import numpy as np
import toppra
from toppra.constraint import DiscretizationType, LinearConstraint
from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate
from toppra.interpolator import AbstractGeometricPath

from .sampling import GridMotion

logging.getLogger('toppra').setLevel(logging.ERROR)


class _PathAdapter(AbstractGeometricPath):
    """A JointPath seen as a toppra geometric path."""

    def __init__(self, path):
        self._path = path

    def __call__(self, s, order=0):
        return self._path(s, order)

    @property
    def dof(self):
        return self._path.n

    @property
    def path_interval(self):
        return np.array([0.0, self._path.length])

    @property
    def waypoints(self):
        return self._path.knots, self._path.waypoints


class _PathDynamicsConstraint(LinearConstraint):
    """Torque limits (and velocity limits as an sd^2 bound) from tabulated path dynamics."""

    def __init__(self, pd):
        super().__init__()
        self._pd = pd
        self.identical = True
        self.set_discretization_type(DiscretizationType.Interpolation)

    def get_dof(self):
        return self._pd.n

    def compute_constraint_params(self, path, gridpoints):
        pd = self._pd
        if len(gridpoints) != len(pd.s) or not np.allclose(gridpoints, pd.s):
            raise ValueError('toppra grid must be the path-dynamics grid')
        n = pd.n
        F = np.vstack([np.eye(n), -np.eye(n)])
        h = np.concatenate([pd.tau_hi, -pd.tau_lo])
        xb = pd.x_max_velocity()
        xbound = np.column_stack([np.zeros_like(xb), np.minimum(xb, 1e12)])
        a, b, c, F, h, _, _ = canlinear_colloc_to_interpolate(pd.m, pd.b, pd.g, F, h, None, None,
                                                              pd.s, identical=True)
        return a, b, c, F, h, None, xbound  # toppra's order: ..., ubound, xbound


def solve_time_optimal(path, pd):
    """
    Time-optimal rest-to-rest motion along ``path`` under the limits in ``pd``.

    Returns a :class:`GridMotion` on pd.s, or None if TOPP-RA finds the path not
    controllable (no admissible motion).
    """
    algo = toppra.algorithm.TOPPRA([_PathDynamicsConstraint(pd)], _PathAdapter(path),
                                   gridpoints=pd.s, solver_wrapper='seidel')
    _, sd, _ = algo.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        return None
    x = sd ** 2
    x[0] = x[-1] = 0.0
    return GridMotion(pd.s, x)
