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
from functools import cached_property

import numpy as np
from scipy.optimize import brentq

from .baseline import solve_time_optimal
from .direct import DirectFailure, solve_direct
from .grid_ipm import solve_on_nodes, solve_within_limits
from .model import ModelError
from .path import JointPath, JointPaths, reversals
from .path_dynamics import compute_path_dynamics
from . import pmp
from .sampling import (LIMIT_TOLERANCE, JoinedMotion, check_samples, rounding_slack,
                       sample_trajectory)

METHODS = ('pmp', 'direct', 'toppra')
MAX_EPSILON = 100.0
# what a PlannerSettings field may be (the node's parameters of these names have the same
# ranges; its max_trajectory_points is max_points): check_settings
SETTING_RANGES = {
    'epsilon': (0.0, MAX_EPSILON),
    'grid_points': (20, 20000),
    'pmp_steps': (100, 200000),
    'sample_period': (1e-4, 1.0),
    'planning_timeout': (0.0, 3600.0),
    'max_waypoints': (2, 100000),
    'max_points': (2, 10000000),
    'time_factor': (0.0, 1000.0),
    'tolerance': (1e-12, 1e-2),
}
# a zero energy weight is taken as this fraction of the largest (the weighted problem is
# solved in torques scaled by sqrt(w), which a zero would take the torque limit from)
WEIGHT_FLOOR = 1e-12
# a time_factor plan: its motion time within this fraction of factor x the time-optimal
# time, found within this many plans
TIME_FACTOR_TOLERANCE = 5e-4
TIME_FACTOR_COARSE = 1e-2      # the search on coarse direct solutions stops this close,
TIME_FACTOR_GRID = 30          # on this many grid intervals,
TIME_FACTOR_SEED_GRID = 5e-4   # and then this close on the seed grid of multiple shooting
TIME_FACTOR_FINE = 2e-4        # and this close on the whole grid (limits at its points)
TIME_FACTOR_ITERATIONS = 12
SPAN = 4.0          # the longest step of the search in log eps^2
# the shortest step between consecutive waypoints (joint-space distance [rad or m]): a
# waypoint closer than this to the one before it is dropped; and the largest position
# (|q| [rad or m]: a million radians is 160,000 turns of a continuous joint), so that the
# path's length keeps steps of MIN_STEP apart in double precision
MIN_STEP = 1e-6
MAX_POSITION = 1e6
# a sampled motion beyond a limit by more than this fraction is reported in the message
GRID_LIMIT_SLACK = 1e-3
# where the cost of the path-dynamics splines (the reported one) and that of the inverse
# dynamics differ by more than this (relative) over the samples, the message says so
SPLINE_NOTE = 1e-5
# of a pmp plan's time budget, this many times its TOPP-RA baseline's solve time is kept
# for the direct answer where the shooting fails (but no more than DIRECT_RESERVE_SHARE of
# the budget: the shooting always has the rest): direct on the plan's grid (its limits
# held between grid points) took 10-40 times the baseline on the built-in arm, the Panda
# and the UR5 (the built-in arm's 999-waypoint walk: 4.4 s against 0.26 s on its grid of
# 10,251 intervals, refined at its turns; with half the default budget kept the request
# took 9.6 of its 10 s)
DIRECT_RESERVE = 40.0
DIRECT_RESERVE_SHARE = 0.7
# the direct answer's check rounds (direct.solve_direct, exact_limits) end this share of
# planning_timeout before the deadline, which leaves that for the sampling: on 7 arms of
# example-robot-data the rounds took direct (and its sampling) up to 77x its TOPP-RA
# baseline (61-77x on the Baxter's and TIAGo's 40-waypoint walks at eps^2 = 1e-5;
# median 33x over 48 plans), past the reserve above, and two Baxter requests ran out of
# time after sampling (10.06 s of 10) where direct alone answers in 3.8 s; the sampling
# took up to 0.75 s
SAMPLING_RESERVE_SHARE = 0.1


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
    answer may hold (checked before sampling); energy_weights: w_i >= 0 per joint of the
    planner's model (None: all 1), the cost being t_f + eps^2 * integral(tau^T diag(w)
    tau) dt (a weight of 0 counts as WEIGHT_FLOOR times the largest: that joint's energy
    does not count, its torque limit still holds); time_factor: default of plan()'s
    (0: not used);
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
    energy_weights: tuple = None
    time_factor: float = 0.0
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


class Deadline:
    """
    The time.monotonic() value a plan must end by, compared and subtracted like that float
    wherever the stages take a deadline; once the cancel event is set (the node is
    stopping) it has passed.
    """

    def __init__(self, at, cancel=None):
        self.at, self.cancel = at, cancel

    @property
    def cancelled(self):
        return self.cancel is not None and self.cancel.is_set()

    def _value(self):
        return -math.inf if self.cancelled else self.at

    def __lt__(self, now):
        return self._value() < now

    def __le__(self, now):
        return self._value() <= now

    def __gt__(self, now):
        return self._value() > now

    def __ge__(self, now):
        return self._value() >= now

    def __sub__(self, now):
        return self._value() - now


def _direct_diagnostics(diag, motion, notes):
    """What a direct answer reports: its solver status and how it kept its limits (in the
    message too where the solver's inaccurate answer passes one at its grid points, or
    its last check round left one passed inside an interval, by more than
    LIMIT_TOLERANCE)."""
    diag.update(direct_solver=motion.solver, direct_solver_status=motion.solver_status,
                direct_check_rounds=motion.check_rounds,
                direct_limit_excess=motion.limit_excess, direct_slowed=motion.slowed)
    left = _limits_left(motion)
    if 'passes a limit' in motion.solver_status:
        notes.append(f'conic solver status {motion.solver_status}')
    elif left:
        notes.append('limits kept inside the grid intervals' + left)
    notes.extend(_slowed_note(motion))


