"""
The node as a user runs it: a subprocess (`python -m te_planner --ros-args ...`) in its own
ROS domain, called through the service and driven through the topics.
"""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters

from te_planner.client import PlanClient, path_msg, start_node, stop_node
from te_planner.examples import panda_sine_waypoints
from te_planner.model import RobotModel, example_robot_urdf

from conftest import ARM_PATHS
from ros_helpers import TopicProbe, isolate_ros, node_fixture

PERIOD = 0.002
node = node_fixture('-p', f'sample_period:={PERIOD}', '-p', 'epsilon:=0.2')
ARM = RobotModel.builtin()


@pytest.fixture(scope='module')
def client(node):
    with PlanClient() as c:
        yield c


def _t(point):
    return point.time_from_start.sec + 1e-9 * point.time_from_start.nanosec


def check_contract(traj, waypoints, period=PERIOD, model=ARM, effort=True):
    """The trajectory contract of the service and ~/trajectory."""
    assert traj.joint_names == model.joint_names
    t = np.array([_t(p) for p in traj.points])
    q = np.array([p.positions for p in traj.points])
    qd = np.array([p.velocities for p in traj.points])
    qdd = np.array([p.accelerations for p in traj.points])
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(np.diff(t)[:-1], period, atol=2e-9)
    assert 0 < t[-1] - t[-2] <= period + 1e-9
    w = np.asarray(waypoints, dtype=float)
    np.testing.assert_allclose(q[0], w[0], atol=1e-12)
    np.testing.assert_allclose(q[-1], w[-1], atol=1e-12)
    assert np.all(qd[-1] == 0.0) and np.all(qd[0] == 0.0)
    # passes every waypoint, in order: the nearest sample is within one sample's travel
    travel = np.max(np.linalg.norm(qd, axis=1)) * period
    nearest = [int(np.argmin(np.linalg.norm(q - wk, axis=1))) for wk in w]
    for k, i in enumerate(nearest):
        assert np.linalg.norm(q[i] - w[k]) <= travel, (k, q[i], w[k])
    assert nearest == sorted(nearest)
    if effort:
        tau = np.array([p.effort for p in traj.points])
        assert np.all(np.abs(tau) <= model.torque_limits * (1 + 1e-6))
        ref = np.array([model.rnea(*x) for x in zip(q, qd, qdd)])
        np.testing.assert_allclose(tau, ref, atol=1e-8)
    return t, q, qd, qdd


@pytest.mark.parametrize('method', ['pmp', 'direct', 'toppra'])
def test_service_round_trip(client, method):
    w = ARM_PATHS['s_curve']
    # joints listed in the other order: the answer is in the model's order
    r = client.plan(['joint2', 'joint1'], [[b, a] for a, b in w], 0.1, method)
    assert r.success, r.message
    assert r.method == method
    assert r.epsilon == (0.0 if method == 'toppra' else pytest.approx(0.1))
    t, q, qd, qdd = check_contract(r.trajectory, w)
    assert r.motion_time == pytest.approx(t[-1], abs=1e-9)   # time_from_start is in ns
    assert r.time_optimal_time <= r.motion_time * (1 + 1e-9)
    assert r.cost == pytest.approx(r.motion_time + r.epsilon ** 2 * r.energy)
    assert r.planning_time > 0
    if method == 'pmp':
        # a time-energy optimal motion starts and ends with a non-zero acceleration
        assert np.linalg.norm(qdd[0]) > 0.1 and np.linalg.norm(qdd[-1]) > 0.1
        assert 'shooting: residual' in r.message and 'arcs' in r.message


def test_defaults_from_parameters(client):
    r = client.plan(['joint1', 'joint2'], ARM_PATHS['bend'])      # epsilon -1, method ''
    assert r.success and r.method == 'pmp' and r.epsilon == pytest.approx(0.2)
    r0 = client.plan(['joint1', 'joint2'], ARM_PATHS['bend'], 0.0)
    assert r0.success and r0.method == 'toppra'
    assert r0.motion_time == pytest.approx(r.time_optimal_time)


