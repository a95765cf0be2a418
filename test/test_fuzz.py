"""
Randomised fuzz test (issue #13): random requests, with a fixed seed and a bounded count.

1. Property-based (hypothesis, derandomised): ``Planner(RobotModel.builtin()).plan`` in-process
   on random joint name lists, waypoint arrays of random shapes and values (NaN, +-inf,
   +-1e308, 1e-300, values inside and outside the joint limits, repeated and near-duplicate
   waypoints, reversals), epsilons, methods and settings. Every call returns a PlanResult
   within its time budget, is never an internal error, and a success keeps the whole
   trajectory contract.
2. A bounded random sequence (seeded numpy Generator) against a running node, through the
   service ``~/plan`` and the topic ``~/waypoints``: every answer arrives within a timeout, is
   never an internal error, a success keeps the contract (as a message, ns times), a failure
   carries no trajectory, and the node still serves a valid request at the end.
"""

import math
import re
import resource
import threading
import time
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, seed, settings, strategies as st

from te_planner.client import PlanClient, path_msg
from te_planner.model import RobotModel
from te_planner.planner import METHODS, Planner, PlannerSettings, PlanResult
from te_planner.pmp import warm_up

from conftest import LIMITED_ARM_URDF
from ros_helpers import TopicProbe, node_fixture

ARM = RobotModel.builtin()                     # continuous joints: no position limits
NAMES = list(ARM.joint_names)                  # ['joint1', 'joint2']
# the same arm with position limits of +-pi, for a share of the in-process requests
LIMITED_ARM = RobotModel.from_urdf(LIMITED_ARM_URDF, gravity=False, tip_frame='tool')
ROBOTS = {'builtin': ARM, 'limited': LIMITED_ARM}
LIMIT = float(LIMITED_ARM.position_upper[0])   # 3.14159265 (both joints, symmetric)

# torques and velocities: pmp keeps the limits at every sample; TOPP-RA and direct hold them
# at their grid points, and a sample beyond a limit by more than the planner's
# GRID_LIMIT_SLACK (1e-3) is reported in the answer's message (README, Limitations)
LIMIT_TOLERANCE = {'pmp': 1e-6, 'toppra': 1e-3, 'direct': 1e-3}
VELOCITY_TOLERANCE = {'pmp': 1e-5, 'toppra': 1e-3, 'direct': 1e-3}
# the planning time may pass the budget by the work after the last check (sampling, checks)
TIME_MARGIN = 2.0
# a plan() that has not returned after its budget plus this is a hang
HANG_MARGIN = 15.0
# a request that makes the planner allocate without bound (e.g. a path of 1e8 rad: every
# sample of a 1e6 s motion) must fail as a MemoryError in the planner, not take the machine
# down: the address space of this process (while this module runs) and of the node is
# capped at its size at the start plus this
MEMORY_HEADROOM = 4 << 30
# below the time-optimal time by more than TOPP-RA's discretisation error: the message must
# say so (it reports the gap to the time-optimal time with its sign)
TIME_OPTIMAL_SLACK = 1e-3

SPECIAL_VALUES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-300, -1e-300, 5e-324, 0.0,
                  -0.0, LIMIT, -LIMIT, 3.1416, -3.1416, 3.2, -4.0, 1e6, -1e-6]
# eps a request may well plan with (the edges included)
PLAUSIBLE_EPSILONS = [-1.0, 0.0, 1e-300, 1e-8, 1e-4, 1e-3, 0.01, 0.05, 0.1, 0.3, 1.0, 10.0, 100.0]
SPECIAL_EPSILONS = [-1.0, -1e-300, -0.0, 0.0, 5e-324, 1e-300, 1e-8, 1e-4, 1e-3, 0.01, 0.05,
                    0.1, 0.2, 0.5, 1.0, 3.0, 10.0, 100.0, 100.00000001, 101.0, 1e308, math.nan,
                    math.inf, -math.inf]
METHOD_NAMES = ['', 'pmp', 'direct', 'toppra']
ODD_METHODS = ['PMP', 'Direct', ' pmp', 'pmp ', 'rrt', 'toppra\n', 'none', 'pmp,direct']
BAD_NAMES = ['joint3', 'elbow', '', 'JOINT1', 'joint1 ', ' joint2', 'tool_joint', 'base',
             'joint1\x00', 'jöint1']
NON_STR_NAMES = [None, 0, 1.5, b'joint1', ('joint1',)]

