"""
colcon on the PyPI ROS (issue #12), as the README's recipe has a user do it: the repo and
te_planner_interfaces side by side in <ws>/src, ``colcon build`` with the venv's colcon and
AMENT_PREFIX_PATH naming the venv, then the INSTALLED node
(install/te_planner/lib/te_planner/te_planner, started in the environment of
install/setup.bash) plans a path through its service.

The workspace is a temporary directory: nothing is built into the repo tree. No
--symlink-install: the installed copy is what is tested (a module or data file that setup.py
or CMakeLists.txt does not install fails here, instead of being found in the source tree
through the symlinks), and colcon's ament_python build then runs ``setup.py install``, not
the ``setup.py develop`` that setuptools 80 changed.
"""

import contextlib
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from te_planner.client import PlanClient, stop_node

from ros_helpers import isolate_ros

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)   # scripts/test runs pytest with the venv's python
PY = f'python{sys.version_info.major}.{sys.version_info.minor}'
NODE = 'te_planner_colcon'   # a node name no other test uses
PERIOD = 0.0037              # a sample period only the node started here has


def user_env(**extra):
    """
    The environment of a user's shell with the venv activated: the test process's own,
    less what the venv's start-up (ros_wheels_bootstrapper) and other ROS set-ups added, and
    less NUMBA_CACHE_DIR (numba's cache beside the installed kernels is checked below).
    """
    env = os.environ.copy()
    for name in ('_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'LD_LIBRARY_PATH', 'PYTHONPATH',
                 'AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'COLCON_PREFIX_PATH',
                 'NUMBA_CACHE_DIR'):
        env.pop(name, None)
    env['VIRTUAL_ENV'] = str(VENV)
    env['PATH'] = f'{VENV / "bin"}{os.pathsep}{env.get("PATH", "")}'
    env.update(extra)
    return env


def _tail(path, lines=60):
    try:
        return '\n'.join(Path(path).read_text(errors='replace').splitlines()[-lines:])
    except OSError as exc:
        return f'({path}: {exc})'


def _entries():
    """Top-level entries of the repo and te_planner_interfaces (less tools' dot-caches)."""
    return [sorted(n for n in os.listdir(d) if not n.startswith('.'))
            for d in (REPO, REPO / 'te_planner_interfaces')]


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """<ws>/src with symlinks to the repo and te_planner_interfaces, built by colcon."""
    colcon = VENV / 'bin' / 'colcon'
    assert colcon.is_file(), f'{colcon} is missing: scripts/setup installs requirements-build.txt'
    ws = tmp_path_factory.mktemp('colcon_ws')
    (ws / 'src').mkdir()
    (ws / 'src' / 'te_planner').symlink_to(REPO, target_is_directory=True)
    (ws / 'src' / 'te_planner_interfaces').symlink_to(REPO / 'te_planner_interfaces',
                                                      target_is_directory=True)
    before = _entries()
    out = ws / 'colcon_build.out'
    start = time.monotonic()
    with open(out, 'w') as f:
        # COLCON_HOME: no defaults or mixins of the machine's user
        code = subprocess.run(
            [str(colcon), 'build'], cwd=ws, stdout=f, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, timeout=600,
            env=user_env(AMENT_PREFIX_PATH=str(VENV),
                         COLCON_HOME=str(ws / 'colcon_home'))).returncode
    took = time.monotonic() - start
    logs = '\n'.join(f'--- {p}\n{_tail(p)}'
                     for p in sorted((ws / 'log').glob('latest_build/*/stdout_stderr.log')))
    assert code == 0, f'colcon build exited {code} after {took:.0f} s:\n{_tail(out)}\n{logs}'
    assert 'Summary: 2 packages finished' in out.read_text(), _tail(out)
    # the build wrote nothing into the repo tree (egg-info, build/, install/, log/)
    assert _entries() == before
    return ws


def test_colcon_install_layout(workspace):
    install = workspace / 'install'
    exe = install / 'te_planner' / 'lib' / 'te_planner' / 'te_planner'
    assert exe.is_file() and os.access(exe, os.X_OK)
    # the console script runs the venv's python (ROS and the dependencies live there)
    assert exe.read_text().splitlines()[0].startswith(f'#!{VENV / "bin" / "python"}')
    assert (install / 'setup.bash').is_file()
    site = install / 'te_planner' / 'lib' / PY / 'site-packages' / 'te_planner'
    for module in ('node.py', 'client.py', 'pmp/__init__.py', 'pmp/kernel.py'):
        assert (site / module).is_file() and not (site / module).is_symlink(), module
    share = install / 'te_planner' / 'share'
    assert (share / 'te_planner' / 'package.xml').is_file()
    assert (share / 'te_planner' / 'config' / 'params.yaml').is_file()
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'te_planner').is_file()
    iface = install / 'te_planner_interfaces'
    assert (iface / 'share' / 'te_planner_interfaces' / 'srv' / 'PlanTrajectory.srv').is_file()
    assert list((iface / 'lib' / PY / 'site-packages' / 'te_planner_interfaces').glob(
        'te_planner_interfaces_s__rosidl_typesupport_c*.so'))


