"""
The strategy ladder: the shooting strategies tried in turn on one problem.

Every rung has the same interface, ``rung(problem) -> PmpSolution``, raising PmpFailure
with its reason; an answer counts only if it passes the shared check (velocity limits
kept at every node, and a finite result). :func:`solve` walks :data:`RUNGS` in order,
skipping the rungs that do not apply, and keeps the reasons of those that failed for
the message.
"""

import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..path import turning_length_of
from . import multiple, phases, pieces, single
from .common import PmpFailure, free_time_guess, seed_arcs, velocity_excess

SEED_INTERVALS = 150   # intervals of the coarse direct solution that seeds multiple shooting
FINE_SEED_INTERVALS = 400   # the same for a second attempt, where the first fails
SEED_TURN_SPAN = 1.0   # turning lengths a SEED_INTERVALS seed interval spans at most
SEGMENTS = 64          # segments of multiple shooting, at equal fractions of the seed's time
# e-folds of costate growth (multiple.growth) along the TOPP-RA motion beyond which one shot
# over the whole path cannot be steered: -ln of float64's epsilon, where the last bit of
# lam1(0) moves the end by more than the end's whole scale
ALONE_GROWTH = float(-np.log(np.finfo(float).eps))


@dataclass
class Problem:
    """
    One time-energy problem for the shooting strategies.

    pd: PathDynamics; eps2: eps^2 > 0; t_ref [s]: a duration scale (the TOPP-RA time);
    velocity_limited: whether the time-optimal motion reaches a velocity limit (then the
    optimum may ride one, which single shooting cannot); n_steps: RK4 steps over the
    motion (shorter where the error control asks); deadline: time.monotonic() value
    after which PlanningTimeout is raised; tol: accepted relative residual; warm: a
    solution of the same path at a nearby eps, to start from (single shooting from its
    lam1, multiple shooting from its state before a seed).
    """

    pd: object
    eps2: float
    t_ref: float
    velocity_limited: bool = False
    n_steps: int = 2000
    deadline: float = None
    tol: float = 1e-6
    seed_time: float = 0.0      # [s] spent on the seed
    warm: object = None         # a PmpSolution of the same path at a nearby eps, or None
    profile: object = None      # the TOPP-RA GridMotion of pd, or None
    restarted: bool = False     # whether warm's restart has been tried (_restarted)
    _seed: dict = field(default_factory=dict)

    def seed(self, intervals=SEED_INTERVALS):
        """A coarse direct solution (about that many intervals of pd's grid, any number of
        waypoints; None: on the whole grid, with the limits at its points) and its velocity
        arcs; computed once (or given by use_seed)."""
        if intervals not in self._seed:
            from ..direct import DirectFailure
            from ..grid_ipm import solve_on_nodes
            start = time.perf_counter()
            try:
                guess = solve_on_nodes(self.pd, self.eps2 ** 0.5, self.deadline,
                                       nodes=None if intervals is None else
                                       seed_nodes(self.pd, intervals))
            except DirectFailure as exc:
                raise PmpFailure(f'the seed: {exc}') from None
            finally:
                self.seed_time += time.perf_counter() - start
            self.use_seed(guess, intervals)
        return self._seed[intervals]

    def use_seed(self, guess, intervals=SEED_INTERVALS):
        """Take guess, a direct solution at this eps on seed_nodes(pd, intervals) (or any
        grid of pd's, under another key), as that seed."""
        self._seed[intervals] = guess, seed_arcs(self.pd, guess)

    @cached_property
    def growth(self):
        """The costate growth along the TOPP-RA motion (multiple.growth), in e-folds; 0
        without it. A random walk's sharp turns make it large (the built-in arm's
        5-waypoint walk of 0.3 rad steps: 42 e-folds; its 200-waypoint walk: 2,700), a
        smooth path does not (the built-in arm's s-curve: 4-5)."""
        if self.profile is None:
            return 0.0
        return float(multiple.growth(self.pd, self.profile)[1][-1])

    @property
    def steerable_alone(self):
        """Whether one shot over the whole path (single shooting) can be steered: the
        costate growth is at most ALONE_GROWTH e-folds."""
        return self.growth <= ALONE_GROWTH

    @property
    def long(self):
        """Whether the path is long enough to be solved in pieces (pieces.PIECE_GROWTH)."""
        return self.growth > pieces.PIECE_GROWTH

    @property
    def t_guess(self):
        return max(self.t_ref, free_time_guess(self.pd, self.eps2))