# how the motion time compares to the time-optimal one, at the start of every success's
# message: the gap, or (faster than the TOPP-RA baseline) the baseline's own error
MSG_GAP = re.compile(r'^(\w+): t_f = (\S+) s \(([+-]\d+\.\d+) % vs time-optimal (\S+) s\)')
MSG_FASTER = re.compile(r'^(\w+): t_f = (\S+) s \(at the time-optimal time to the accuracy of '
                        r'the time-optimal baseline: TOPP-RA on \d+ grid intervals, (\S+) s, '
                        r'errs above the time optimum by the (\d+\.\d+) % it is slower than '
                        r'this plan\)')


def _cap_address_space(pid=0):
    """
    Cap the address space (soft RLIMIT_AS) of process pid (0: this one) at its present size
    plus MEMORY_HEADROOM; returns the previous limits (None where /proc is missing).
    """
    try:
        with open(f'/proc/{pid or "self"}/status') as f:
            size = next(int(line.split()[1]) * 1024 for line in f if line.startswith('VmSize:'))
    except (OSError, StopIteration):
        return None
    old = resource.prlimit(pid, resource.RLIMIT_AS)
    cap = size + MEMORY_HEADROOM
    if old[1] != resource.RLIM_INFINITY:
        cap = min(cap, old[1])
    resource.prlimit(pid, resource.RLIMIT_AS, (cap, old[1]))
    return old


@pytest.fixture(scope='module', autouse=True)
def _memory_cap():
    old = _cap_address_space()
    yield
    if old is not None:
        resource.prlimit(0, resource.RLIMIT_AS, old)


# --------------------------------------------------------------------------- the contract
def _expected_model(names, arm=ARM):
    """The model a valid request plans with (the named joints, in the model's order)."""
    return arm if set(names) == set(NAMES) else arm.subset(list(names))


def _model_order(names, waypoints, model):
    order = [list(names).index(n) for n in model.joint_names]
    return np.array([np.asarray(w, dtype=float).ravel() for w in waypoints])[:, order]


