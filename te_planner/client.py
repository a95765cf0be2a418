"""
A small synchronous client of a running te_planner node (demo, benchmarks, tests).

    with PlanClient() as client:
        response = client.plan(['joint1', 'joint2'], [[0, 0], [1, 0.5]], epsilon=0.1)

and :func:`start_node` starts the node as a user does (a subprocess running
``python -m te_planner --ros-args ...``), for scripts that need their own.
"""

import os
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from te_planner_interfaces.srv import PlanTrajectory


def path_msg(joint_names, waypoints):
    """A JointTrajectory carrying waypoints (positions only)."""
    msg = JointTrajectory()
    msg.joint_names = list(joint_names)
    for w in waypoints:
        p = JointTrajectoryPoint()
        p.positions = [float(v) for v in w]
        msg.points.append(p)
    return msg


class PlanClient:
    """Calls /<node>/plan; owns an rclpy context of its own."""

    _count = 0

    def __init__(self, node_name='te_planner', wait=30.0):
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        PlanClient._count += 1
        self.node = Node(f'te_planner_client_{os.getpid()}_{PlanClient._count}',
                         context=self._context)
        self._executor = rclpy.executors.SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self.client = self.node.create_client(PlanTrajectory, f'/{node_name}/plan')
        if not self.client.wait_for_service(timeout_sec=wait):
            self.close()
            raise TimeoutError(f'service /{node_name}/plan did not appear within {wait} s')

    def plan(self, joint_names, waypoints, epsilon=-1.0, method='', timeout=120.0,
             time_factor=0.0):
        """Send one request; returns the response (raises TimeoutError if none came)."""
        req = PlanTrajectory.Request()
        req.path = path_msg(joint_names, waypoints)
        req.epsilon = float(epsilon)
        req.method = method
        req.time_factor = float(time_factor)
        return self.call(req, timeout)

    def call(self, request, timeout=120.0):
        future = self.client.call_async(request)
        self._executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            self.client.remove_pending_request(future)
            raise TimeoutError(f'no answer from the planner within {timeout} s')
        return future.result()

    def close(self):
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def start_node(ros_args=(), env=None, stdout=None, stderr=None):
    """Start ``python -m te_planner --ros-args <ros_args>``; returns the Popen."""
    cmd = [sys.executable, '-m', 'te_planner', '--ros-args', *ros_args]
    return subprocess.Popen(cmd, env=env or os.environ.copy(), stdout=stdout, stderr=stderr,
                            start_new_session=True)


def stop_node(proc, timeout=10.0):
    """SIGINT, then SIGKILL after ``timeout``; returns the exit code."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        deadline = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.wait()
