"""Isolation and process helpers for the tests that start the node."""

import os
import random

import pytest


def isolate_ros(offset=0):
    """
    Give this test process its own ROS domain, localhost-only discovery.

    offset picks a second domain, for a test that starts a node of its own beside the
    module's node of the same name.
    """
    if 'TE_PLANNER_TEST_DOMAIN' not in os.environ:
        os.environ['TE_PLANNER_TEST_DOMAIN'] = str(random.Random(os.getpid()).randint(10, 60))
    # pytest-xdist's workers (gw0, gw1, ...) inherit the run's base and take 4 domains each
    worker = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:])
    domain = int(os.environ['TE_PLANNER_TEST_DOMAIN']) + 4 * worker + offset
    os.environ['ROS_DOMAIN_ID'] = str(domain % 100)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    os.environ.pop('ROS_LOCALHOST_ONLY', None)


def node_fixture(*ros_args):
    """A module-scoped fixture: a running node started with ros_args, stopped afterwards."""
    from te_planner.client import start_node, stop_node

    @pytest.fixture(scope='module')
    def _fixture(tmp_path_factory):
        isolate_ros()
        log = tmp_path_factory.mktemp('node') / 'node.log'
        with open(log, 'w') as out:
            proc = start_node(ros_args, stdout=out, stderr=out)
        yield proc, log
        code = stop_node(proc)
        assert code == 0, f'node exit code {code}:\n{log.read_text()}'
    return _fixture


class TopicProbe:
    """
    A node of the test's own that publishes ~/waypoints and records ~/trajectory and
    ~/result of the planner (use as a context manager).
    """

    def __init__(self, name):
        import rclpy
        from trajectory_msgs.msg import JointTrajectory
        from te_planner_interfaces.msg import PlanResult
        isolate_ros()
        self._rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.trajectories, self.results = [], []
        self.node.create_subscription(JointTrajectory, '/te_planner/trajectory',
                                      self.trajectories.append, 50)
        self.node.create_subscription(PlanResult, '/te_planner/result', self.results.append, 50)
        self.pub = self.node.create_publisher(JointTrajectory, '/te_planner/waypoints', 50)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def __enter__(self):
        import time
        deadline = time.monotonic() + 20
        while self.pub.get_subscription_count() == 0 or \
                self.node.count_publishers('/te_planner/result') == 0:
            self.executor.spin_once(timeout_sec=0.1)
            assert time.monotonic() < deadline, 'the planner did not connect'
        time.sleep(0.5)
        return self

    def send(self, msg, timeout=30.0):
        """Publish msg and wait for its PlanResult; returns it."""
        import time
        before = len(self.results)
        self.pub.publish(msg)
        deadline = time.monotonic() + timeout
        while len(self.results) == before:
            self.executor.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline, 'no answer on ~/result'
        for _ in range(10):  # let a trajectory published just before the result arrive
            self.executor.spin_once(timeout_sec=0.02)
        return self.results[-1]

    def __exit__(self, *exc):
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.ctx)