def _slowed_note(motion):
    """[what the uniform slowing of a direct or TOPP-RA answer cost] where it was slowed
    to keep its limits inside the grid intervals, else []."""
    if motion.slowed >= 1.0:
        return []
    n, percent = motion.check_rounds, 100 * (1 / motion.slowed ** 0.5 - 1)
    return [f'slowed by {percent:.2g} % to keep its limits inside the grid intervals after '
            f'{n} check round{"" if n == 1 else "s"} (raise grid_points for less)']


def _limits_left(motion):
    """', to within ...' where a motion whose limits were checked inside its grid
    intervals still passes one by more than LIMIT_TOLERANCE there, else ''."""
    if motion.limit_excess <= LIMIT_TOLERANCE:
        return ''
    return (f', to within {motion.limit_excess:.2g} (relative) after its last check round '
            '(raise grid_points for less)')


def _out_of_time(deadline, settings, what):
    """The message of a plan stopped by its deadline (or by its cancellation)."""
    if isinstance(deadline, Deadline) and deadline.cancelled:
        return f'the plan was cancelled {what}: the node is stopping'
    return f'planning_timeout ({settings.planning_timeout} s) ran out {what}'


def _earlier(deadline, seconds):
    """A deadline seconds before deadline (None: none), cancelled with it."""
    if deadline is None:
        return None
    if isinstance(deadline, Deadline):
        return Deadline(deadline.at - seconds, deadline.cancel)
    return deadline - seconds


def _check_deadline(deadline, settings, stage):
    if deadline is not None and time.monotonic() > deadline:
        raise PlanningError(_out_of_time(deadline, settings, f'after {stage}'))


def _fmt(x):
    return f'{x:.6g}'


def check_settings(settings):
    """PlanningError naming the first field of settings (a PlannerSettings) outside
    SETTING_RANGES or not a number (the integer ones: not a whole number), or whose method
    is unknown; the energy weights are checked against the request's model."""
    for field, (lo, hi) in SETTING_RANGES.items():
        value = getattr(settings, field)
        v = _number(value, f'settings.{field}')
        whole = isinstance(lo, int)
        if not lo <= v <= hi or (whole and v != int(v)):
            kind = 'a whole number' if whole else 'a number'
            raise PlanningError(f'settings.{field} is {_shown(value)}: it must be {kind} in '
                                f'[{lo:g}, {hi:g}]')
    if settings.method not in METHODS:
        raise PlanningError(f'settings.method {settings.method!r} is unknown: use one of '
                            f'{", ".join(METHODS)}')


def check_energy_weights(weights, joint_names):
    """weights as an array, one per joint of joint_names; PlanningError naming the bad one."""
    try:
        w = np.asarray(weights, dtype=float).ravel()
    except (TypeError, ValueError, OverflowError):
        raise PlanningError(f'energy_weights is {_shown(weights)}: its values must be '
                            'numbers') from None
    if w.shape != (len(joint_names),):
        raise PlanningError(f'energy_weights has {w.size} entries; the model has '
                            f'{len(joint_names)} joints ({", ".join(joint_names)})')
    for name, v in zip(joint_names, w):
        if not (math.isfinite(v) and v >= 0):
            raise PlanningError(f'energy_weights of joint {name!r} is {v}: a weight must be '
                                'finite and >= 0')
    if not np.any(w > 0):
        raise PlanningError('energy_weights are all 0: at least one must be positive')
    return w


class _Beyond(PlanningError):
    """The time factor is beyond the slowest optimum of the path."""


class _GaveUp(Exception):
    """pmp was answered by direct in the time_factor search's pmp stage."""


class _Found(Exception):
    """The search's evaluation at x met the tolerance (raised out of brentq)."""

    def __init__(self, x, res):
        super().__init__(x)
        self.x, self.res = x, res


def _scaled_guess(bases, factor):
    """
    x = log eps^2 at which the TOPP-RA motions of the pieces (bases), slowed down uniformly
    by factor, would be optimal among their uniform slow-downs: eps^2 = -1 / (dE/dT) there
    (the multiplier of the least-energy problem at a given time is 1 / eps^2), E(k) = k
    integral |a/k^2 + g|^2 dt over the TOPP-RA motions' times, a = m sdd + b sd^2 their
    inertial torques. Where that E does not fall with k (gravity dominates), the free
    motion's eps: t_f = (36 eps^2 m^2 L^2)^(1/4) (one joint of constant inertia m, the
    path's mean |m|, over its length L).
    """
    T0, dE, norms, L = 0.0, 0.0, [], 0.0
    for base in bases:
        topp, pd = base.topp, base.pd_e
        t = np.linspace(0.0, topp.duration, 2001)
        s, sd, sdd = topp.state(t)
        m, b, g = pd.evaluate(s)
        a = m * sdd[:, None] + b * (sd ** 2)[:, None]
        tau = a / factor ** 2 + g
        dE += np.trapezoid(np.sum(tau * tau - 4.0 * tau * a / factor ** 2, axis=1), t)
        T0 += topp.duration
        norms.append(np.linalg.norm(pd.m, axis=1))
        L += pd.length
    if dE < 0:
        return math.log(-T0 / dE)
    mbar = float(np.mean(np.concatenate(norms)))
    return math.log((factor * T0) ** 4 / (36.0 * mbar ** 2 * L ** 2))