def check_trajectory(t, q, qd, qdd, tau, *, model, W, period, used, motion_time, ns=False,
                     message=''):
    """
    The trajectory contract, on arrays (K,) and (K, n) of one successful answer.

    W: the request's waypoints in the model's order; used: the method that answered;
    ns: times from a message (time_from_start, nanosecond resolution).
    """
    for name, x in (('t', t), ('q', q), ('qd', qd), ('qdd', qdd), ('tau', tau)):
        assert np.all(np.isfinite(x)), f'{name} has a non-finite entry'
    n = model.n
    assert len(t) >= 2 and q.shape == qd.shape == qdd.shape == tau.shape == (len(t), n), \
        (len(t), q.shape, qd.shape, qdd.shape, tau.shape)
    # times: 0, period, 2 period, ..., exactly t_f, strictly increasing
    assert t[0] == 0.0
    dt = np.diff(t)
    assert np.all(dt > 0), f'times not strictly increasing at {np.flatnonzero(dt <= 0)[:5]}'
    atol = 2e-9 if ns else 1e-9 * period
    np.testing.assert_allclose(dt[:-1], period, rtol=0, atol=atol)
    assert dt[-1] <= period * (1 + 1e-6) + atol, (dt[-1], period)
    assert abs(t[-1] - motion_time) <= (1e-9 if ns else 1e-12 * max(1.0, motion_time)), \
        (t[-1], motion_time)
    # ends: on the first and last waypoints, at rest
    assert np.max(np.abs(q[0] - W[0])) <= 1e-12, \
        f'the first point {q[0].tolist()} is not the first waypoint {W[0].tolist()}'
    assert np.max(np.abs(q[-1] - W[-1])) <= 1e-12, \
        f'the last point {q[-1].tolist()} is not the last waypoint {W[-1].tolist()}'
    assert np.all(qd[0] == 0.0) and np.all(qd[-1] == 0.0), (qd[0], qd[-1])
    # every waypoint passed, in order: for each, a sample within one sample's travel, at or
    # after the previous waypoint's (the earliest such match: reversals A, B, A included)
    travel = float(np.max(np.linalg.norm(qd, axis=1))) * period * (1 + 1e-9) + 1e-12
    i = 0
    for k, w in enumerate(W):
        d = np.linalg.norm(q[i:] - w, axis=1)
        near = np.flatnonzero(d <= travel)
        assert near.size, (f'waypoint {k} {w.tolist()} not passed after sample {i} '
                           f'(nearest {d.min() if d.size else None}, travel {travel})')
        i += int(near[0])
    # positions within the joint limits
    assert np.all(q >= model.position_lower - 1e-9) and np.all(q <= model.position_upper + 1e-9), \
        'positions outside the joint limits'
    # efforts: inverse dynamics of the samples' own state, within the torque limits
    ref = model.rnea_many(q, qd, qdd)
    np.testing.assert_allclose(tau, ref, rtol=1e-9, atol=1e-9 * float(np.max(model.torque_limits)))
    for k in (0, len(t) // 2, len(t) - 1):    # and per sample, not batched
        np.testing.assert_allclose(tau[k], model.rnea(q[k], qd[k], qdd[k]), rtol=1e-9,
                                   atol=1e-9 * float(np.max(model.torque_limits)))
    ratio = np.max(np.abs(tau) / model.torque_limits)
    warned = used != 'pmp' and 'beyond its torque limit' in message
    assert ratio <= 1 + LIMIT_TOLERANCE[used] or warned, \
        f'torque {ratio:.9f} x its limit ({used})'
    vratio = np.max(np.abs(qd) / model.velocity_limits)
    warned = used != 'pmp' and 'beyond its velocity limit' in message
    assert vratio <= 1 + VELOCITY_TOLERANCE[used] or warned, \
        f'velocity {vratio:.9f} x its limit ({used})'


def check_answer_fields(r, eps_req, method_req, default_eps, default_method):
    """The fields of a successful answer (a PlanResult or a response/PlanResult message)."""
    eps_eff = default_eps if float(eps_req) < 0 else float(eps_req)
    method_eff = method_req or default_method
    for name in ('motion_time', 'energy', 'cost', 'time_optimal_time', 'epsilon'):
        assert math.isfinite(getattr(r, name)), (name, getattr(r, name))
    assert r.motion_time > 0 and r.time_optimal_time > 0 and r.energy >= 0
    assert r.method in METHODS, r.method
    if eps_eff ** 2 < np.finfo(float).tiny or method_eff == 'toppra':
        # eps = 0, or eps^2 below the smallest normal double: the time-optimal problem
        assert r.method == 'toppra' and r.epsilon == 0.0, (r.method, r.epsilon)
        assert r.motion_time == r.time_optimal_time
        if method_eff != 'toppra':
            assert 'eps = ' in r.message and '(TOPP-RA)' in r.message, r.message
    elif method_eff == 'direct':
        assert r.method == 'direct' and r.epsilon == eps_eff, (r.method, r.epsilon)
    else:
        assert r.epsilon == eps_eff, (r.epsilon, eps_eff)
        assert r.method == 'pmp' or (r.method == 'direct' and 'answered by direct' in r.message), \
            (r.method, r.message)
    assert r.cost == pytest.approx(r.motion_time + r.epsilon ** 2 * r.energy, rel=1e-12)
    # how the motion time compares to the time-optimal one: said in the message, and right
    gap = 100 * (r.motion_time / r.time_optimal_time - 1)
    m, fast = MSG_GAP.match(r.message), MSG_FASTER.match(r.message)
    assert m or fast, f'the message does not compare t_f to the time-optimal time: {r.message!r}'
    if m:
        said_gap, said_topp = float(m.group(3)), float(m.group(4))
    else:
        said_gap, said_topp = -float(fast.group(4)), float(fast.group(3))
    assert (m or fast).group(1) == r.method, r.message
    assert float((m or fast).group(2)) == pytest.approx(r.motion_time, rel=1e-5), r.message
    assert said_topp == pytest.approx(r.time_optimal_time, rel=1e-5), r.message
    assert said_gap == pytest.approx(gap, abs=0.006), (said_gap, gap, r.message)
    if r.motion_time < r.time_optimal_time * (1 - TIME_OPTIMAL_SLACK):
        assert fast, f'{gap:.3f} % faster than the time-optimal baseline, unexplained: ' \
            f'{r.message!r}'


def outcome(r):
    """A short label of an answer (statistics: --hypothesis-show-statistics, the node log)."""
    if r.success:
        return f'success ({r.method})'
    return 'failure: ' + re.sub(r"[-+]?\d[\w.+-]*|'[^']*'", '#', r.message)[:40]


def check_failure_message(message):
    assert isinstance(message, str) and message, 'a failure without a message'
    assert not message.startswith('internal error'), message


# --------------------------------------------------------------------- in-process strategies
@st.composite
def joint_name_lists(draw):
    mode = draw(st.integers(0, 9))
    if mode <= 5:   # valid: both joints (either order) or one
        return list(draw(st.sampled_from([NAMES, NAMES[::-1], NAMES[:1], NAMES[1:]])))
    if mode == 6:
        return draw(st.sampled_from([[], ['joint1', 'joint1'], ['joint2', 'joint1', 'joint2'],
                                     ['joint1', 'joint2', 'joint3']]))
    one = st.one_of(st.sampled_from(NAMES), st.sampled_from(BAD_NAMES),
                    st.text(max_size=8), st.sampled_from(NON_STR_NAMES))
    names = draw(st.lists(one, min_size=0, max_size=4))
    if mode == 9:
        names = tuple(names)
    return names


def _value(draw):
    mode = draw(st.integers(0, 9))
    if mode <= 5:
        return draw(st.floats(-3.0, 3.0))                      # inside the limits
    if mode <= 7:
        return draw(st.sampled_from(SPECIAL_VALUES))
    if mode == 8:
        return draw(st.floats(-3.3, 3.3))                      # around the limits
    return draw(st.floats(allow_nan=True, allow_infinity=True))


@st.composite
def waypoint_arrays(draw, width, plausible=False):
    """
    Waypoints: (K, width) mostly, with repeats, near-duplicates, reversals, odd shapes.

    plausible: a random walk of 2..30 points with repeats, near-duplicates and reversals only.
    """
    k = draw(st.integers(2 if plausible else 0, 30))
    style = 0 if plausible else draw(st.integers(0, 4))
    rows = []
    if style <= 2 and width > 0:      # a random walk inside the limits
        q = np.array([draw(st.floats(-2.5, 2.5)) for _ in range(width)])
        for _ in range(k):
            rows.append(q.tolist())
            step = np.array([draw(st.floats(-0.8, 0.8)) for _ in range(width)])
            q = np.clip(q + step, -3.0, 3.0)
    else:                             # independent values of every kind
        rows = [[_value(draw) for _ in range(width)] for _ in range(k)]
    # modifiers: special values, repeats, near-duplicates, reversals, ragged rows
    ops = draw(st.lists(st.sampled_from([1, 2, 3, 5]) if plausible else st.integers(0, 5),
                        max_size=4)) if rows else []
    for op in ops:
        j = draw(st.integers(0, len(rows) - 1))
        w = len(rows[j])                                        # (a ragged row: not width)
        if op == 0 and w > 0:
            rows[j][draw(st.integers(0, w - 1))] = draw(st.sampled_from(SPECIAL_VALUES))
        elif op == 1:
            rows.insert(j, list(rows[j]))                       # a repeated waypoint
        elif op == 2 and w > 0:                                 # a near-duplicate
            near = list(rows[j])
            c = draw(st.integers(0, w - 1))
            near[c] = near[c] + draw(st.sampled_from([1.0, -1.0])) * \
                10.0 ** draw(st.floats(-12.0, -6.0))
            rows.insert(j + 1, near)
        elif op == 3 and j > 0:                                 # a reversal A, B, A
            rows.insert(j + 1, list(rows[j - 1]))
        elif op == 4:                                           # a ragged row
            rows[j] = rows[j][:draw(st.integers(0, width + 2))] + \
                [_value(draw) for _ in range(draw(st.integers(0, 2)))]
        elif op == 5 and w > 0:                                 # a value just off another
            c = draw(st.integers(0, w - 1))
            rows[j][c] = float(np.nextafter(rows[j][c], draw(st.sampled_from([np.inf, -np.inf]))))
    container = 0 if plausible else draw(st.integers(0, 4))
    if container == 1:
        try:
            return np.array(rows, dtype=float).reshape(len(rows), -1) if rows else \
                np.zeros((0, width))
        except ValueError:    # ragged
            return rows
    if container == 2:
        return [tuple(r) for r in rows]
    if container == 3:
        return [np.array(r, dtype=float) for r in rows]
    return rows


@st.composite
def epsilons(draw):
    mode = draw(st.integers(0, 4))
    if mode <= 2:
        return draw(st.sampled_from(SPECIAL_EPSILONS))
    if mode == 3:
        return draw(st.floats(1e-3, 1.0))
    return draw(st.floats(allow_nan=True, allow_infinity=True))


@st.composite
def methods(draw):
    mode = draw(st.integers(0, 5))
    if mode <= 3:
        return draw(st.sampled_from(METHOD_NAMES))
    if mode == 4:
        return draw(st.sampled_from(ODD_METHODS))
    return draw(st.text(max_size=6))


@st.composite
def planner_settings(draw):
    return PlannerSettings(
        epsilon=draw(st.sampled_from([0.1, 0.1, 0.0, 0.5])),
        method=draw(st.sampled_from(METHODS)),
        grid_points=draw(st.sampled_from([1000, 1000, 200, 50, 2000])),
        pmp_steps=draw(st.sampled_from([2000, 2000, 500, 100])),
        sample_period=draw(st.floats(1e-3, 0.1)),
        max_waypoints=draw(st.sampled_from([1000, 1000, 10, 2])),
        max_points=draw(st.sampled_from([100000, 100000, 1000])),
        planning_timeout=draw(st.floats(0.5, 5.0)))


@st.composite
def requests(draw):
    """(joint_names, waypoints, epsilon, method): about half of them plausible (valid names,
    a random walk with repeats, near-duplicates and reversals, a usual eps and method), the
    others with every field drawn from all kinds of values."""
    if draw(st.booleans()):
        names = list(draw(st.sampled_from([NAMES, NAMES[::-1], NAMES[:1], NAMES[1:]])))
        return (names, draw(waypoint_arrays(len(names), plausible=True)),
                draw(st.one_of(st.sampled_from(PLAUSIBLE_EPSILONS), st.floats(1e-3, 1.0))),
                draw(st.sampled_from(METHOD_NAMES)))
    names = draw(joint_name_lists())
    width = len(names) if draw(st.integers(0, 9)) else draw(st.integers(0, 4))
    return names, draw(waypoint_arrays(width)), draw(epsilons()), draw(methods())


# ------------------------------------------------------------------------ in-process test
class _Planners:
    """The planners under test; one is replaced by a fresh one if a plan hangs (its data is
    busy)."""

    planners = {}

    @classmethod
    def get(cls, robot):
        if robot not in cls.planners:
            warm_up()
            cls.planners[robot] = Planner(RobotModel.builtin() if robot == 'builtin' else
                                          RobotModel.from_urdf(LIMITED_ARM_URDF, gravity=False,
                                                               tip_frame='tool'))
        return cls.planners[robot]


def _plan_guarded(robot, names, waypoints, eps, method, s):
    """plan() in a watchdog thread: (result or None, exception or None, wall time)."""
    planner = _Planners.get(robot)
    box = {}

    def run():
        try:
            box['result'] = planner.plan(names, waypoints, eps, method, s)
        except BaseException as exc:  # noqa: B036 - reported by the test
            box['exc'] = exc

    th = threading.Thread(target=run, daemon=True, name='fuzz_plan')
    start = time.monotonic()
    th.start()
    th.join(s.planning_timeout + HANG_MARGIN)
    wall = time.monotonic() - start
    if th.is_alive():
        _Planners.planners.pop(robot)     # the hung call keeps its planner; use a new one
        raise AssertionError(f'plan() did not return within {wall:.1f} s '
                             f'(planning_timeout {s.planning_timeout} s)')
    return box.get('result'), box.get('exc'), wall


def _valid_names(names):
    return (isinstance(names, (list, tuple)) and len(names) > 0
            and all(isinstance(n, str) and n in NAMES for n in names)
            and len(set(names)) == len(names))


def check_plan_result(r, names, waypoints, eps, method, s, arm=ARM):
    """Every property of one in-process answer (a request to Planner(arm).plan)."""
    assert isinstance(r, PlanResult), type(r)
    assert isinstance(r.message, str)
    assert not r.message.startswith('internal error'), r.message
    assert math.isfinite(r.planning_time) and 0 <= r.planning_time <= \
        s.planning_timeout + TIME_MARGIN, (r.planning_time, s.planning_timeout, r.message)
    if not r.success:
        check_failure_message(r.message)
        assert r.trajectory is None, 'a failure with a trajectory'
        return
    assert _valid_names(names), f'success for joint names {names!r}'
    model = _expected_model(names, arm)
    assert r.joint_names == model.joint_names, r.joint_names
    check_answer_fields(r, eps, method, s.epsilon, s.method)
    W = _model_order(names, waypoints, model)
    tr = r.trajectory
    check_trajectory(np.asarray(tr.t), np.asarray(tr.q), np.asarray(tr.qd), np.asarray(tr.qdd),
                     np.asarray(tr.tau), model=model, W=W, period=s.sample_period, used=r.method,
                     motion_time=r.motion_time, message=r.message)


FUZZ_SEED = 13          # issue #13
FUZZ_EXAMPLES = 200


@seed(FUZZ_SEED)
@settings(max_examples=FUZZ_EXAMPLES, derandomize=True, database=None,
          deadline=timedelta(seconds=5.0 + TIME_MARGIN + 5.0), print_blob=False,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(robot=st.sampled_from(['builtin', 'builtin', 'builtin', 'limited']), req=requests(),
       s=planner_settings())
def test_planner_plan_fuzz(robot, req, s):
    """
    FUZZ_EXAMPLES requests (seed FUZZ_SEED, no example database: the same ones every run) to
    Planner.plan on the built-in arm (3 in 4) or the same arm with +-pi position limits: it
    returns a PlanResult within planning_timeout + TIME_MARGIN (a watchdog thread catches a
    hang), never an internal error, and a success keeps the contract (check_plan_result).
    """
    names, waypoints, eps, method = req
    r, exc, wall = _plan_guarded(robot, names, waypoints, eps, method, s)
    assert exc is None, f'plan() raised {exc!r}'
    event(outcome(r))
    assert wall <= s.planning_timeout + TIME_MARGIN + 1.0, (wall, s.planning_timeout)
    check_plan_result(r, names, waypoints, eps, method, s, ROBOTS[robot])


# ------------------------------------------------------------------------------- node test
NODE_PERIOD = 0.005
NODE_EPSILON = 0.1
NODE_TIMEOUT = 5.0
NODE_MAX_WAYPOINTS = 25
node = node_fixture('-p', f'sample_period:={NODE_PERIOD}', '-p', f'epsilon:={NODE_EPSILON}',
                    '-p', f'planning_timeout:={NODE_TIMEOUT}',
                    '-p', f'max_waypoints:={NODE_MAX_WAYPOINTS}')
NODE_SEED = 13          # issue #13
NODE_REQUESTS = 60
ANSWER_TIMEOUT = NODE_TIMEOUT + 15.0


def _random_value(rng):
    u = rng.random()
    if u < 0.6:
        return float(rng.uniform(-3.0, 3.0))
    if u < 0.85:
        return float(SPECIAL_VALUES[rng.integers(len(SPECIAL_VALUES))])
    if u < 0.95:
        return float(rng.uniform(-3.3, 3.3))
    return float(rng.choice([-1, 1]) * 10.0 ** rng.uniform(-320, 308))


def _random_text(rng, size):
    alphabet = 'abcdejoint12 _\t\x01é∂\U0001F600'
    return ''.join(alphabet[i] for i in rng.integers(len(alphabet), size=size))


def random_node_request(rng):
    """
    (joint_names, waypoints, epsilon, method) with the same kinds of values as above: half of
    them plausible (valid names, a random walk with repeats, near-duplicates and reversals, a
    usual eps and method), the others with every field drawn from all kinds of values.
    """
    if rng.random() < 0.5:
        names = list([NAMES, NAMES[::-1], NAMES[:1], NAMES[1:]][rng.integers(4)])
        q = rng.uniform(-2.5, 2.5, len(names))
        rows = []
        for _ in range(int(rng.integers(2, NODE_MAX_WAYPOINTS - 4))):
            rows.append(q.tolist())
            q = np.clip(q + rng.uniform(-0.8, 0.8, len(names)), -3.0, 3.0)
        for _ in range(int(rng.integers(0, 4))):
            j, op = int(rng.integers(len(rows))), int(rng.integers(3))
            if op == 0:
                rows.insert(j, list(rows[j]))
            elif op == 1:
                near = list(rows[j])
                near[rng.integers(len(near))] += float(rng.choice([-1, 1]) *
                                                       10.0 ** rng.uniform(-12, -6))
                rows.insert(j + 1, near)
            elif j > 0:
                rows.insert(j + 1, list(rows[j - 1]))
        eps = float(PLAUSIBLE_EPSILONS[rng.integers(len(PLAUSIBLE_EPSILONS))]
                    if rng.random() < 0.5 else rng.uniform(1e-3, 1.0))
        return names, rows, eps, METHOD_NAMES[rng.integers(len(METHOD_NAMES))]
    u = rng.random()
    if u < 0.65:
        names = [NAMES, NAMES[::-1], NAMES[:1], NAMES[1:]][rng.integers(4)]
    elif u < 0.8:
        names = [[], ['joint1', 'joint1'], ['joint1', 'joint2', 'joint3'],
                 ['joint2', 'joint1', 'joint2']][rng.integers(4)]
    else:
        pool = NAMES + [n for n in BAD_NAMES if '\x00' not in n]
        names = [pool[i] if rng.random() < 0.8 else _random_text(rng, rng.integers(0, 6))
                 for i in rng.integers(len(pool), size=rng.integers(0, 4))]
    names = list(names)
    width = len(names) if rng.random() < 0.9 else int(rng.integers(0, 4))
    k = int(rng.integers(0, 31))
    if rng.random() < 0.6 and width:
        q = rng.uniform(-2.5, 2.5, width)
        rows = []
        for _ in range(k):
            rows.append(q.tolist())
            q = np.clip(q + rng.uniform(-0.8, 0.8, width), -3.0, 3.0)
    else:
        rows = [[_random_value(rng) for _ in range(width)] for _ in range(k)]
    for _ in range(int(rng.integers(0, 4)) if rows else 0):
        j, op = int(rng.integers(len(rows))), int(rng.integers(5))
        w = len(rows[j])
        if op == 0 and w:
            rows[j][rng.integers(w)] = float(SPECIAL_VALUES[rng.integers(len(SPECIAL_VALUES))])
        elif op == 1:
            rows.insert(j, list(rows[j]))
        elif op == 2 and w:
            near = list(rows[j])
            c = int(rng.integers(w))
            near[c] += float(rng.choice([-1, 1]) * 10.0 ** rng.uniform(-12, -6))
            rows.insert(j + 1, near)
        elif op == 3 and j > 0:
            rows.insert(j + 1, list(rows[j - 1]))
        elif op == 4:
            rows[j] = rows[j][:int(rng.integers(0, width + 3))] + \
                [_random_value(rng) for _ in range(int(rng.integers(0, 3)))]
    u = rng.random()
    if u < 0.6:
        eps = float(SPECIAL_EPSILONS[rng.integers(len(SPECIAL_EPSILONS))])
    elif u < 0.9:
        eps = float(rng.uniform(1e-3, 1.0))
    else:
        eps = float(rng.choice([-1, 1]) * 10.0 ** rng.uniform(-320, 308))
    u = rng.random()
    if u < 0.7:
        method = METHOD_NAMES[rng.integers(len(METHOD_NAMES))]
    elif u < 0.85:
        method = ODD_METHODS[rng.integers(len(ODD_METHODS))]
    else:
        method = _random_text(rng, int(rng.integers(0, 7)))
    return names, rows, eps, method


def _t(point):
    return point.time_from_start.sec + 1e-9 * point.time_from_start.nanosec


def check_message_answer(r, traj, names, rows, eps, method, *, effort=True):
    """Every property of one answer from the node (a service response or a PlanResult msg)."""
    assert not r.message.startswith('internal error'), r.message
    assert math.isfinite(r.planning_time) and r.planning_time <= NODE_TIMEOUT + TIME_MARGIN, \
        r.planning_time
    if not r.success:
        check_failure_message(r.message)
        assert traj is None or len(traj.points) == 0, 'a failure with a trajectory'
        return
    assert _valid_names(names), f'success for joint names {names!r}'
    model = _expected_model(names)
    check_answer_fields(r, eps, method, NODE_EPSILON, 'pmp')
    assert traj is not None and list(traj.joint_names) == model.joint_names
    t = np.array([_t(p) for p in traj.points])
    arr = {f: np.array([list(getattr(p, f)) for p in traj.points], dtype=float).reshape(
        len(t), -1) for f in ('positions', 'velocities', 'accelerations', 'effort')}
    if not effort:
        assert arr['effort'].size == 0
        return
    check_trajectory(t, arr['positions'], arr['velocities'], arr['accelerations'],
                     arr['effort'], model=model, W=_model_order(names, rows, model),
                     period=NODE_PERIOD, used=r.method, motion_time=r.motion_time, ns=True,
                     message=r.message)


# a Python caller of Planner.plan may pass anything: (arguments of plan, settings fields,
# what the message must name). Each was an internal error before (a TypeError, ValueError
# or ZeroDivisionError from inside the planner), or planned with a setting it ignored
BAD_ARGUMENTS = [
    (dict(epsilon=None), {}, 'epsilon is None'),
    (dict(epsilon='0.1x'), {}, "epsilon is '0.1x'"),
    (dict(epsilon=10 ** 400), {}, 'beyond the largest double'),
    (dict(time_factor=None), {}, 'time_factor is None'),
    (dict(waypoints=None), {}, 'path.points is None'),
    (dict(waypoints=[['a', 'b'], [0.0, 0.0]]), {}, "path.points[0].positions is ['a', 'b']"),
    (dict(waypoints=[[0.0, 0.0], [1.0, [2.0]]]), {}, 'path.points[1].positions is'),
    (dict(joint_names=None), {}, 'path.joint_names is None'),
    (dict(joint_names='joint1'), {}, "path.joint_names is 'joint1'"),
    (dict(cancel=5), {}, 'cancel is 5'),
    ({}, dict(sample_period=0.0), 'settings.sample_period is 0.0'),
    ({}, dict(sample_period=math.nan), 'settings.sample_period is nan'),
    ({}, dict(pmp_steps=0), 'settings.pmp_steps is 0'),
    ({}, dict(grid_points=2.5), 'settings.grid_points is 2.5: it must be a whole number'),
    ({}, dict(planning_timeout=None), 'settings.planning_timeout is None'),
    ({}, dict(tolerance=-1.0), 'settings.tolerance is -1.0'),
    ({}, dict(epsilon=-5.0), 'settings.epsilon is -5.0'),
    ({}, dict(method='rrt'), "settings.method 'rrt'"),
    ({}, dict(energy_weights=['a', 1.0]), 'energy_weights is'),
]


@pytest.mark.parametrize('args, fields, named', BAD_ARGUMENTS)
def test_a_python_callers_bad_argument_is_named(args, fields, named):
    """Planner.plan called from Python with arguments or settings of the wrong type or
    outside their range: a failure whose message names the field and the value, never an
    internal error."""
    call = dict(joint_names=NAMES, waypoints=[[0.0, 0.0], [1.0, 0.5]], epsilon=-1.0,
                method='', settings=PlannerSettings(**fields))
    call.update(args)
    r = Planner(ARM).plan(**call)
    assert not r.success and named in r.message, r.message
    assert not r.message.startswith('internal error') and r.trajectory is None, r.message
    good = Planner(ARM).plan(NAMES, [[0.0, 0.0], [1.0, 0.5]], 0.1, 'pmp')
    assert good.success, good.message


def _record(problems, i, via, request, exc, answer=None):
    names, rows, eps, method = request
    problems.append(f'#{i} via {via}: {type(exc).__name__}: {exc}\n'
                    f'    request: names={names!r} points={rows!r} epsilon={eps!r} '
                    f'method={method!r}\n'
                    f'    answer: {answer!r}')


def test_node_random_sequence(node):
    """
    NODE_REQUESTS random requests (NODE_SEED) to one node: ~3/4 on the service, ~1/4 on
    ~/waypoints (planned with the node's epsilon and method). Every problem is collected and
    all are reported together, each with its request.
    """
    proc, log = node
    _cap_address_space(proc.pid)
    rng = np.random.default_rng(NODE_SEED)
    problems, outcomes, slowest = [], {}, (0.0, None)
    start = time.monotonic()
    with PlanClient(wait=30) as client, TopicProbe('fuzz_topic_probe') as probe:
        for i in range(NODE_REQUESTS):
            request = random_node_request(rng)
            names, rows, eps, method = request
            via = 'topic' if rng.random() < 0.25 else 'service'
            answer = None
            try:
                if via == 'service':
                    r = client.plan(names, rows, eps, method, timeout=ANSWER_TIMEOUT)
                    answer = (r.success, r.message)
                    outcomes[outcome(r)] = outcomes.get(outcome(r), 0) + 1
                    slowest = max(slowest, (r.planning_time, i))
                    check_message_answer(r, r.trajectory, names, rows, eps, method)
                else:
                    before = len(probe.trajectories)
                    r = probe.send(path_msg(names, rows), timeout=ANSWER_TIMEOUT)
                    answer = (r.success, r.message)
                    outcomes[outcome(r)] = outcomes.get(outcome(r), 0) + 1
                    slowest = max(slowest, (r.planning_time, i))
                    new = probe.trajectories[before:]
                    assert len(new) == (1 if r.success else 0), \
                        f'{len(new)} trajectories published for success={r.success}'
                    # the result message carries the trajectory too (effort filled: default)
                    check_message_answer(r, r.trajectory, names, rows, -1.0, '')
                    if new:
                        check_message_answer(r, new[0], names, rows, -1.0, '')
            except (AssertionError, TimeoutError) as exc:
                _record(problems, i, via, request, exc, answer)
            assert proc.poll() is None, \
                f'the node died at request #{i}:\n' + '\n'.join(problems) + log.read_text()
        # still serving a valid request, and keeping the contract
        good = (NAMES, [[0.0, 0.0], [1.0, 0.5], [1.5, 1.5]], 0.1, 'pmp')
        try:
            r = client.plan(*good, timeout=ANSWER_TIMEOUT)
            assert r.success, r.message
            check_message_answer(r, r.trajectory, *good)
        except (AssertionError, TimeoutError) as exc:
            _record(problems, 'final', 'service', good, exc)
    elapsed = time.monotonic() - start
    print(f'{NODE_REQUESTS + 1} requests in {elapsed:.1f} s (slowest plan: {slowest[0]:.2f} s, '
          f'#{slowest[1]}); answers:',
          ', '.join(f'{k}: {v}' for k, v in sorted(outcomes.items(), key=lambda kv: -kv[1])))
    assert not problems, f'{len(problems)} of {NODE_REQUESTS + 1} answers broke a property ' \
        f'({elapsed:.1f} s):\n' + '\n'.join(problems)
