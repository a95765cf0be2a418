"""
SIGTERM (what a process manager sends) and SIGINT stop the node, whatever it is doing
(issue #13). Every cycle starts the node as a user does, brings it into a state, sends one
signal to the process and requires exit code 0 within 5 s. States: idle after large plans
(the Panda from its URDF, 201 waypoints, 1 ms samples: thousands of 7-joint points per
answer), during a service plan, and during a topic plan with a newer path queued on
~/waypoints.

The hang of #13 is a race in rclpy's own SIGTERM handling: its signal thread wakes the
executor (it triggers the executor's signal guard condition) before it shuts the context
down. When the woken main thread preempts the signal thread on its CPU, the executor runs
its loop, finds the context still valid and waits again; the context goes invalid a moment
later with nothing left to wake the executor. How often that schedule comes up depends on
the machine and its load (3 stops in 8 where #13 was seen, none in 40 on an idle 2-CPU
machine). The idle cycles make it likely on purpose: just before the signal, rclpy's
signal thread is moved to the main thread's CPU at SCHED_IDLE priority
(`_crowd_signal_thread`), so the woken main thread preempts it, the schedule measured in
the stuck nodes. Without the fix in te_planner.node.main, most of those SIGTERM cycles hang.
The same schedule also lets the signal thread outlive the node's teardown (a crash at exit,
seen with SIGINT before the fix), which main() prevents by joining it first.
"""

import contextlib
import os
import signal
import subprocess
import time
import warnings

import pytest

from te_planner.client import PlanClient, path_msg, start_node, stop_node
from te_planner.examples import panda_sine_waypoints
from te_planner.model import RobotModel, example_robot_urdf

from ros_helpers import TopicProbe, isolate_ros

EXIT_WITHIN = 5.0      # s from the signal to the exit of the process
PANDA_URDF = example_robot_urdf('panda_description/urdf/panda.urdf')
_PANDA = RobotModel.from_urdf_file(PANDA_URDF)
NAMES = _PANDA.joint_names[:7]
WAYPOINTS = panda_sine_waypoints(_PANDA.subset(NAMES), 201).tolist()
LONG_PATH = panda_sine_waypoints(_PANDA.subset(NAMES), 400).tolist()   # pmp: about 0.7 s
IN_PLAN = 0.15         # s from a request to the signal (its plan is still running)
NODE_ARGS = ('-p', f'urdf_file:={PANDA_URDF}', '-p', 'sample_period:=0.001')


@pytest.fixture(scope='module', autouse=True)
def _isolated():
    isolate_ros()


def _crowd_signal_thread(pid):
    """
    Put rclpy's signal thread of process ``pid`` on the CPU of its main thread, at
    SCHED_IDLE priority. Returns False where that thread is not found (it is the one
    thread blocked on an address inside rclpy's extension module: the semaphore its
    signal handler posts).
    """
    try:
        with open(f'/proc/{pid}/maps') as f:
            maps = f.read().splitlines()
        ranges = []
        for i, line in enumerate(maps):
            if '_rclpy_pybind11' in line:
                ranges.append([int(x, 16) for x in line.split()[0].split('-')])
                after = maps[i + 1].split() if i + 1 < len(maps) else []
                if len(after) == 5:   # an anonymous mapping right after it: its .bss
                    lo, hi = (int(x, 16) for x in after[0].split('-'))
                    if lo == ranges[-1][1]:
                        ranges.append([lo, hi])
        blocked = []
        for tid in os.listdir(f'/proc/{pid}/task'):
            with open(f'/proc/{pid}/task/{tid}/syscall') as f:
                fields = f.read().split()
            if len(fields) > 1 and fields[1].startswith('0x') and \
                    any(lo <= int(fields[1], 16) < hi for lo, hi in ranges):
                blocked.append(int(tid))
        if len(blocked) != 1:
            return False
        cpu = min(os.sched_getaffinity(pid))
        os.sched_setaffinity(pid, {cpu})            # the main thread (its tid is the pid)
        os.sched_setaffinity(blocked[0], {cpu})
        os.sched_setscheduler(blocked[0], os.SCHED_IDLE, os.sched_param(0))
        return True
    except (OSError, AttributeError, ValueError):
        return False


@contextlib.contextmanager
def _idle_after_large_plans(proc):
    with PlanClient(wait=60) as c:
        for _ in range(2):
            r = c.plan(NAMES, WAYPOINTS, 0.0, 'toppra')
            assert r.success and len(r.trajectory.points) > 1000, r.message
    time.sleep(1.0)
    if not _crowd_signal_thread(proc.pid):
        warnings.warn("rclpy's signal thread of the node was not found: this cycle runs on "
                      "the machine's own schedule, which rarely shows the race of #13")
    yield


@contextlib.contextmanager
def _during_a_plan(proc):
    with PlanClient(wait=60) as c:
        with pytest.raises(TimeoutError):     # no answer yet: the plan runs at the signal
            c.plan(NAMES, LONG_PATH, 0.1, 'pmp', timeout=IN_PLAN)
        yield


@contextlib.contextmanager
def _topic_plan_queued(proc):
    with TopicProbe('signal_tester') as probe:
        t0 = time.monotonic()
        probe.pub.publish(path_msg(NAMES, LONG_PATH))          # planned
        _spin(probe, t0 + 0.05)
        probe.pub.publish(path_msg(NAMES, LONG_PATH[::-1]))    # waits behind it
        _spin(probe, t0 + IN_PLAN)
        assert not probe.results, 'the topic plan ended before the signal'
        yield


def _spin(probe, until):
    while time.monotonic() < until:
        probe.executor.spin_once(timeout_sec=0.02)


STATES = {'idle after large plans': _idle_after_large_plans, 'during a plan': _during_a_plan,
          'topic plan queued': _topic_plan_queued}


def _cycles(tmp_path, state, sig, n):
    """n start-state-signal cycles; returns the failures (text) and the exit times."""
    failures, times = [], []
    for k in range(n):
        log = tmp_path / f'{state.replace(" ", "_")}_{sig.name}_{k}.log'
        with open(log, 'w') as out:
            proc = start_node(NODE_ARGS, stdout=out, stderr=out)
        try:
            with STATES[state](proc):
                t0 = time.monotonic()
                os.kill(proc.pid, sig)       # the process, as a process manager does
                try:
                    code = proc.wait(timeout=EXIT_WITHIN)
                    times.append(time.monotonic() - t0)
                    if code != 0:
                        failures.append(f'cycle {k}: exit code {code}: {log.read_text()[-1500:]}')
                except subprocess.TimeoutExpired:
                    failures.append(f'cycle {k}: still running {EXIT_WITHIN} s after {sig.name}')
        finally:
            stop_node(proc, timeout=3.0)
    return failures, times


@pytest.mark.parametrize('state, sig, n', [
    ('idle after large plans', signal.SIGTERM, 5),
    ('idle after large plans', signal.SIGINT, 2),
    ('during a plan', signal.SIGTERM, 2),
    ('during a plan', signal.SIGINT, 1),
    ('topic plan queued', signal.SIGTERM, 2),
    ('topic plan queued', signal.SIGINT, 1),
], ids=lambda v: v.name if isinstance(v, signal.Signals) else str(v).replace(' ', '_'))
def test_a_signal_stops_the_node(tmp_path, state, sig, n):
    failures, times = _cycles(tmp_path, state, sig, n)
    assert not failures, f'{len(failures)} of {n} cycles failed ({state}, {sig.name}):\n' + \
        '\n'.join(failures)
    print(f'{state}, {sig.name}: exits after {", ".join(f"{t:.2f}" for t in times)} s')