def seed_nodes(pd, n):
    """
    About n grid intervals of pd, spaced like JointPath.grid (clustered at the ends), and
    more where the path turns sharply: a seed interval spans at most SEED_TURN_SPAN
    turning lengths |q'| / |q''| (the least at pd's grid points in it) on the
    SEED_INTERVALS seed, proportionally fewer on a finer one, down to pd's own grid
    points. On a smooth path that adds nothing; at a random walk's sharp turns the seed
    resolves the rise and fall of sd that the optimum has there.
    """
    xi = np.linspace(0.0, 1.0, n + 1)
    want = 0.5 * pd.length * (1.0 - np.cos(np.pi * xi))
    nodes = np.unique(np.clip(np.searchsorted(pd.s, want), 0, len(pd.s) - 1))
    if len(nodes) < 2:
        return nodes
    rho = turning_length_of(pd.dq, pd.ddq)
    a, b = nodes[:-1], nodes[1:]
    least = np.minimum(np.minimum.reduceat(rho, a), rho[b])
    span = pd.s[b] - pd.s[a]
    with np.errstate(divide='ignore', invalid='ignore'):
        parts = np.ceil(span * n / (SEED_INTERVALS * SEED_TURN_SPAN) / least)
    parts = np.nan_to_num(parts, nan=1.0, posinf=np.inf)
    # an interval split into as many parts as pd has in it takes all of pd's points (pd's
    # own grid is finer at the turn: equal parts would leave some of its intervals
    # merged); any other into equal parts, each ending on pd's first point past it
    full = parts >= b - a
    parts = np.where(full, b - a, np.maximum(parts, 1.0)).astype(int)
    if not np.any(parts > 1):
        return nodes
    k = np.repeat(np.arange(len(a)), parts - 1)
    j = np.arange(len(k)) - np.repeat(np.cumsum(parts - 1) - (parts - 1), parts - 1) + 1
    extra = np.where(full[k], a[k] + j,
                     np.searchsorted(pd.s, pd.s[a[k]] + span[k] * j / parts[k]))
    return np.unique(np.concatenate([nodes, extra]))


def _single(p):
    w = p.warm
    if w is not None and w.method == 'single shooting':
        # lam1 scales roughly like eps^(1/2) for a free motion (single.continuation)
        return single.shoot(p.pd, p.eps2, w.duration, p.n_steps, p.deadline, p.tol,
                            w.lam1 * (p.eps2 / w.motion.eps2) ** 0.25)
    return single.shoot(p.pd, p.eps2, p.t_guess, p.n_steps, p.deadline, p.tol)


def _restarted(p):
    """The solution from the warm start's multiple-shooting solution, whole
    (multiple.resolve) or in pieces (pieces.resolve), or None where there is none or it
    fails; tried once per problem (the rungs in pieces and multiple shooting both start
    with it)."""
    if p.warm is None or p.warm.restart is None or p.restarted:
        return None
    p.restarted = True
    restart = p.warm.restart
    resolve = pieces.resolve if isinstance(restart, pieces.Restart) else multiple.resolve
    try:
        sol = resolve(p.pd, p.eps2, restart, p.n_steps, p.deadline, p.tol)
        if velocity_excess(p.pd, sol.motion, p.tol) is None:
            return sol
    except PmpFailure:
        pass
    return None


def _multiple(p):
    # from the seed where the warm start fails, as without one
    return _restarted(p) or _from_seed(p, *p.seed())


def _finer(p):
    return _from_seed(p, *p.seed(FINE_SEED_INTERVALS))


def _in_pieces(p):
    # from the direct solution on the whole grid (Problem.seed(None); 0.3 s for the
    # 999-waypoint walk's 10,251 intervals): from the coarse seeds, pieces at sharp turns
    # failed that converge from it (the built-in arm's 200-waypoint walk of seed 3 at
    # eps = 0.1, its 999-waypoint walk)
    sol = _restarted(p)     # a warm start's solution first, as in _multiple
    if sol is not None:
        return sol
    guess, arcs = p.seed(None)
    return pieces.solve(p.pd, p.eps2, guess, arcs, SEGMENTS, p.n_steps, p.deadline, p.tol,
                        singular=multiple.singular_points(p.pd, guess))


