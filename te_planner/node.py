"""
The te_planner ROS 2 node: a thin adapter from messages and parameters to
:class:`te_planner.planner.Planner` and back.

Interfaces (relative to the node, so /te_planner/... by default):

- service ``~/plan`` (te_planner_interfaces/srv/PlanTrajectory);
- subscription ``~/waypoints`` (trajectory_msgs/JointTrajectory): planned with the
  node's parameters; while a plan runs only the newest message waits (older
  waiting ones are dropped and counted in the log);
- publications ``~/trajectory`` (trajectory_msgs/JointTrajectory, successful topic
  plans only) and ``~/result`` (te_planner_interfaces/msg/PlanResult, every topic
  plan, failures included).

QoS: all three topics are reliable and volatile with a history of 10. Volatile
on purpose: a controller that starts late must not receive (and execute) an old
trajectory.
"""

import array
import math
import signal
import sys
import threading

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, DurabilityPolicy
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from te_planner_interfaces.msg import PlanResult as PlanResultMsg
from te_planner_interfaces.srv import PlanTrajectory

from .model import ModelError, RobotModel
from .planner import (METHODS, SETTING_RANGES as RANGES, Planner, PlannerSettings, PlanningError,
                      check_energy_weights)
from .pmp import warm_up

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# name: (default or type, description, range (lo, hi) or None, read_only)
PARAMETERS = {
    'robot_description': ('', 'URDF XML of the robot. Empty: urdf_file, or the built-in two-link '
                          'arm of Shiller (1994) Table 1 when both are empty.', None, True),
    'urdf_file': ('', 'Path of a URDF file (used when robot_description is empty).', None, True),
    'gravity': (None, 'Gravity on (true) or off. Default: true for a URDF, false for the '
                'built-in arm (it moves in a horizontal plane).', None, False),
    'torque_limits': (None, 'Torque limits [N m] per model joint, overriding the URDF '
                      'effort limits. Unset: from the model.', None, False),
    'velocity_limits': (None, 'Joint velocity limits [rad/s] per model joint, overriding '
                        'the URDF. Unset: from the model.', None, False),
    'hold_positions': (None, 'Positions [rad] at which joints that a request does not name '
                       'are held, one per model joint (entries of named joints unused). '
                       'Unset: 0 (or mid-range if 0 is outside the limits).', None, False),
    'epsilon': (0.1, 'eps of J = t_f + eps^2 * integral(tau^T tau) dt for requests that do '
                'not set one. 0: time-optimal.', RANGES['epsilon'], False),
    'method': ('pmp', 'Method for requests that do not name one: pmp, direct or toppra.',
               None, False),
    'grid_points': (1000, 'Intervals of the path grid (TOPP-RA, direct, path dynamics).',
                    RANGES['grid_points'], False),
    'pmp_steps': (2000, 'RK4 steps of the PMP integration over the motion.',
                  RANGES['pmp_steps'], False),
    'sample_period': (0.01, 'Period [s] of the output trajectory points.',
                      RANGES['sample_period'], False),
    'fill_effort': (True, 'Fill effort on ~/trajectory (a position-controlled '
                    'joint_trajectory_controller rejects non-empty effort: set false).',
                    None, False),
    'planning_timeout': (10.0, 'Time budget [s] of one plan; 0: none.',
                         RANGES['planning_timeout'], False),
    'max_waypoints': (1000, 'Most waypoints accepted in one request.',
                      RANGES['max_waypoints'], False),
    'max_trajectory_points': (100000, 'Most points of one answer: a longer motion at '
                              'sample_period is refused before it is sampled.',
                              RANGES['max_points'], False),
    'energy_weights': (None, 'Weights w_i >= 0 of each model joint in the energy: J = t_f + '
                       'eps^2 * integral(tau^T diag(w) tau) dt. Unset: all 1 (the paper\'s '
                       'cost).', None, False),
    'time_factor': (0.0, 'For topic plans: f >= 1 plans the time-energy optimum whose motion '
                    'time is f x the time-optimal time (its eps is found); 0: epsilon '
                    'decides.', RANGES['time_factor'], False),
}
MODEL_PARAMETERS = ('gravity', 'torque_limits', 'velocity_limits', 'hold_positions')
ARRAY_PARAMETERS = ('torque_limits', 'velocity_limits', 'hold_positions', 'energy_weights')
_ARRAY = ParameterType.PARAMETER_DOUBLE_ARRAY


