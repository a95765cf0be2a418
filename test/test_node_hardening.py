"""
Hardening of the node: bad input on the topic, concurrent clients, the time budget, parameter
changes during a plan, and no state carried between requests.
"""

import threading
import time

import numpy as np
import pytest
from trajectory_msgs.msg import JointTrajectory

from te_planner.client import PlanClient, path_msg

from conftest import ARM_PATHS
from ros_helpers import TopicProbe, node_fixture
from test_node import _get, _set

from rcl_interfaces.msg import ParameterType

node = node_fixture('-p', 'sample_period:=0.002', '-p', 'max_waypoints:=50')
NAMES = ['joint1', 'joint2']


@pytest.fixture(scope='module')
def client(node):
    with PlanClient() as c:
        yield c


def _topic_messages():
    """Bad messages for ~/waypoints, with the text each answer must contain."""
    out = []
    m = JointTrajectory()
    out.append((m, 'path.joint_names is empty'))
    m = path_msg(NAMES, [[0, 0]])
    out.append((m, 'path.points has 1 point(s)'))
    m = path_msg(NAMES, [[0, 0], [1, 1]])
    m.points[1].positions = [1.0]
    out.append((m, 'path.points[1].positions has 1 values for 2 joint_names'))
    m = path_msg(NAMES, [[0, 0], [1, float('nan')]])
    out.append((m, "path.points[1].positions[1] (joint 'joint2') is nan"))
    m = path_msg(['joint1', 'joint1'], [[0, 0], [1, 1]])
    out.append((m, "path.joint_names[1] 'joint1' is listed twice"))
    m = path_msg(NAMES, [[0, 0], [0, 1e-9]])
    out.append((m, 'the path is too short to plan'))
    m = path_msg(NAMES, [[0.01 * k, 0.0] for k in range(51)])
    out.append((m, 'path.points has 51 points: at most 50 are accepted (max_waypoints)'))
    return out


def test_bad_topic_messages_are_answered_on_result(node):
    with TopicProbe('bad_topic_tester') as probe:
        for msg, text in _topic_messages():
            result = probe.send(msg)
            assert not result.success
            assert text in result.message, result.message
        assert probe.trajectories == []


def test_consecutive_duplicate_waypoints_are_dropped(client):
    w = ARM_PATHS['bend']
    r = client.plan(NAMES, [w[0], w[0], w[1], w[1], w[1], w[2]], 0.1, 'pmp')
    assert r.success and 'dropped 3 repeated waypoint(s)' in r.message
    ref = client.plan(NAMES, w, 0.1, 'pmp')
    assert r.motion_time == ref.motion_time


def test_four_concurrent_clients_100_requests(node):
    """Every answer is correct: same as the answer of the same request made alone."""
    cases = [(ARM_PATHS['bend'], 0.1, 'pmp'), (ARM_PATHS['line'], 0.3, 'pmp'),
             (ARM_PATHS['s_curve'], 0.0, 'toppra'), (ARM_PATHS['bend'], 0.05, 'pmp')]
    with PlanClient() as c:
        expected = [c.plan(NAMES, w, e, m).motion_time for w, e, m in cases]
    failures, counts = [], [0] * 4

    def worker(i):
        try:
            with PlanClient() as c:
                for k in range(25):
                    w, e, m = cases[(i + k) % len(cases)]
                    r = c.plan(NAMES, w, e, m, timeout=60)
                    if not r.success or r.motion_time != expected[(i + k) % len(cases)]:
                        failures.append((i, k, r.success, r.message))
                    counts[i] += 1
        except Exception as exc:  # noqa: BLE001 - reported below
            failures.append((i, repr(exc)))

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not failures, failures[:3]
    assert sum(counts) == 100


def test_same_request_same_answer_whatever_came_before(client):
    first = client.plan(NAMES, ARM_PATHS['s_curve'], 0.2, 'pmp')
    client.plan(NAMES, ARM_PATHS['bend'], 0.01, 'direct')
    client.plan(['joint1', 'wrist'], ARM_PATHS['bend'], 0.2, 'pmp')
    client.plan(NAMES, ARM_PATHS['line'], 0.0, '')
    again = client.plan(NAMES, ARM_PATHS['s_curve'], 0.2, 'pmp')
    assert first.success and again.success
    q1 = np.array([p.positions for p in first.trajectory.points])
    q2 = np.array([p.positions for p in again.trajectory.points])
    assert q1.shape == q2.shape and np.array_equal(q1, q2)
    assert first.cost == again.cost


def test_plan_cut_by_the_time_budget(client):
    assert _set(client, 'planning_timeout', 0.001, ParameterType.PARAMETER_DOUBLE).successful
    try:
        t0 = time.monotonic()
        r = client.plan(NAMES, ARM_PATHS['s_curve'], 0.1, 'pmp')
        assert time.monotonic() - t0 < 2.0
        assert not r.success and 'planning_timeout (0.001 s) ran out' in r.message
        r = client.plan(NAMES, ARM_PATHS['s_curve'], 0.1, 'direct')
        assert not r.success and 'planning_timeout (0.001 s) ran out' in r.message
        assert r.planning_time < 0.2     # stages are not interrupted, but checked in between
    finally:
        assert _set(client, 'planning_timeout', 10.0, ParameterType.PARAMETER_DOUBLE).successful
    assert client.plan(NAMES, ARM_PATHS['s_curve'], 0.1, 'pmp').success


def test_parameters_answer_during_a_long_plan(client):
    # a plan long on any machine (the finest grid and the most RK4 steps the parameters
    # allow: 1.3 s in-process on this machine when fast; with 100000 steps alone it took
    # 0.45 s in a fresh clone's run, shorter than the wait and the answer): the parameter
    # service answers while it runs. Its budget is 60 s: with 10 s, under load (the suite's
    # two processes and a third job on two cores) the shooting's share ran out and direct
    # on the 20,000-point grid did not finish in the rest (10.9 s)
    assert _set(client, 'pmp_steps', 200000, ParameterType.PARAMETER_INTEGER).successful
    assert _set(client, 'grid_points', 20000, ParameterType.PARAMETER_INTEGER).successful
    assert _set(client, 'planning_timeout', 60.0, ParameterType.PARAMETER_DOUBLE).successful
    box = {}

    def long_plan():
        with PlanClient() as c:
            box['r'] = c.plan(NAMES, ARM_PATHS['s_curve'], 0.1, 'pmp', timeout=120)
            box['done'] = time.monotonic()

    th = threading.Thread(target=long_plan)
    th.start()
    try:
        time.sleep(0.25)
        t0 = time.monotonic()
        ok = _set(client, 'epsilon', 0.3, ParameterType.PARAMETER_DOUBLE)
        answered = time.monotonic()
        assert ok.successful and _get(client, 'epsilon').double_value == 0.3
        th.join(timeout=120)
        assert box['r'].success, box['r'].message
        assert answered - t0 < 0.5 and answered < box['done'], (answered - t0,
                                                                box['done'] - answered)
    finally:
        th.join(timeout=120)
        _set(client, 'pmp_steps', 2000, ParameterType.PARAMETER_INTEGER)
        _set(client, 'grid_points', 1000, ParameterType.PARAMETER_INTEGER)
        _set(client, 'epsilon', 0.1, ParameterType.PARAMETER_DOUBLE)
        _set(client, 'planning_timeout', 10.0, ParameterType.PARAMETER_DOUBLE)