def from_direct(problem, motion):
    """
    Multiple shooting from ``motion``, a direct solution on the whole grid of problem.pd
    (where every rung failed; the planner's has the limits at the grid points only), with
    the shared check; where that fails, once more with the fixed junctions inside its
    torque-limit arcs forced onto them (multiple.solve, torque); PmpFailure if both fail.
    (On a long path the ladder has solved it in pieces from the same solution.)
    """
    problem.use_seed(motion, 'direct')
    return solve(problem, (Rung('multiple shooting from the direct solution',
                                lambda p: _from_seed(p, *p.seed('direct')),
                                lambda p: True),
                           Rung('the same with its torque-limit arcs forced',
                                lambda p: _from_seed(p, *p.seed('direct'), torque=True),
                                lambda p: True)))


def _from_seed(p, guess, arcs, torque=False):
    """Multiple shooting from a seed, cut at the singular points it passes through (torque:
    multiple.solve's); where that fails, once more cut at the touch points of the maximum
    velocity curve it comes near too (multiple.touch_points)."""
    singular = multiple.singular_points(p.pd, guess)
    try:
        return multiple.solve(p.pd, p.eps2, guess, arcs, SEGMENTS, p.n_steps, p.deadline,
                              p.tol, singular=singular, torque=torque)
    except PmpFailure as exc:
        h = float(np.max(np.diff(guess.s)))
        near = getattr(exc, 'above', None)
        if not near:
            raise
        cut = multiple.with_touch_points(p.pd, singular, multiple.touch_points(p.pd, near, h),
                                         h)
        if len(cut) == len(singular):
            raise
        try:
            return multiple.solve(p.pd, p.eps2, guess, arcs, SEGMENTS, p.n_steps, p.deadline,
                                  p.tol, singular=cut, torque=torque)
        except PmpFailure as again:
            raise PmpFailure(f'{exc}; cut at {len(cut) - len(singular)} touch points of the '
                             f'maximum velocity curve too: {again}') from None


def _phases(p):
    return phases.solve(p.pd, p.eps2, p.t_guess, p.n_steps, p.deadline, p.tol)


def _continuation(p):
    return single.continuation(p.pd, p.eps2, p.t_ref, p.n_steps, p.deadline, p.tol)


@dataclass(frozen=True)
class Rung:
    name: str
    solve: object          # Problem -> PmpSolution
    applies: object        # Problem -> bool
    alone: bool = False    # single shooting: one shot over the whole path


# the ladder, in order: single shooting (fast, when no velocity limit can bind); on a long
# path, multiple shooting in pieces whose ends' speeds Newton finds (pieces), from the
# direct solution on the whole grid (before the whole-path rungs: where those fail on a
# long path they fail slowly, the built-in arm's 999-waypoint walk 35 s for the two;
# where they converge, pieces converged too, to the same cost within 2e-9, on the 45
# built-in walks and 252 unseen-arm requests measured, sometimes slower: docs/method.md);
# multiple shooting from a coarse direct seed, with the seed's velocity arcs and cut at
# the singular points it passes; the same from a finer seed; velocity arcs phase by
# phase; the paper's continuation in eps. (Where all fail, the planner shoots once more
# from its direct answer: from_direct.)
RUNGS = (
    Rung('single shooting', _single, lambda p: not p.velocity_limited, alone=True),
    Rung('multiple shooting in pieces', _in_pieces, lambda p: p.long),
    Rung('multiple shooting', _multiple, lambda p: True),
    Rung('multiple shooting on a finer seed', _finer, lambda p: True),
    Rung('velocity arcs phase by phase', _phases, lambda p: p.velocity_limited),
    Rung('continuation', _continuation, lambda p: not p.velocity_limited, alone=True),
)


def solve(problem, rungs=RUNGS):
    """
    The first rung's answer that passes the check; raises PmpFailure naming every rung's
    reason if none does. PlanningTimeout passes through. Where one shot over the whole
    path cannot be steered (Problem.steerable_alone), the single-shooting rungs are tried
    last (in their order).
    """
    reasons = []
    if any(r.alone and r.applies(problem) for r in rungs) and not problem.steerable_alone:
        rungs = [r for r in rungs if not r.alone] + [r for r in rungs if r.alone]
    for rung in rungs:
        if not rung.applies(problem):
            continue
        try:
            sol = rung.solve(problem)
            over = velocity_excess(problem.pd, sol.motion, problem.tol)
            if over is not None:
                raise PmpFailure(f'its motion breaks a velocity limit at s = {over[0]:.4g}')
            if not np.isfinite(sol.duration + sol.energy):
                raise PmpFailure('its motion is not finite')
        except PmpFailure as exc:
            reasons.append(f'{rung.name}: {exc}')
            continue
        sol.failed = reasons
        return sol
    raise PmpFailure('; '.join(reasons))
