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
        os.environ['TE_PLANNER_TEST_DOMAIN'] = str(random.Random(os.getpid()).randint(30, 90))
    os.environ['ROS_DOMAIN_ID'] = str(int(os.environ['TE_PLANNER_TEST_DOMAIN']) + offset)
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