def test_topic_pipeline(node):
    with TopicProbe('topic_tester') as probe:
        result = probe.send(path_msg(['joint1', 'joint2'], ARM_PATHS['bend']))
        assert result.success and result.method == 'pmp'
        assert len(probe.trajectories) == 1
        check_contract(probe.trajectories[0], ARM_PATHS['bend'])
        # a bad path: a result saying why, and no trajectory
        result = probe.send(path_msg(['joint1', 'elbow'], ARM_PATHS['bend']))
        assert not result.success
        assert "path.joint_names[1] 'elbow' is not a joint of the model" in result.message
        assert len(probe.trajectories) == 1


BAD_REQUESTS = [
    ([], [[0, 0], [1, 1]], 'path.joint_names is empty'),
    (['joint1', 'joint2'], [], 'path.points has 0 point(s)'),
    (['joint1', 'joint2'], [[0, 0]], 'path.points has 1 point(s)'),
    (['joint1', 'joint2'], [[0.5, 0.5], [0.5, 0.5]], 'all waypoints in path.points are equal'),
    (['joint1', 'joint2'], [[0, 0], [1, math.nan]],
     "path.points[1].positions[1] (joint 'joint2') is nan"),
    (['joint1', 'joint2'], [[0, 0], [math.inf, 1]],
     "path.points[1].positions[0] (joint 'joint1') is inf"),
    (['joint1', 'wrist'], [[0, 0], [1, 1]], "path.joint_names[1] 'wrist' is not a joint"),
    (['joint1', 'joint1'], [[0, 0], [1, 1]], "path.joint_names[1] 'joint1' is listed twice"),
    (['joint1', 'joint2'], [[0, 0], [1, 1, 1]], 'path.points[1].positions has 3 values for 2'),
    (['joint1', 'joint2'], [[0, 0], [1e-9, 0.0]], 'the path is too short to plan'),
]


@pytest.mark.parametrize('names, points, text', BAD_REQUESTS)
def test_bad_requests_are_answered(client, names, points, text):
    r = client.plan(names, points, 0.1, 'pmp')
    assert not r.success
    assert text in r.message, r.message
    assert len(r.trajectory.points) == 0


@pytest.mark.parametrize('epsilon, method, text', [
    (math.nan, 'pmp', 'epsilon is nan'),
    (math.inf, '', 'epsilon is inf'),
    (0.1, 'rrt', "method 'rrt' is unknown"),
])
def test_bad_epsilon_and_method(client, epsilon, method, text):
    r = client.plan(['joint1', 'joint2'], ARM_PATHS['bend'], epsilon, method)
    assert not r.success and text in r.message, r.message


def test_still_serves_after_bad_requests(client):
    r = client.plan(['joint1', 'joint2'], ARM_PATHS['line'], 0.1, 'pmp')
    assert r.success, r.message


def _param_call(client, srv_type, name, request):
    cli = client.node.create_client(srv_type, f'/te_planner/{name}')
    assert cli.wait_for_service(timeout_sec=10)
    future = cli.call_async(request)
    client._executor.spin_until_future_complete(future, timeout_sec=10)
    client.node.destroy_client(cli)
    return future.result()


