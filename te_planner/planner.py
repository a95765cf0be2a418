"""
One planning request, from waypoints to a sampled trajectory (no ROS here).

:class:`Planner` validates a request (every error names the field, the joint
and the value), builds the path and its dynamics, computes the TOPP-RA
time-optimal motion (always: it is the baseline reported with every answer and
the time scale of the shooting), then the motion of the method asked for:

- ``toppra``: the time-optimal motion (also whenever eps = 0);
- ``pmp``: Pontryagin shooting (:mod:`te_planner.pmp`), redone with velocity
  boundary arcs when its motion breaks a joint velocity limit; if shooting fails
  the answer comes from ``direct`` and says so;
- ``direct``: the convex transcription (:mod:`te_planner.direct`).

It returns a :class:`PlanResult`; infeasible or invalid requests are results
with success = False, never exceptions.
"""

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from .baseline import solve_time_optimal
from .direct import DirectFailure, solve_direct
from .model import ModelError
from .path import JointPath
from .path_dynamics import compute_path_dynamics
from . import pmp
from .sampling import check_samples, sample_times, sample_trajectory

METHODS = ('pmp', 'direct', 'toppra')
MAX_EPSILON = 100.0
# the shortest step between consecutive waypoints (joint-space distance [rad or m]): a
# waypoint closer than this to the one before it is dropped
MIN_STEP = 1e-6


class PlanningError(ValueError):
    """A request that cannot be planned; the message says which field and value."""


class SampleCheckError(RuntimeError):
    """The published samples disagree with the motion or the cost (a bug: strict_checks)."""


# TE_PLANNER_STRICT_CHECKS=1 (the test suite sets it) makes a failed sample check fail the
# request as an internal error; otherwise the answer says so in its message
STRICT_CHECKS = os.environ.get('TE_PLANNER_STRICT_CHECKS', '') == '1'


@dataclass(frozen=True)
class PlannerSettings:
    """
    Settings of one request (a snapshot of the node's parameters).

    epsilon: default eps (>= 0); method: default method; grid_points: intervals of
    the path grid (TOPP-RA, direct, and the path-dynamics splines of pmp);
    pmp_steps: RK4 steps over the motion; sample_period [s] of the output;
    max_waypoints: cap on the waypoints of one request; planning_timeout [s]
    (0: none, else it covers the whole request, sampling included); tolerance: relative
    tolerance for limits and end residuals; max_points: the most trajectory points one
    answer may hold (checked before sampling);
    strict_checks: a failed check of the published samples
    (:func:`te_planner.sampling.check_samples`) fails the request as an internal
    error instead of being reported in the message.
    """

    epsilon: float = 0.1
    method: str = 'pmp'
    grid_points: int = 1000
    pmp_steps: int = 2000
    sample_period: float = 0.01
    max_waypoints: int = 1000
    planning_timeout: float = 10.0
    tolerance: float = 1e-6
    max_points: int = 100000
    strict_checks: bool = STRICT_CHECKS


@dataclass
class PlanResult:
    """Outcome of one request; units as in the service definition."""

    success: bool
    message: str
    method: str = ''
    epsilon: float = 0.0
    motion_time: float = 0.0
    energy: float = 0.0
    cost: float = 0.0
    time_optimal_time: float = 0.0
    planning_time: float = 0.0
    joint_names: list = field(default_factory=list)
    trajectory: object = None          # SampledTrajectory
    motion: object = None              # GridMotion or ShotMotion
    time_optimal_motion: object = None
    path: object = None
    path_dynamics: object = None
    diagnostics: dict = field(default_factory=dict)


def _check_deadline(deadline, settings, stage):
    if deadline is not None and time.monotonic() > deadline:
        raise PlanningError(f'planning_timeout ({settings.planning_timeout} s) ran out after '
                            f'{stage}')


def _fmt(x):
    return f'{x:.6g}'