def _search(run, x, slope, factor, t_opt, tol, bold=False):
    """
    x = log eps^2 where the motion run(eps) takes factor x t_opt (within tol), on
    y = log(t_f / t_opt - 1) - log(factor - 1), which increases with x: secant steps (at
    most SPAN in x, the first with slope) until the root is bracketed, then Brent's method
    on the bracket; bold: each secant step that follows one that did not cross the root is
    made half as long again (near the slowest optimum y(x) levels off, and plain secant
    steps creep up to the root from one side: five direct solves on the Panda's sine path
    at f = 1.05, three with it), for cheap runs.
    run returns (the motion time, a result). Returns (x, the secant slope of the two
    evaluations nearest to x, run's result there, evaluations). PlanningError where the
    factor is beyond the slowest optimum or not found.
    """
    goal = math.log(factor - 1.0)
    pts = []

    def y_of(x):
        for p in pts:              # brentq starts by evaluating the bracket's ends again
            if p[0] == x:
                return p[1]
        if len(pts) >= TIME_FACTOR_ITERATIONS:
            raise PlanningError(f'time_factor {factor:g}: no eps found within '
                                f'{TIME_FACTOR_ITERATIONS} plans (the last took '
                                f'{pts[-1][2] / t_opt:.5g} x time-optimal)')
        t_f, res = run(math.exp(0.5 * x))
        y = math.log(max(t_f / t_opt - 1.0, 1e-12)) - goal
        pts.append((x, y, t_f))
        if abs(t_f / (factor * t_opt) - 1) <= tol:
            raise _Found(x, res)
        return y

    try:
        y = y_of(x)
        while True:
            lo = [p for p in pts if p[1] < 0]
            hi = [p for p in pts if p[1] > 0]
            if lo and hi:
                a = max(lo, key=lambda p: p[0])
                b = min(hi, key=lambda p: p[0])
                brentq(y_of, a[0], b[0], xtol=1e-12, maxiter=TIME_FACTOR_ITERATIONS)
                raise PlanningError(f'time_factor {factor:g}: the search stalled at eps = '
                                    f'{math.exp(0.25 * (a[0] + b[0])):.6g}')
            if len(pts) >= 2:
                (x0, y0, _), (x1, y1, _) = pts[-2:]
                slope = (y1 - y0) / (x1 - x0)
            if y < 0 and len(pts) >= 3 and slope < 0.01:
                raise _Beyond(
                    f'time_factor {factor:g} is beyond the slowest optimum of this path: '
                    f'with gravity, holding the arm costs energy too, and at eps = '
                    f'{math.exp(0.5 * x):.3g} the motion takes {pts[-1][2] / t_opt:.4g} x '
                    'time-optimal, barely more than at smaller eps (ask for a smaller '
                    'time_factor)')
            step = y / max(slope, 0.1)
            if bold and len(pts) >= 2 and pts[-2][1] * y > 0:
                step *= 1.5
            x = x - float(np.clip(step, -SPAN, SPAN))
            y = y_of(x)
    except _Found as found:
        near = sorted(pts, key=lambda p: abs(p[0] - found.x))[:2]
        if len(near) == 2 and near[0][0] != near[1][0]:
            slope = (near[0][1] - near[1][1]) / (near[0][0] - near[1][0])
        return found.x, slope, found.res, len(pts)


@dataclass
class _Base:
    """One path to plan along (the request's, or a piece between reversals): the path, its
    dynamics (pd_e: with the energy weights) and its TOPP-RA motion."""

    path: object
    pd: object
    pd_e: object
    topp: object
    topp_seconds: float = 0.0      # the time the TOPP-RA baseline took to solve

    @cached_property
    def velocity_limited(self):
        """Whether the TOPP-RA motion reaches a velocity limit. It is pointwise the fastest
        feasible one, so where it stays below every limit, so does the optimum."""
        return pmp.reaches_velocity_limit(self.pd_e, self.topp)


@dataclass
class _Piece:
    """The motion along a _Base, the method that answered, diagnostics and notes for the
    message."""

    base: _Base
    motion: object
    used: str
    diag: dict
    notes: list


def _joined(pieces, ends, model):
    """
    The pieces of a path split at its reversals as one _Piece (ends: the request's
    waypoint index at each piece's start and at the last one's end): the paths and
    motions end to end; the method is pmp or toppra where every piece's is, else direct
    (the method of each piece is in the notes); the diagnostics of each piece under
    'pieces'.
    """
    path = JointPaths([p.base.path for p in pieces])
    motion = JoinedMotion([p.motion for p in pieces], path.offsets,
                          [p.base.pd_e for p in pieces])
    topp = JoinedMotion([p.base.topp for p in pieces], path.offsets, [p.base.pd for p in pieces])
    used = {p.used for p in pieces}
    used = used.pop() if len(used) == 1 else 'direct'
    notes = []
    for k, p in enumerate(pieces):
        what = '; '.join([p.used] + _shooting_summary(p.diag, model) + p.notes)
        notes.append(f'waypoints {ends[k]} to {ends[k + 1]}: {what}')
    diag = {'pieces': [p.diag for p in pieces],
            'grid_intervals': sum(p.diag['grid_intervals'] for p in pieces)}
    return _Piece(_Base(path, None, None, topp), motion, used, diag, notes)


def _shooting_summary(diag, model):
    """The message's lines on a pmp answer: its strategy, residual and arcs (none for
    other methods)."""
    if 'shooting_residual' not in diag:
        return []
    return [f'{diag["shooting"]}: residual {diag["shooting_residual"]:.1e}, '
            f'max|H| {diag["max_abs_H"]:.1e}, {diag["shots"]} shots',
            'arcs ' + ', '.join(
                f'{a}{f" ({model.joint_names[j]})" if j >= 0 else ""} [{s0:.3f}, {s1:.3f}]'
                for a, s0, s1, j in diag['arcs'])]