@contextlib.contextmanager
def installed_node(workspace):
    """
    The installed node, started through install/setup.bash, as a user starts it; stopped
    (SIGINT, its exit code checked) when the block ends, and on any failure.
    """
    isolate_ros()
    install = workspace / 'install'
    exe = install / 'te_planner' / 'lib' / 'te_planner' / 'te_planner'
    site = install / 'te_planner' / 'lib' / PY / 'site-packages' / 'te_planner'
    # numba's cache of the kernels is written beside the source they were compiled from: the
    # build writes none, the node (importing the installed te_planner.pmp) does
    assert not list((site / 'pmp').glob('__pycache__/*.nbi'))
    ros_log = workspace / 'ros_log'
    log = workspace / 'node.log'
    script = 'source "$1" && exec "$2" --ros-args "${@:3}"'
    cmd = ['bash', '-c', script, 'bash', str(install / 'setup.bash'), str(exe),
           '-r', f'__node:={NODE}', '-p', f'sample_period:={PERIOD}']
    with open(log, 'w') as out:
        proc = subprocess.Popen(cmd, cwd=workspace, env=user_env(ROS_LOG_DIR=str(ros_log)),
                                stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        # a fresh install has no numba cache: the first start compiles the kernels (~45 s)
        deadline = time.monotonic() + 180
        while f'[{NODE}]: ready' not in log.read_text():
            assert proc.poll() is None, f'the node exited {proc.returncode}:\n{_tail(log)}'
            assert time.monotonic() < deadline, f'the node did not start:\n{_tail(log)}'
            time.sleep(0.2)
        yield proc, log, ros_log, site
    except BaseException:
        stop_node(proc)
        raise
    code = stop_node(proc)
    assert code == 0, f'node exit code {code}:\n{_tail(log)}'


def test_installed_node_plans(workspace):
    install = workspace / 'install'
    w = [[0.0, 0.0], [1.0, 0.5], [1.5, 1.5]]
    with installed_node(workspace) as (proc, log, ros_log, site):
        with PlanClient(node_name=NODE, wait=60) as client:
            r = client.plan(['joint1', 'joint2'], w, epsilon=0.1)
        assert r.success, r.message
        assert r.method == 'pmp' and r.motion_time > 0
        pts = r.trajectory.points
        t = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in pts]
        assert len(t) > 10 and t[1] == pytest.approx(PERIOD, abs=1e-9)   # our node's parameter
        assert list(pts[0].positions) == pytest.approx(w[0])
        assert list(pts[-1].positions) == pytest.approx(w[-1])
        assert proc.poll() is None

        # The process started here runs the installed script and the installed code, not the
        # repo's (the venv also holds te_planner, editable, and te_planner_interfaces, from
        # scripts/setup): bash's exec and the venv's re-exec at start-up keep the pid.
        argv = Path(f'/proc/{proc.pid}/cmdline').read_bytes().split(b'\0')
        assert str(install / 'te_planner' / 'lib' / 'te_planner' / 'te_planner').encode() in argv
        assert list((site / 'pmp' / '__pycache__').glob('kernel.*.nbi'))   # numba's cache
        # the Python extension modules of te_planner_interfaces are the workspace's (found
        # through PYTHONPATH). Not checked: which copy of its C libraries (lib*.so, no RPATH)
        # they load: the venv's start-up (ros_wheels_bootstrapper) rebuilds LD_LIBRARY_PATH
        # through a set, in an order that changes from run to run, so the venv's copy from
        # scripts/setup (same source, same build) comes first in about half the runs.
        maps = Path(f'/proc/{proc.pid}/maps').read_text()
        ext = sorted({line.split()[-1] for line in maps.splitlines()
                      if '/site-packages/te_planner_interfaces/' in line.split()[-1]})
        assert ext, 'no te_planner_interfaces extension module is mapped'
        outside = [p for p in ext if not p.startswith(str(install / 'te_planner_interfaces'))]
        assert not outside, outside

    # ... and it is the one that answered: its ROS log file, named after its pid (written out
    # when it stops), records the plan under NODE
    assert f'[{NODE}]: plan ok' in log.read_text()
    files = [p for p in ros_log.glob('*.log') if re.search(rf'_{proc.pid}_\d+\.log$', p.name)]
    assert len(files) == 1, (proc.pid, sorted(os.listdir(ros_log)))
    assert f'[{NODE}]: plan ok' in files[0].read_text(), files[0].read_text()