class Planner:
    """
    Plans along waypoint paths for one robot.

    model: the :class:`te_planner.model.RobotModel` of all plannable joints (a
    request may name a subset; the others are held at the model's
    hold_positions).
    """

    def __init__(self, model):
        self.model = model
        self._subsets = {}

    # ---------------------------------------------------------------- requests
    def plan(self, joint_names, waypoints, epsilon=-1.0, method='',
             settings=PlannerSettings()):
        """
        Plan one request.

        joint_names: names of the joints the waypoints list, in any order;
        waypoints: (K, len(joint_names)) positions; epsilon < 0 or method '' take the
        settings' defaults.
        """
        start = time.monotonic()
        try:
            result = self._plan(joint_names, waypoints, epsilon, method, settings, start)
        except (PlanningError, ModelError) as exc:
            result = PlanResult(success=False, message=str(exc))
        except SampleCheckError as exc:
            result = PlanResult(success=False, message='internal error: the published samples '
                                f'fail their check: {exc}')
        except Exception as exc:  # a bug must not take the caller down: report it
            result = PlanResult(success=False, message=f'internal error: {exc!r}')
        result.planning_time = time.monotonic() - start
        return result

    def _model_for(self, names):
        key = tuple(sorted(names))
        if key not in self._subsets:
            if set(names) == set(self.model.joint_names):
                self._subsets[key] = self.model
            else:
                self._subsets[key] = self.model.subset(names)
        return self._subsets[key]

    def _validate(self, joint_names, waypoints, epsilon, method, settings):
        eps = float(epsilon)
        if math.isnan(eps) or math.isinf(eps) or eps > MAX_EPSILON:
            raise PlanningError(f'epsilon is {eps}: it must be finite and at most {MAX_EPSILON} '
                                f'(negative: use the node default {settings.epsilon})')
        if eps < 0:
            eps = settings.epsilon
        method = method or settings.method
        if method not in METHODS:
            raise PlanningError(f'method {method!r} is unknown: use one of {", ".join(METHODS)} '
                                '(or empty for the node default)')
        names = list(joint_names)
        if not names:
            raise PlanningError('path.joint_names is empty: name the joints the waypoints move')
        for i, name in enumerate(names):
            if not isinstance(name, str) or not name:
                raise PlanningError(f'path.joint_names[{i}] is {name!r}: a joint name is needed')
            if name not in self.model.joint_names:
                raise PlanningError(
                    f'path.joint_names[{i}] {name!r} is not a joint of the model '
                    f'(its joints: {", ".join(self.model.joint_names)})')
            if names.index(name) != i:
                raise PlanningError(f'path.joint_names[{i}] {name!r} is listed twice '
                                    f'(first at index {names.index(name)})')
        if len(waypoints) < 2:
            raise PlanningError(f'path.points has {len(waypoints)} point(s): a path needs at '
                                'least 2 waypoints')
        if len(waypoints) > settings.max_waypoints:
            raise PlanningError(f'path.points has {len(waypoints)} points: at most '
                                f'{settings.max_waypoints} are accepted (max_waypoints)')
        rows = []
        for k, w in enumerate(waypoints):
            w = np.asarray(w, dtype=float).ravel()
            if w.shape != (len(names),):
                raise PlanningError(f'path.points[{k}].positions has {w.size} values for '
                                    f'{len(names)} joint_names')
            for i, v in enumerate(w):
                if not math.isfinite(v):
                    raise PlanningError(f'path.points[{k}].positions[{i}] (joint {names[i]!r}) '
                                        f'is {v}: positions must be finite')
            rows.append(w)
        model = self._model_for(names)
        order = [names.index(n) for n in model.joint_names]
        W = np.array(rows)[:, order]
        for k, w in enumerate(W):
            for i, v in enumerate(w):
                lo, hi = model.position_lower[i], model.position_upper[i]
                if not lo <= v <= hi:
                    raise PlanningError(
                        f'path.points[{k}].positions[{names.index(model.joint_names[i])}] '
                        f'(joint {model.joint_names[i]!r}) = {_fmt(v)} is outside the joint '
                        f'limits [{_fmt(lo)}, {_fmt(hi)}]')
        # a waypoint within MIN_STEP of the one kept before it is dropped (a pause is not a
        # path, and a spline segment that short bends without bound); nothing left to move
        # along is an error
        keep = [0]
        for k in range(1, len(W)):
            if np.linalg.norm(W[k] - W[keep[-1]]) >= MIN_STEP:
                keep.append(k)
        if len(keep) < 2:
            if np.all(W == W[0]):
                raise PlanningError('all waypoints in path.points are equal: there is no '
                                    'motion to plan')
            far = int(np.argmax(np.linalg.norm(W - W[0], axis=1)))
            raise PlanningError(
                f'the path is too short to plan: every waypoint of path.points is within '
                f'{_fmt(np.linalg.norm(W[far] - W[0]))} of waypoint 0 (the farthest: waypoint '
                f'{far}), below the shortest step {MIN_STEP:g} (joint-space distance, rad or m)')
        return model, W[keep], eps, method, len(W) - len(keep), [int(k) for k in keep]

    def _plan(self, joint_names, waypoints, epsilon, method, settings, start):
        model, W, eps, method, dropped, kept = self._validate(joint_names, waypoints, epsilon,
                                                              method, settings)
        deadline = start + settings.planning_timeout if settings.planning_timeout > 0 else None
        path = JointPath(W)
        pd = compute_path_dynamics(model, path, path.grid(settings.grid_points))
        _check_deadline(deadline, settings, 'the path dynamics')
        self._check_feasible(model, path, pd, kept)
        topp = solve_time_optimal(path, pd)
        _check_deadline(deadline, settings, 'the time-optimal baseline')
        if topp is None:
            raise PlanningError('no motion along this path respects the torque and velocity '
                                'limits (TOPP-RA: not controllable)')
        diag = {'dropped_duplicate_waypoints': dropped, 'grid_intervals': len(pd.s) - 1}
        notes = []
        if dropped:
            notes.append(f'dropped {dropped} repeated waypoint(s) (each within {MIN_STEP:g} '
                         'of the waypoint before it)')
        used = method
        if eps ** 2 < np.finfo(float).tiny or method == 'toppra':
            used, motion = 'toppra', topp
            if method != 'toppra':
                notes.append('eps = 0: time-optimal (TOPP-RA)' if eps == 0 else
                             f'eps = {eps:g} gives eps^2 = {eps ** 2:g}, below the smallest '
                             'normal double: planned as the time-optimal problem (TOPP-RA)')
        elif method == 'pmp':
            motion, used = self._pmp(model, path, pd, eps, topp, settings, deadline, diag, notes)
        else:
            motion = self._direct(pd, eps, diag, deadline, settings)
        energy = motion.energy(pd)
        eps_used = 0.0 if used == 'toppra' else eps
        points = len(sample_times(motion.duration, settings.sample_period))
        if points > settings.max_points:
            raise PlanningError(
                f'the motion takes {_fmt(motion.duration)} s: at sample_period '
                f'{_fmt(settings.sample_period)} s that is {points} trajectory points, more '
                f'than max_trajectory_points ({settings.max_points}); raise sample_period or '
                'max_trajectory_points (or lower epsilon for a faster motion)')
        traj = sample_trajectory(model, path, motion, settings.sample_period)
        check = check_samples(path, motion, traj, eps_used ** 2, motion.duration +
                              eps_used ** 2 * energy)
        diag['sample_check'] = check
        if not check.ok:
            if settings.strict_checks:
                raise SampleCheckError(check.describe(model.joint_names))
            notes.append('WARNING, the published samples fail their check: '
                         + check.describe(model.joint_names))
        _check_deadline(deadline, settings, 'sampling the trajectory')
        diag['max_torque_ratio'] = float(np.max(np.abs(traj.tau) / model.torque_limits))
        diag['max_velocity_ratio'] = float(np.max(np.abs(traj.qd) / model.velocity_limits))
        t_f = motion.duration
        diag['gap_to_time_optimal'] = gap = t_f / topp.duration - 1.0
        if gap >= 0 or used == 'toppra':
            msg = [f'{used}: t_f = {_fmt(t_f)} s ({100 * gap:+.2f} % vs time-optimal '
                   f'{_fmt(topp.duration)} s)']
        else:
            # TOPP-RA holds the limits at both ends of each of its grid intervals with one
            # sdd, so on torque-bound arcs its time is first-order accurate and above the
            # time optimum: a plan near the time optimum can be faster than it
            msg = [f'{used}: t_f = {_fmt(t_f)} s (at the time-optimal time to the accuracy of '
                   f'the time-optimal baseline: TOPP-RA on {len(pd.s) - 1} grid intervals, '
                   f'{_fmt(topp.duration)} s, errs above the time optimum by the '
                   f'{100 * -gap:.2f} % it is slower than this plan)']
        if 'shooting_residual' in diag:
            msg.append(f'{diag["shooting"]}: residual {diag["shooting_residual"]:.1e}, '
                       f'max|H| {diag["max_abs_H"]:.1e}, {diag["shots"]} shots')
            msg.append('arcs ' + ', '.join(
                f'{a}{f" ({model.joint_names[j]})" if j >= 0 else ""} [{s0:.3f}, {s1:.3f}]'
                for a, s0, s1, j in diag['arcs']))
        msg += notes
        return PlanResult(success=True, message='; '.join(msg), method=used, epsilon=eps_used,
                          motion_time=t_f, energy=energy, cost=t_f + eps_used ** 2 * energy,
                          time_optimal_time=topp.duration, joint_names=list(model.joint_names),
                          trajectory=traj, motion=motion, time_optimal_motion=topp, path=path,
                          path_dynamics=pd, diagnostics=diag)

    # ---------------------------------------------------------------- methods
    def _pmp(self, model, path, pd, eps, topp, settings, deadline, diag, notes):
        """
        The PMP ladder (te_planner.pmp.ladder: single shooting, multiple shooting from a
        coarse direct seed with its velocity arcs, velocity arcs phase by phase,
        continuation); direct when every rung fails.

        The TOPP-RA profile is pointwise the fastest feasible one, so if it stays below
        every velocity limit, so does the optimum, and the rungs that cannot ride a
        velocity limit are tried first.
        """
        problem = pmp.Problem(pd, eps ** 2, topp.duration,
                              velocity_limited=bool(pmp.seed_arcs(pd, topp)),
                              n_steps=settings.pmp_steps, deadline=deadline,
                              tol=settings.tolerance)
        try:
            sol = pmp.solve(problem)
        except pmp.PlanningTimeout:
            raise PlanningError(f'planning_timeout ({settings.planning_timeout} s) ran out '
                                'before the PMP shooting converged') from None
        except pmp.PmpFailure as exc:
            notes.append(f'pmp failed ({exc}); answered by direct')
            return self._direct(pd, eps, diag, deadline, settings), 'direct'
        if sol.failed:
            notes.append('before it: ' + '; '.join(sol.failed))
        diag.update(shooting=sol.method, shooting_residual=sol.residual,
                    max_abs_H=sol.max_abs_H, shots=sol.shots, arcs=sol.arcs(),
                    lam1=sol.lam1, lam2=sol.lam2, continuation=sol.continuation)
        return sol.motion, 'pmp'

    @staticmethod
    def _direct(pd, eps, diag, deadline, settings):
        try:
            motion = solve_direct(pd, eps, deadline)
        except DirectFailure as exc:
            if deadline is not None and time.monotonic() >= deadline:
                raise PlanningError(f'planning_timeout ({settings.planning_timeout} s) ran out '
                                    f'in the direct method: {exc}') from None
            raise PlanningError(f'direct method: {exc}') from None
        diag['direct_solver_status'] = motion.solver_status
        return motion

    # ------------------------------------------------------------ feasibility
    @staticmethod
    def _where(path, s, kept):
        k = path.segment_of(s)
        return f's = {s:.4g} (between waypoints {kept[k]} and {kept[k + 1]})'

    def _check_feasible(self, model, path, pd, kept):
        for i, name in enumerate(model.joint_names):
            q = pd.q[:, i]
            bad = (q < model.position_lower[i]) | (q > model.position_upper[i])
            if bad.any():
                k = int(np.argmax(bad))
                raise PlanningError(
                    f'the curve through the waypoints leaves the limits of joint {name!r} at '
                    f'{self._where(path, pd.s[k], kept)}: q = {_fmt(q[k])} outside '
                    f'[{_fmt(model.position_lower[i])}, {_fmt(model.position_upper[i])}]')
            g = pd.g[:, i]
            over = (g > pd.tau_hi[i]) | (g < pd.tau_lo[i])
            if over.any():
                k = int(np.argmax(over))
                raise PlanningError(
                    f'gravity alone needs {_fmt(g[k])} N m at joint {name!r} at '
                    f'{self._where(path, pd.s[k], kept)}, beyond its torque limit '
                    f'{_fmt(pd.tau_hi[i])} N m: the arm cannot even hold still there')