def _set(client, name, value, ptype):
    req = SetParameters.Request()
    field = {ParameterType.PARAMETER_DOUBLE: 'double_value',
             ParameterType.PARAMETER_STRING: 'string_value',
             ParameterType.PARAMETER_INTEGER: 'integer_value',
             ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value'}[ptype]
    v = ParameterValue(type=ptype)
    setattr(v, field, value)
    req.parameters = [ParameterMsg(name=name, value=v)]
    return _param_call(client, SetParameters, 'set_parameters', req).results[0]


def _get(client, name):
    req = GetParameters.Request(names=[name])
    return _param_call(client, GetParameters, 'get_parameters', req).values[0]


def test_runtime_parameters_are_validated(client):
    bad = _set(client, 'method', 'rrt', ParameterType.PARAMETER_STRING)
    assert not bad.successful and "method 'rrt' is unknown" in bad.reason
    assert _get(client, 'method').string_value == 'pmp'
    bad = _set(client, 'epsilon', -1.0, ParameterType.PARAMETER_DOUBLE)
    assert not bad.successful
    bad = _set(client, 'torque_limits', [40.0], ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert not bad.successful and 'torque_limits has 1 entries' in bad.reason
    bad = _set(client, 'robot_description', '<robot/>', ParameterType.PARAMETER_STRING)
    assert not bad.successful
    # a good change takes effect on the next request, and is undone for the other tests
    ok = _set(client, 'torque_limits', [30.0, 15.0], ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert ok.successful, ok.reason
    try:
        r = client.plan(['joint1', 'joint2'], ARM_PATHS['bend'], 0.0, 'toppra')
        tau = np.array([p.effort for p in r.trajectory.points])
        assert np.max(np.abs(tau[:, 0])) == pytest.approx(30.0, rel=1e-3)
    finally:
        assert _set(client, 'torque_limits', [40.0, 20.0],
                    ParameterType.PARAMETER_DOUBLE_ARRAY).successful


def test_time_factor_through_the_service(client):
    """A time factor gives the optimum of f x the time-optimal time, and its eps that plan."""
    w = ARM_PATHS['s_curve']
    r = client.plan(['joint1', 'joint2'], w, 0.3, 'pmp', time_factor=1.15)
    assert r.success and r.method == 'pmp', r.message
    assert abs(r.motion_time / r.time_optimal_time / 1.15 - 1) < 1e-3
    assert 'time_factor 1.15' in r.message and 'epsilon of the request is not used' in \
        r.message
    again = client.plan(['joint1', 'joint2'], w, r.epsilon, 'pmp')
    assert again.motion_time == pytest.approx(r.motion_time, rel=1e-9)
    check_contract(r.trajectory, w)
    for f, text in [(0.5, 'time_factor is 0.5: it must be finite and >= 1'),
                    (math.nan, 'time_factor is nan'), (math.inf, 'time_factor is inf')]:
        bad = client.plan(['joint1', 'joint2'], w, -1.0, 'pmp', time_factor=f)
        assert not bad.success and text in bad.message, bad.message


def test_reversal_through_the_service(client):
    """A path that turns straight back (A, B, A) is planned by pmp through the service, at
    rest at B, and its trajectory keeps the whole contract."""
    w = [[0.0, 0.0], [1.0, 0.5], [0.0, 0.0]]
    r = client.plan(['joint1', 'joint2'], w, 0.1, 'pmp')
    assert r.success and r.method == 'pmp', r.message
    assert 'turns straight back at waypoint(s) 1' in r.message
    # the contract of check_contract, but for the waypoints in order (A comes twice)
    traj = r.trajectory
    t = np.array([_t(p) for p in traj.points])
    q, qd, qdd, tau = (np.array([getattr(p, f) for p in traj.points])
                       for f in ('positions', 'velocities', 'accelerations', 'effort'))
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(np.diff(t)[:-1], PERIOD, atol=2e-9)
    np.testing.assert_allclose(q[[0, -1]], [w[0], w[2]], atol=1e-12)
    assert np.all(qd[[0, -1]] == 0.0)
    np.testing.assert_allclose(tau, [ARM.rnea(*x) for x in zip(q, qd, qdd)], atol=1e-8)
    assert np.all(np.abs(tau) <= ARM.torque_limits * (1 + 1e-6))
    k = int(np.argmin(np.linalg.norm(q - w[1], axis=1)))      # reaches B, at rest there
    travel = np.max(np.linalg.norm(qd, axis=1)) * PERIOD
    assert np.linalg.norm(q[k] - w[1]) <= travel and 0 < k < len(t) - 1
    assert np.linalg.norm(qd[k]) <= 0.05 * np.max(np.linalg.norm(qd, axis=1))


def test_energy_weights_and_point_budget_parameters(client):
    bad = _set(client, 'energy_weights', [1.0], ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert not bad.successful and 'energy_weights has 1 entries; the model has 2' in bad.reason
    bad = _set(client, 'energy_weights', [1.0, -2.0], ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert not bad.successful and "energy_weights of joint 'joint2' is -2.0" in bad.reason
    plain = client.plan(['joint1', 'joint2'], ARM_PATHS['bend'], 0.1, 'pmp')
    assert _set(client, 'energy_weights', [1.0, 4.0],
                ParameterType.PARAMETER_DOUBLE_ARRAY).successful
    try:
        weighted = client.plan(['joint1', 'joint2'], ARM_PATHS['bend'], 0.1, 'pmp')
        assert weighted.success and weighted.motion_time > plain.motion_time * 1.01
    finally:
        assert _set(client, 'energy_weights', [1.0, 1.0],
                    ParameterType.PARAMETER_DOUBLE_ARRAY).successful
    assert _set(client, 'max_trajectory_points', 50,
                ParameterType.PARAMETER_INTEGER).successful
    try:
        r = client.plan(['joint1', 'joint2'], ARM_PATHS['bend'], 0.1, 'pmp')
        assert not r.success and 'trajectory points, more than max_trajectory_points (50)' in \
            r.message and 'raise sample_period or max_trajectory_points' in r.message
    finally:
        assert _set(client, 'max_trajectory_points', 100000,
                    ParameterType.PARAMETER_INTEGER).successful


def test_bad_start_parameter_stops_with_a_message():
    isolate_ros()
    cases = [('method:=rrt', "cannot start: method 'rrt' is unknown"),
             ('urdf_file:=/nonexistent/robot.urdf',
              "urdf_file '/nonexistent/robot.urdf' cannot be read"),
             ('sample_period:=0.0', 'Parameter sample_period out of range'),
             ('torque_limits:=[30,15]', "expecting type 'DOUBLE_ARRAY'"),
             ('torque_limits:=[-1.0,2.0]', "torque_limits of joint 'joint1' is -1.0"),
             ('hold_positions:=[1.0,0.0,0.0]',
              'hold_positions has 3 entries; the model has 2 joints')]
    # all started at once: each stops at start-up
    procs = [subprocess.Popen([sys.executable, '-m', 'te_planner', '--ros-args', '-p', arg],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for arg, _ in cases]
    try:
        errors = [proc.communicate(timeout=60)[1] for proc in procs]
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()
    for (arg, text), proc, err in zip(cases, procs, errors):
        assert proc.returncode == 2 and text in err, (arg, proc.returncode, err)
        assert 'Traceback' not in err, (arg, err)


def test_params_file_and_sigterm(tmp_path):
    isolate_ros(offset=1)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    log = tmp_path / 'node.log'
    with open(log, 'w') as f:
        proc = start_node(['--params-file', os.path.join(root, 'config', 'params.yaml'),
                           '-r', '__node:=te_planner', '-p', 'epsilon:=0.05'], stdout=f,
                          stderr=f)
    try:
        with PlanClient() as c:
            r = c.plan(['joint1', 'joint2'], ARM_PATHS['bend'])
            assert r.success and r.epsilon == pytest.approx(0.05)
            n = len(r.trajectory.points)
            assert n == math.ceil(r.motion_time / 0.01 - 1e-9) + 1   # params.yaml: 0.01 s
    finally:
        proc.terminate()   # SIGTERM
        try:
            code = proc.wait(timeout=10)
        finally:
            stop_node(proc)
            isolate_ros()
    assert code == 0, log.read_text()


def test_a_urdf_robot_from_robot_description(tmp_path):
    """
    A user's arm given the ROS way, URDF XML in robot_description (here from a params
    file): the Panda's 7 arm joints planned with pmp, fingers held and not named, the
    velocity limits ridden, and the trajectory contract kept.
    """
    urdf_path = example_robot_urdf('panda_description/urdf/panda.urdf')
    with open(urdf_path) as f:
        urdf = f.read()
    params = tmp_path / 'panda.yaml'
    params.write_text('/**:\n  ros__parameters:\n    robot_description: |\n' +
                      ''.join(f'      {line}\n' for line in urdf.splitlines()))
    panda = RobotModel.from_urdf(urdf)
    arm = panda.subset(panda.joint_names[:7])
    w = panda_sine_waypoints(arm)
    isolate_ros(offset=3)
    log = tmp_path / 'node.log'
    with open(log, 'w') as f:
        proc = start_node(['--params-file', str(params), '-p', f'sample_period:={PERIOD}'],
                          stdout=f, stderr=f)
    try:
        with PlanClient(wait=60) as c:
            r = c.plan(arm.joint_names, w.tolist(), 0.005 ** 0.5, 'pmp')
    finally:
        code = stop_node(proc)
        isolate_ros()
    assert code == 0, log.read_text()
    assert r.success and r.method == 'pmp', r.message
    assert 'velocity arcs' in r.message and 'velocity (panda_joint' in r.message
    _, _, qd, _ = check_contract(r.trajectory, w, model=arm)
    # the shot's samples keep the velocity limits to its interpolation (1.3e-6 measured)
    assert np.max(np.abs(qd) / arm.velocity_limits) <= 1 + 1e-5