class _Stages:
    """Wall time [s] of the stages of one plan, for the diagnostics."""

    def __init__(self):
        self.times = {}
        self._last = time.perf_counter()

    def mark(self, stage):
        now = time.perf_counter()
        self.times[stage] = self.times.get(stage, 0.0) + now - self._last
        self._last = now


def _number(value, field):
    """float(value); PlanningError naming the field where value is not a number (a caller
    of plan() in Python may pass anything)."""
    try:
        return float(value)
    except OverflowError:
        raise PlanningError(f'{field} is {_shown(value)}: beyond the largest double') from None
    except (TypeError, ValueError):
        raise PlanningError(f'{field} is {_shown(value)}: it must be a number') from None


def _shown(value, most=60):
    """repr(value), cut to its first `most` characters."""
    text = repr(value)
    return text if len(text) <= most else text[:most] + '...'


def _time_factor(value, settings, method):
    """The time factor of a request (0: none); PlanningError naming the field if bad."""
    f = _number(value, 'time_factor')
    if f < 0 and not math.isnan(f):
        f = float(settings.time_factor)
    if f == 0:
        return 0.0
    if not (math.isfinite(f) and f >= 1.0):
        raise PlanningError(f'time_factor is {f}: it must be finite and >= 1 (1: time-optimal; '
                            '0: not used, epsilon decides)')
    if method == 'toppra':
        raise PlanningError(f'time_factor {f:g} with method toppra: the time-optimal plan has '
                            'no eps to choose (use method pmp or direct)')
    return f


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
             settings=PlannerSettings(), time_factor=-1.0, cancel=None):
        """
        Plan one request.

        joint_names: names of the joints the waypoints list, in any order;
        waypoints: (K, len(joint_names)) positions; epsilon < 0 or method '' take the
        settings' defaults; time_factor f >= 1: the time-energy optimum whose motion time
        is f times the time-optimal time (its eps is found, and reported); 0: not used;
        negative: the settings' default; cancel: a threading.Event that stops the plan at its
        next check of the time budget (between stages and shots) when it is set.
        """
        start = time.monotonic()
        try:
            result = self._plan(joint_names, waypoints, epsilon, method, settings, start,
                                time_factor, cancel)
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
        eps = _number(epsilon, 'epsilon')
        if math.isnan(eps) or math.isinf(eps) or eps > MAX_EPSILON:
            raise PlanningError(f'epsilon is {eps}: it must be finite and at most {MAX_EPSILON} '
                                f'(negative: use the node default {settings.epsilon})')
        if eps < 0:
            eps = settings.epsilon
        method = method or settings.method
        if method not in METHODS:
            raise PlanningError(f'method {method!r} is unknown: use one of {", ".join(METHODS)} '
                                '(or empty for the node default)')
        if isinstance(joint_names, str) or not hasattr(joint_names, '__iter__'):
            raise PlanningError(f'path.joint_names is {_shown(joint_names)}: it must be a list of '
                                'joint names')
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
        if not hasattr(waypoints, '__len__'):
            raise PlanningError(f'path.points is {_shown(waypoints)}: it must be a list of '
                                'waypoints (each a list of positions)')
        if len(waypoints) < 2:
            raise PlanningError(f'path.points has {len(waypoints)} point(s): a path needs at '
                                'least 2 waypoints')
        if len(waypoints) > settings.max_waypoints:
            raise PlanningError(f'path.points has {len(waypoints)} points: at most '
                                f'{settings.max_waypoints} are accepted (max_waypoints)')
        rows = []
        for k, w in enumerate(waypoints):
            try:
                w = np.asarray(w, dtype=float).ravel()
            except (TypeError, ValueError, OverflowError):
                raise PlanningError(f'path.points[{k}].positions is {_shown(w)}: its values '
                                    'must be numbers') from None
            if w.shape != (len(names),):
                raise PlanningError(f'path.points[{k}].positions has {w.size} values for '
                                    f'{len(names)} joint_names')
            for i, v in enumerate(w):
                if not math.isfinite(v):
                    raise PlanningError(f'path.points[{k}].positions[{i}] (joint {names[i]!r}) '
                                        f'is {v}: positions must be finite')
                if abs(v) > MAX_POSITION:
                    raise PlanningError(f'path.points[{k}].positions[{i}] (joint {names[i]!r}) '
                                        f'is {_fmt(v)}: positions must be within '
                                        f'+-{MAX_POSITION:g} (rad or m)')
            rows.append(w)
        model = self._model_for(names)
        weights = self._weights(settings, model)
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
            elif k == len(W) - 1 and len(keep) > 1:
                keep[-1] = k            # the path ends on the last waypoint, as asked
        if len(keep) < 2:
            if np.all(W == W[0]):
                raise PlanningError('all waypoints in path.points are equal: there is no '
                                    'motion to plan')
            far = int(np.argmax(np.linalg.norm(W - W[0], axis=1)))
            raise PlanningError(
                f'the path is too short to plan: every waypoint of path.points is within '
                f'{_fmt(np.linalg.norm(W[far] - W[0]))} of waypoint 0 (the farthest: waypoint '
                f'{far}), below the shortest step {MIN_STEP:g} (joint-space distance, rad or m)')
        return (model, W[keep], eps, method, len(W) - len(keep), [int(k) for k in keep],
                weights)

    def _weights(self, settings, model):
        """The energy weights of the request's joints (None: all 1); PlanningError if bad."""
        w = settings.energy_weights
        if w is None:
            return None
        w = check_energy_weights(w, self.model.joint_names)
        names = self.model.joint_names
        sub = w[[names.index(n) for n in model.joint_names]]
        if not np.any(sub > 0):
            raise PlanningError('energy_weights are 0 for every joint of this request')
        if np.all(sub == 1.0):
            return None
        return np.maximum(sub, WEIGHT_FLOOR * np.max(sub))

    def _plan(self, joint_names, waypoints, epsilon, method, settings, start, time_factor,
              cancel):
        check_settings(settings)
        model, W, eps, method, dropped, kept, weights = self._validate(
            joint_names, waypoints, epsilon, method, settings)
        factor = _time_factor(time_factor, settings, method)
        if cancel is not None and not callable(getattr(cancel, 'is_set', None)):
            raise PlanningError(f'cancel is {_shown(cancel)}: it must be a threading.Event or '
                                'None')
        deadline = Deadline(start + settings.planning_timeout if settings.planning_timeout > 0
                            else math.inf, cancel)
        clock = _Stages()
        notes = []
        if dropped:
            notes.append(f'dropped {dropped} repeated waypoint(s) (each within {MIN_STEP:g} '
                         'of the waypoint before it)')
        cuts = reversals(W)
        ends = [0] + cuts + [len(W) - 1]
        spans = list(zip(ends[:-1], ends[1:]))
        at = ', '.join(str(kept[c]) for c in cuts)      # the reversals, as in the request

        def in_piece(k, exc):
            """exc, naming the piece it happened in where the path is split."""
            if not cuts:
                return exc
            a, b = spans[k]
            return PlanningError(f'waypoints {kept[a]} to {kept[b]} (the path turns back at '
                                 f'waypoint(s) {at} and is planned in pieces, at rest '
                                 f'there): {exc}')
        bases = []
        for k, (a, b) in enumerate(spans):
            try:
                bases.append(self._prepare(model, W[a:b + 1], kept[a:b + 1], settings,
                                           deadline, clock, weights))
            except PlanningError as exc:
                raise in_piece(k, exc) from None
        warms = [{} for _ in bases]   # multiple shooting's last solutions (time_factor)

        def solve(e, until=deadline):
            """[(motion, method used, its diagnostics, its notes)] of each piece at eps = e
            (by until)."""
            out = []
            for k, (base, warm) in enumerate(zip(bases, warms)):
                try:
                    out.append(self._solve_at(base, e, method, settings, until, warm))
                except PlanningError as exc:
                    raise in_piece(k, exc) from None
            return out

        diag = {}
        if factor:
            eps, results = self._for_time(solve, factor, bases, notes, epsilon >= 0, diag,
                                          warms, method, deadline, settings)
        else:
            results = solve(eps)
        clock.mark(results[0][1])
        pieces = []
        for base, (motion, used, d, n) in zip(bases, results):
            if 'seed_time' in d:   # the seed of multiple shooting, part of that stage's time
                clock.times['seed'] = clock.times.get('seed', 0.0) + d['seed_time']
                clock.times[results[0][1]] -= d.pop('seed_time')
            pieces.append(_Piece(base, motion, used, {'grid_intervals': len(base.pd.s) - 1, **d},
                                 n))
        if cuts:
            p = _joined(pieces, [kept[k] for k in ends], model)
            notes.append(f'the path turns straight back at waypoint(s) {at}: the arm stops '
                         f'there (a spline through a reversal has a cusp or overshoots it), '
                         f'and the {len(pieces)} pieces between are planned each from rest '
                         'to rest')
        else:
            p = pieces[0]
        path, pd, pd_e, topp = p.base.path, p.base.pd, p.base.pd_e, p.base.topp
        motion, used = p.motion, p.used
        diag.update(p.diag)
        notes += p.notes
        diag.update(dropped_duplicate_waypoints=dropped,
                    energy_weights=None if weights is None else weights.tolist())
        energy = motion.energy(pd_e)
        eps_used = 0.0 if used == 'toppra' else eps
        points = motion.duration / settings.sample_period + 2     # at most, before sampling
        if points > settings.max_points:
            raise PlanningError(
                f'the motion takes {_fmt(motion.duration)} s: at sample_period '
                f'{_fmt(settings.sample_period)} s that is {points:.0f} trajectory points, more '
                f'than max_trajectory_points ({settings.max_points}); raise sample_period or '
                'max_trajectory_points (or lower epsilon for a faster motion)')
        traj = sample_trajectory(model, path, motion, settings.sample_period)
        joined = isinstance(motion, JoinedMotion)
        check = check_samples(path, motion, traj, eps_used ** 2, motion.duration +
                              eps_used ** 2 * energy, weights, model,
                              motion.pds if joined else [pd_e],
                              motion.offsets if joined else (0.0,))
        diag['sample_check'] = check
        if check.spline_error > SPLINE_NOTE:
            notes.append(f'the cost is that of the path-dynamics splines on '
                         f'{diag["grid_intervals"]} grid intervals; the inverse dynamics of the '
                         f'published samples give {check.cost:.9g}, {check.cost_error:.1e} from '
                         'it (raise grid_points for less)')
        if not check.ok:
            if settings.strict_checks:
                raise SampleCheckError(check.describe(model.joint_names))
            notes.append('WARNING, the published samples fail their check: '
                         + check.describe(model.joint_names))
        clock.mark('sampling and its check')
        diag['stage_times'] = clock.times
        _check_deadline(deadline, settings, 'sampling the trajectory')
        diag['max_torque_ratio'] = float(np.max(np.abs(traj.tau) / model.torque_limits))
        diag['max_velocity_ratio'] = float(np.max(np.abs(traj.qd) / model.velocity_limits))
        for kind, ratio, limits in (('torque', np.abs(traj.tau) / model.torque_limits,
                                     model.torque_limits),
                                    ('velocity', np.abs(traj.qd) / model.velocity_limits,
                                     model.velocity_limits)):
            k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            if ratio[k, j] > 1.0 + GRID_LIMIT_SLACK:
                # direct and TOPP-RA hold the limits at their grid points and, checking
                # between them a few rounds at most, inside their intervals: what is left
                why = (f'{used} checks its limits between its grid points a few rounds at '
                       'most, and this is what its last round left; raise grid_points'
                       if used in ('direct', 'toppra') else 'raise grid_points')
                if 'passes a limit' in diag.get('direct_solver_status', ''):
                    why = ("the conic solver's answer was inaccurate and passes a limit at "
                           "its grid points; method pmp may plan it")
                notes.append(f'WARNING: at t = {traj.t[k]:.4g} s joint '
                             f'{model.joint_names[j]!r} is {100 * (ratio[k, j] - 1):.2g} % beyond '
                             f'its {kind} limit {_fmt(limits[j])} ({why})')
        if used == 'toppra':
            topp = motion        # the time-optimal answer, its limits held inside intervals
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
                   f'the time-optimal baseline: TOPP-RA on {diag["grid_intervals"]} grid '
                   f'intervals, {_fmt(topp.duration)} s, errs above the time optimum by the '
                   f'{100 * -gap:.2f} % it is slower than this plan)']
        msg += _shooting_summary(diag, model)
        msg += notes
        return PlanResult(success=True, message='; '.join(msg), method=used, epsilon=eps_used,
                          motion_time=t_f, energy=energy, cost=t_f + eps_used ** 2 * energy,
                          time_optimal_time=topp.duration, joint_names=list(model.joint_names),
                          trajectory=traj, motion=motion, time_optimal_motion=topp, path=path,
                          path_dynamics=pd, diagnostics=diag)

    def _prepare(self, model, W, kept, settings, deadline, clock, weights):
        """
        The path through waypoints W (kept: their indices in the request), its dynamics,
        feasibility and the TOPP-RA baseline: a _Base.
        """
        path = JointPath(W)
        pd = compute_path_dynamics(model, path, path.grid(settings.grid_points))
        clock.mark('path dynamics')
        _check_deadline(deadline, settings, 'the path dynamics')
        self._check_feasible(model, path, pd, kept)
        start = time.perf_counter()
        topp = solve_time_optimal(path, pd)
        topp_seconds = time.perf_counter() - start
        clock.mark('toppra')
        _check_deadline(deadline, settings, 'the time-optimal baseline')
        if topp is None:
            raise PlanningError('no motion along this path respects the torque and velocity '
                                'limits (TOPP-RA: not controllable)')
        # with energy weights the time-energy problem is solved in torques scaled by sqrt(w)
        return _Base(path, pd, pd if weights is None else pd.weighted(weights), topp,
                     topp_seconds)

    def _solve_at(self, base, e, method, settings, deadline, warm):
        """(motion, method used, its diagnostics, its notes) along base at eps = e."""
        d, n = {}, []
        if e ** 2 < np.finfo(float).tiny or method == 'toppra':
            if method != 'toppra':
                n.append('eps = 0: time-optimal (TOPP-RA)' if e == 0 else
                         f'eps = {e:g} gives eps^2 = {e ** 2:g}, below the smallest normal '
                         'double: planned as the time-optimal problem (TOPP-RA)')
            # the answer keeps the limits between the grid points too (the baseline, the
            # time-optimal time of every plan, holds them at the grid points)
            motion = solve_time_optimal(base.path, base.pd, exact_limits=True,
                                        at_nodes=base.topp)
            if motion is None:
                n.append('TOPP-RA with the limits held inside its grid intervals too found '
                         'no motion: answered with them held at its grid points only')
                return base.topp, 'toppra', d, n
            d.update(toppra_check_rounds=motion.check_rounds,
                     toppra_limit_excess=motion.limit_excess, toppra_slowed=motion.slowed)
            n.append(f'limits kept inside the grid intervals too{_limits_left(motion)} '
                     f'(TOPP-RA with them at the grid points only, the time-optimal baseline '
                     f'of other plans: {_fmt(base.topp.duration)} s)')
            n.extend(_slowed_note(motion))
            return motion, 'toppra', d, n
        if method == 'pmp':
            motion, used = self._pmp(base, e, settings, deadline, d, n, warm)
            return motion, used, d, n
        motion = self._direct(base.pd_e, e, deadline, settings)
        _direct_diagnostics(d, motion, n)
        return motion, 'direct', d, n

    # ----------------------------------------------------------- time factor
    @staticmethod
    def _for_time(solve, factor, bases, notes, eps_given, diag, warms, method, deadline,
                  settings):
        """
        eps whose optimum takes factor x t_opt (within TIME_FACTOR_TOLERANCE), and its
        solve(eps): the pieces of the path (bases, one unless it is split at reversals)
        at one eps, their times summed (the least energy in a given time has one
        multiplier, 1 / eps^2, for every piece).

        t_f(eps) increases with eps. The search (_search) runs on y = log(t_f / t_opt - 1),
        the log of the excess time, against x = log eps^2, in stages, each starting where
        the one before ended: direct solutions on TIME_FACTOR_GRID intervals (their time is
        about 1 % off), from the eps at which the TOPP-RA motion slowed down uniformly by
        the factor would be optimal (_scaled_guess); for pmp, direct solutions on the seed
        grid of multiple shooting; direct solutions on the whole grid with the limits at
        its grid points (TIME_FACTOR_FINE; the banded IPM); then solve itself, each pmp
        plan warm-started from the one before. With gravity t_f(eps) is bounded (holding
        the arm costs energy too): a factor beyond the slowest optimum is refused. For pmp
        where no velocity limit binds, single shooting answers first and needs no seed, and
        a plan costs about two coarse direct solves: there the search runs on solve alone,
        from the guess; for direct, the seed grid's stage is left out.

        Where a pmp plan of the search is answered by direct (every rung failed, or ran out
        of its share of the budget), the search starts again from that eps by direct alone
        (warm 'direct_only'): each such plan ran the whole ladder again (3-6 s on the
        built-in arm's 60-waypoint walk at f = 1.5, which ran out of its 10 s), and a search
        on the times of both methods (pmp's optimum below direct's on the same grid) took
        their difference for the levelling off of the slowest optimum and refused the
        factor (that walk, with a 60 s budget). Once it has found its eps, the search goes
        on from there by pmp, stopping SAMPLING_RESERVE_SHARE of the budget early, and
        keeps the direct plan found where pmp fails again.
        """
        t_opt = sum(b.topp.duration for b in bases)
        if eps_given:
            notes.append(f'time_factor {factor:g} given: the epsilon of the request is not '
                         'used')
        if factor == 1.0:
            notes.append('time_factor 1: the time-optimal plan')
            return 0.0, solve(0.0)
        x, slope, cheap = _scaled_guess(bases, factor), 1.0, 0
        # the last stage before the plans: the whole grid with the limits at its grid
        # points (the banded IPM, 0.04-0.16 s on 1000 intervals of a 7-joint arm), within
        # 1e-3 of the plans' times where the seed grid was 2 % off (the UR3's 40-waypoint
        # walk at f = 1.02): every plan after it, a pmp or direct solve of 1-5 s there, is
        # one fewer
        stages = [(TIME_FACTOR_GRID, TIME_FACTOR_COARSE), (None, TIME_FACTOR_FINE)]
        if method == 'pmp' and any(b.velocity_limited for b in bases):
            # multiple shooting will need a seed: on its grid
            stages.insert(1, (pmp.ladder.SEED_INTERVALS, TIME_FACTOR_SEED_GRID))
        elif method == 'pmp':           # single shooting first: cheaper than coarse solves
            stages = []
        for n, tol in stages:
            nodes = [None if n is None else pmp.ladder.seed_nodes(b.pd_e, n) for b in bases]

            # (on the whole grid the banded IPM alone: the conic solver where it fails
            # took 0.2-0.5 s a solve, the Baxter's 4-waypoint walk at f = 1.02)
            def coarse(e):
                return sum(solve_on_nodes(b.pd_e, e, deadline, k, conic=n is not None,
                                          start=b.topp).duration
                           for b, k in zip(bases, nodes)), None
            # a coarse stage is a guess: where it fails, the next one starts from the guess
            # before it; only the whole grid's decides that a factor is beyond the slowest
            # optimum (the coarse grids' times are off by up to 9 %: on the TALOS arm's
            # 15-waypoint walk the 30-interval grid's took 1.086 x at every eps, and the
            # search ran out of plans there for a factor of 1.01 that the path reaches; the
            # seed grid's refused factors with its own slowest 1.035 x where the path's is
            # 1.013 x)
            try:
                x, slope, _, k = _search(coarse, x, slope, factor, t_opt, tol, bold=True)
                cheap += k
            except (DirectFailure, PlanningError) as exc:
                if isinstance(exc, _Beyond) and n is None:
                    raise

        gave_up, count = [], [0]     # the eps whose pmp plan was answered by direct; plans

        def plans(e):
            count[0] += 1
            res = solve(e)
            if method == 'pmp' and not gave_up and any(r[1] == 'direct' for r in res):
                gave_up.append(e)
                for w in warms:
                    w['direct_only'] = (f'pmp failed at eps = {e:.6g} in this time_factor '
                                        'search (its plans go on by direct)')
                raise _GaveUp(e)
            return sum(r[0].duration for r in res), res
        try:
            x, slope, res, _ = _search(plans, x, slope, factor, t_opt, TIME_FACTOR_TOLERANCE)
        except _GaveUp:
            # the search again from there by direct alone (its points of one method: pmp's
            # optimum and direct's on the same grid differ by up to 1-2 % of t_f on walks,
            # and a search on both took the levelling off for the slowest optimum), then
            # on by pmp from the eps found, in time for the sampling; the direct plan found
            # where pmp fails again
            x = 2.0 * math.log(gave_up[0])
            x, slope, res, _ = _search(plans, x, slope, factor, t_opt, TIME_FACTOR_TOLERANCE)
            for w in warms:
                w.pop('direct_only', None)
            until = _earlier(deadline, SAMPLING_RESERVE_SHARE * settings.planning_timeout)
            before = count[0]

            def by_pmp(e):
                count[0] += 1
                res = solve(e, until)
                if any(r[1] == 'direct' for r in res):
                    raise _GaveUp(f'at eps = {e:.6g}')
                return sum(r[0].duration for r in res), res
            try:
                x, _, res, _ = _search(by_pmp, x, slope, factor, t_opt, TIME_FACTOR_TOLERANCE)
                more = count[0] - before
                notes.append(f'pmp failed at eps = {gave_up[0]:.6g} in this time_factor '
                             f'search: its plans went on by direct, then by pmp from the eps '
                             f'found ({more} plan{"" if more == 1 else "s"})')
            except (_GaveUp, PlanningError) as exc:
                if isinstance(deadline, Deadline) and deadline.cancelled:
                    raise PlanningError(_out_of_time(deadline, settings, 'in the time_factor '
                                                     'search')) from None
                notes.append(f'pmp failed at eps = {gave_up[0]:.6g} in this time_factor '
                             f'search and again from the eps found ({exc}): the direct plan '
                             'found answers')
        count = count[0]
        e = math.exp(0.5 * x)
        diag['time_factor_solves'] = count
        notes.append(f'time_factor {factor:g}: eps = {e:.6g} gives t_f = '
                     f'{sum(r[0].duration for r in res) / t_opt:.5f} x time-optimal ({count} '
                     f'plan{"" if count == 1 else "s"}, after {cheap} coarse direct ones)')
        return e, res

    # ---------------------------------------------------------------- methods
    def _pmp(self, base, eps, settings, deadline, diag, notes, warm):
        """
        The PMP ladder (te_planner.pmp.ladder: single shooting, multiple shooting from a
        coarse direct seed with its velocity arcs and singular points, the same from a finer
        seed, velocity arcs phase by phase, continuation). When every rung fails, multiple
        shooting from a direct solution on the whole grid, and the direct answer if that
        fails too. warm: a dict whose 'state' is the last pmp solution on this path (kept
        there for the next call, to start from).

        Where the TOPP-RA motion reaches no velocity limit (_Base.velocity_limited), the
        rungs that cannot ride one are tried first. The shooting (the ladder and the shot
        from the direct solution) has the deadline less DIRECT_RESERVE times the baseline's
        solve time (at most DIRECT_RESERVE_SHARE of planning_timeout): where it runs out,
        direct answers in the time kept.
        """
        pd = base.pd_e
        # the shooting stops in time for the direct answer (DIRECT_RESERVE)
        reserve = min(DIRECT_RESERVE * base.topp_seconds,
                      DIRECT_RESERVE_SHARE * settings.planning_timeout)
        shooting = _earlier(deadline, reserve)
        problem = pmp.Problem(pd, eps ** 2, base.topp.duration,
                              velocity_limited=base.velocity_limited,
                              n_steps=settings.pmp_steps, deadline=shooting,
                              tol=settings.tolerance, warm=warm.get('state'),
                              profile=base.topp)

        def by_direct(why):
            diag['seed_time'] = problem.seed_time
            motion = self._direct(pd, eps, deadline, settings, banded=True, start=base.topp)
            notes.append(f'{why}; answered by direct ({motion.solver})')
            _direct_diagnostics(diag, motion, notes)
            return motion, 'direct'

        if warm.get('direct_only'):         # the time_factor search's (_for_time)
            return by_direct(warm['direct_only'])

        try:
            sol = pmp.solve(problem)
        except pmp.PlanningTimeout:
            if deadline is not None and time.monotonic() > deadline:
                raise PlanningError(_out_of_time(deadline, settings, 'before the PMP '
                                                 'shooting converged')) from None
            return by_direct(f'pmp did not converge in its share of planning_timeout '
                             f'({settings.planning_timeout:g} s, less {reserve:.2g} s kept '
                             'for the direct answer)')
        except pmp.PmpFailure as exc:
            diag['seed_time'] = problem.seed_time
            # the direct solution on the whole grid is the finest seed there is: one more
            # multiple shooting from it (with the limits held at its grid points only: the
            # direct answer's, held between them too, rides a bending velocity boundary with
            # its nodes below it, a worse seed); the direct answer if that fails too
            try:
                # (computed once: the ladder's rung in pieces starts from it too)
                seed = problem.seed(None)[0]
                sol = pmp.ladder.from_direct(problem, seed)
            except (DirectFailure, pmp.PmpFailure, pmp.PlanningTimeout) as last:
                return by_direct(f'pmp failed ({exc}; from the direct solution: {last})')
            # the ladder's reasons, then those of the shots from the direct solution before
            # the one that answered
            sol.failed = [str(exc)] + sol.failed
        if sol.failed:
            notes.append('before it: ' + '; '.join(sol.failed))
        diag['seed_time'] = problem.seed_time
        warm['state'] = sol
        diag.update(shooting=sol.method, shooting_residual=sol.residual,
                    max_abs_H=sol.max_abs_H, shots=sol.shots, arcs=sol.arcs(),
                    lam1=sol.lam1, lam2=sol.lam2, continuation=sol.continuation)
        return sol.motion, 'pmp'

    @staticmethod
    def _direct(pd, eps, deadline, settings, banded=False, start=None):
        """The direct answer (limits kept between the grid points, checked in rounds while
        SAMPLING_RESERVE_SHARE of the budget is left). banded (pmp's fallback): by the
        banded interior-point method (grid_ipm.solve_within_limits, the same problem and
        rounds, 4.5-20x faster), by the conic solver where that does not converge; else by
        the conic solver, the independent reference of method direct. start: the banded
        method's (grid_ipm.solve_x)."""
        rounds = _earlier(deadline, SAMPLING_RESERVE_SHARE * settings.planning_timeout)
        if banded:
            try:
                motion = solve_within_limits(pd, eps, deadline, check_deadline=rounds,
                                             start=start)
                motion.solver = 'banded interior-point method'
                return motion
            except DirectFailure:
                pass
        try:
            motion = solve_direct(pd, eps, deadline, exact_limits=True, check_deadline=rounds)
            motion.solver = 'conic solver'
        except DirectFailure as exc:
            if deadline is not None and time.monotonic() >= deadline:
                raise PlanningError(_out_of_time(deadline, settings,
                                                 f'in the direct method: {exc}')) from None
            raise PlanningError(f'direct method: {exc}') from None
        return motion

    # ------------------------------------------------------------ feasibility
    @staticmethod
    def _where(path, s, kept):
        k = path.segment_of(s)
        return f's = {s:.4g} (between waypoints {kept[k]} and {kept[k + 1]})'

    def _check_feasible(self, model, path, pd, kept):
        for i, name in enumerate(model.joint_names):
            q = pd.q[:, i]
            # a waypoint on a limit is allowed: the spline through it may round past it
            lo, hi = model.position_lower[i], model.position_upper[i]
            bad = (q < lo - rounding_slack(lo)) | (q > hi + rounding_slack(hi))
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