def _descriptor(name, default, text, rng, read_only):
    d = ParameterDescriptor(name=name, description=text, read_only=read_only)
    if name in ARRAY_PARAMETERS:
        d.type = _ARRAY
    elif name == 'gravity':
        d.type = ParameterType.PARAMETER_BOOL
    if rng is not None:
        if isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=rng[0], to_value=rng[1], step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=rng[0], to_value=rng[1],
                                                         step=0.0)]
    return d


def build_model(values):
    """A RobotModel from a dict of parameter values (None: unset). Raises ModelError."""
    desc, urdf = values['robot_description'], values['urdf_file']
    if desc or urdf:
        base = RobotModel.from_urdf(desc) if desc else RobotModel.from_urdf_file(urdf)
        gravity = True
    else:
        base = RobotModel.builtin()
        gravity = False
    if values['gravity'] is not None:
        gravity = values['gravity']
    kw = {key: list(values[key]) for key in ('torque_limits', 'velocity_limits')
          if values[key]}
    hold = values['hold_positions']
    if hold:
        if len(hold) != base.n:
            raise ModelError(f'hold_positions has {len(hold)} entries; the model has {base.n} '
                             f'joints ({", ".join(base.joint_names)})')
        kw['hold_positions'] = dict(zip(base.joint_names, hold))
    return RobotModel(base.pin_model, gravity=gravity, tip_frame=base.tip_frame, **kw)


def waypoints_from_msg(msg):
    """(joint_names, list of positions) of a JointTrajectory used as a path."""
    return list(msg.joint_names), [list(p.positions) for p in msg.points]


def trajectory_to_msg(result, fill_effort=True):
    """A JointTrajectory of a successful PlanResult (header stamp 0: start on receipt).

    Each point's arrays are set as array.array('d'), what the message holds: no Python
    list and no per-element check on the way (1.2-2.5x faster for 1,500-7,000 points)."""
    msg = JointTrajectory()
    msg.joint_names = list(result.joint_names)
    tr = result.trajectory
    if tr is None:
        return msg
    ns = np.round(np.asarray(tr.t) * 1e9).astype(np.int64)
    sec, nanosec = (ns // 1_000_000_000).tolist(), (ns % 1_000_000_000).tolist()
    q, qd, qdd, tau = (np.ascontiguousarray(x, dtype=float)
                       for x in (tr.q, tr.qd, tr.qdd, tr.tau))
    points = msg.points
    for k in range(len(sec)):
        p = JointTrajectoryPoint()
        p.positions = array.array('d', q[k].tobytes())
        p.velocities = array.array('d', qd[k].tobytes())
        p.accelerations = array.array('d', qdd[k].tobytes())
        if fill_effort:
            p.effort = array.array('d', tau[k].tobytes())
        p.time_from_start = Duration(sec=sec[k], nanosec=nanosec[k])
        points.append(p)
    return msg


def _fill(target, result, fill_effort=True):
    target.success = bool(result.success)
    target.message = result.message
    target.trajectory = trajectory_to_msg(result, fill_effort)
    for name in ('motion_time', 'energy', 'cost', 'time_optimal_time', 'epsilon',
                 'planning_time'):
        setattr(target, name, float(getattr(result, name)))
    target.method = result.method
    return target


class TePlannerNode(Node):
    """Time-energy optimal trajectory planning along joint paths."""

    def __init__(self, **kwargs):
        super().__init__('te_planner', **kwargs)
        for name, (default, text, rng, read_only) in PARAMETERS.items():
            d = _descriptor(name, default, text, rng, read_only)
            if default is None:
                self.declare_parameter(name, Parameter.Type.BOOL if name == 'gravity'
                                       else Parameter.Type.DOUBLE_ARRAY, d)
            else:
                self.declare_parameter(name, default, d)
        values = {name: self._value(name) for name in PARAMETERS}
        problem = self._check_settings(values)
        if problem:
            raise ModelError(problem)
        self._planner = Planner(build_model(values))
        problem = self._check_weights(values, self._planner.model)
        if problem:
            raise ModelError(problem)
        self._values = values
        warm_up()  # load the compiled integrator now, not in the first request
        self._lock = threading.Lock()         # guards _values and _planner swaps
        self._cancel = threading.Event()      # set when the node stops: plans end early
        self._plan_lock = threading.Lock()    # one plan at a time (pinocchio data is shared)
        self._staged = None                   # values accepted by _on_set, applied by _post_set
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

        self._service_group = ReentrantCallbackGroup()
        self.create_service(PlanTrajectory, '~/plan', self._on_plan,
                            callback_group=self._service_group)
        self._traj_pub = self.create_publisher(JointTrajectory, '~/trajectory', QOS)
        self._result_pub = self.create_publisher(PlanResultMsg, '~/result', QOS)
        self.create_subscription(JointTrajectory, '~/waypoints', self._on_waypoints, QOS,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self._pending = None
        self._dropped = 0
        self._wake = threading.Condition()
        self._stop = False
        self._worker = threading.Thread(target=self._topic_worker, name='te_planner_topic',
                                        daemon=True)
        self._worker.start()
        m = self._planner.model
        self.get_logger().info(
            f'ready: {len(m.joint_names)} joints ({", ".join(m.joint_names)}), torque limits '
            f'{np.round(m.torque_limits, 3).tolist()} N m, gravity {"on" if m.gravity else "off"}'
            f', method {values["method"]}, epsilon {values["epsilon"]}')

    # -------------------------------------------------------------- parameters
    def _value(self, name):
        try:
            v = self.get_parameter(name).value
        except rclpy.exceptions.ParameterUninitializedException:
            return None
        return list(v) if isinstance(v, (list, tuple, np.ndarray)) else v

    @staticmethod
    def _check_settings(values):
        if values['method'] not in METHODS:
            return f'method {values["method"]!r} is unknown: use one of {", ".join(METHODS)}'
        for name in ARRAY_PARAMETERS:
            v = values[name]
            if v is not None and not all(math.isfinite(x) for x in v):
                return f'{name} has a non-finite entry: {list(v)}'
        f = values['time_factor']
        if f != 0 and f < 1:
            return f'time_factor is {f}: it must be >= 1 (1: time-optimal) or 0 (not used)'
        return ''

    @staticmethod
    def _check_weights(values, model):
        if values['energy_weights'] is None:
            return ''
        try:
            check_energy_weights(values['energy_weights'], model.joint_names)
        except PlanningError as exc:
            return str(exc)
        return ''

    def _on_set(self, params):
        with self._lock:
            values = dict(self._values)
        for p in params:
            values[p.name] = (list(p.value) if p.type_ == Parameter.Type.DOUBLE_ARRAY
                              else p.value) if p.type_ != Parameter.Type.NOT_SET else None
        problem = self._check_settings(values)
        if problem:
            return SetParametersResult(successful=False, reason=problem)
        model = self._planner.model
        if any(p.name in MODEL_PARAMETERS for p in params):
            try:
                values['_model'] = model = build_model(values)
            except ModelError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        problem = self._check_weights(values, model)
        if problem:
            return SetParametersResult(successful=False, reason=problem)
        self._staged = values
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        values = self._staged
        if values is None:
            return
        model = values.pop('_model', None)
        with self._lock:
            self._values = values
            if model is not None:
                self._planner = Planner(model)
        self._staged = None

    def settings(self):
        """One consistent snapshot of the planning settings and the planner."""
        with self._lock:
            v = self._values
            s = PlannerSettings(epsilon=float(v['epsilon']), method=v['method'],
                                grid_points=int(v['grid_points']),
                                pmp_steps=int(v['pmp_steps']),
                                sample_period=float(v['sample_period']),
                                max_waypoints=int(v['max_waypoints']),
                                planning_timeout=float(v['planning_timeout']),
                                max_points=int(v['max_trajectory_points']),
                                energy_weights=(None if v['energy_weights'] is None
                                                else tuple(v['energy_weights'])),
                                time_factor=float(v['time_factor']))
            return s, self._planner, bool(v['fill_effort'])

    # ---------------------------------------------------------------- planning
    def _plan(self, joint_names, waypoints, epsilon, method, time_factor=-1.0):
        settings, planner, fill_effort = self.settings()
        with self._plan_lock:
            result = planner.plan(joint_names, waypoints, epsilon, method, settings,
                                  time_factor, self._cancel)
        text = f'in {result.planning_time:.3f} s: {result.message}'
        if result.success:
            self.get_logger().info(f'plan ok {text}')
        else:
            self.get_logger().warning(f'plan FAILED {text}')
        return result, fill_effort

    def _on_plan(self, request, response):
        try:
            names, points = waypoints_from_msg(request.path)
            result, _ = self._plan(names, points, request.epsilon, request.method,
                                   request.time_factor)
            return _fill(response, result, fill_effort=True)
        except Exception as exc:  # never let a request take the node down
            self.get_logger().error(f'internal error while planning: {exc!r}')
            response.success = False
            response.message = f'internal error: {exc!r}'
            return response

    def _on_waypoints(self, msg):
        with self._wake:
            if self._pending is not None:
                self._dropped += 1
                self.get_logger().warning(
                    f'~/waypoints: a newer path arrived while planning; dropped the older '
                    f'waiting one ({self._dropped} dropped so far)')
            self._pending = msg
            self._wake.notify()

    def _topic_worker(self):
        while True:
            with self._wake:
                while self._pending is None and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                msg, self._pending = self._pending, None
            try:
                names, points = waypoints_from_msg(msg)
                result, fill_effort = self._plan(names, points, -1.0, '')
                out = _fill(PlanResultMsg(), result, fill_effort)
                out.header.stamp = self.get_clock().now().to_msg()
                with self._wake:
                    if self._stop:         # shutting down: the publishers are going away
                        return
                if result.success:
                    self._traj_pub.publish(out.trajectory)
                self._result_pub.publish(out)
            except Exception as exc:  # keep serving
                self.get_logger().error(f'internal error on ~/waypoints: {exc!r}')

    def destroy_node(self):
        self._cancel.set()          # a plan in progress stops at its next budget check
        with self._wake:
            self._stop = True
            self._wake.notify()
        self._worker.join(timeout=5.0)
        return super().destroy_node()


SIGNAL_POLL = 0.2   # [s] the longest the main thread waits in rclpy without looking at signals


def main(args=None):
    # SIGTERM (what a process manager sends) must stop the node as surely as SIGINT (issue
    # #13). rclpy's signal thread wakes the executor (its signal guard condition) before it
    # shuts the context down: an executor that wakes first sees a valid context and waits
    # again, with nothing left to wake it. rclpy chains its handler to the one installed
    # before rclpy.init, so with Python's SIGINT handler on SIGTERM too, the woken main
    # thread raises KeyboardInterrupt, whatever the context's state: the path of SIGINT.
    #
    # That handler runs only when the main thread is back in Python, and what brings it back
    # from its wait is rclpy's signal thread (the guard condition). A full test run showed
    # nodes still waiting 5 s after SIGINT, idle after large plans, with that thread at idle
    # priority on the main thread's CPU (test_signals does that to show the race), in 2 of 5
    # runs; alone the test passed. So the main thread waits at most SIGNAL_POLL at a time:
    # a signal then stops the node within that, whether or not the signal thread runs.
    # SIGINT gets the handler explicitly too: a process started with SIGINT ignored (a
    # background job of a script) has none.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init(args=args)
    node = None
    try:
        node = TePlannerNode()
        executor = MultiThreadedExecutor(num_threads=4)
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=SIGNAL_POLL)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ModelError, rclpy.exceptions.ParameterException) as exc:
        # a bad parameter (ours, or one rclpy rejects by type or range): say which, no
        # traceback
        print(f'te_planner: cannot start: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    finally:
        # first let rclpy's signal thread finish (this joins it): it must not trigger guard
        # conditions or shut the context down while they are torn down
        rclpy.uninstall_signal_handlers()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
