"""The demo end to end (node, service, figures, tracking): its numbers must be consistent."""

import json
import os

import numpy as np
import pytest

from te_planner import demo
from te_planner.model import RobotModel

from ros_helpers import isolate_ros


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    isolate_ros(offset=2)
    out = tmp_path_factory.mktemp('demo')
    try:
        result = demo.run(str(out))
    finally:
        isolate_ros()
    with open(out / 'summary.json') as f:
        assert json.load(f) == json.loads(json.dumps(result))
    return result, out


def test_motion_time_is_monotone_and_above_time_optimal(summary):
    s, _ = summary
    rows = s['rows']
    assert rows[0]['eps2'] == 0 and rows[0]['method'] == 'toppra'
    te = [r for r in rows if r['eps2'] > 0]
    assert [r['eps2'] for r in te] == sorted([r['eps2'] for r in te], reverse=True)
    t = np.array([r['motion_time'] for r in te])
    assert np.all(np.diff(t) < 0) and np.all(t > s['time_optimal_time'])
    assert all(r['method'] == 'pmp' for r in te)
    e = np.array([r['energy'] for r in te])
    assert np.all(np.diff(e) > 0)     # less time, more energy
    for r in rows:
        assert r['cost'] == pytest.approx(r['motion_time'] + r['eps2'] * r['energy'])


def test_torques_within_limits(summary):
    s, _ = summary
    lim = RobotModel.builtin().torque_limits
    for r in s['rows']:
        assert np.all(np.array(r['peak_torque']) <= lim * (1 + 1e-6))
    # the time-optimal motion uses a limit fully; eps^2 = 1 stays far from them
    assert max(np.array(s['rows'][0]['peak_torque']) / lim) > 0.999
    assert max(np.array(s['rows'][1]['peak_torque']) / lim) < 0.1


def test_paper_comparisons_are_computed(summary):
    s, _ = summary
    at = {r['eps2']: r['motion_time'] for r in s['rows']}
    assert s['increase_at_0.005'] == pytest.approx(at[0.005] / at[0.0] - 1)
    # the eps^2 found for the paper's +15 % gives +15 %, between the eps^2 that bracket it
    assert s['motion_time_at_15_percent'] / at[0.0] - 1 == pytest.approx(0.15, abs=2e-3)
    assert 1e-4 < s['eps2_for_15_percent'] < 1e-3


def test_tracking_runs_and_reports_finite_errors(summary):
    s, _ = summary
    assert len(s['tracking']) == 3
    for name, tr in s['tracking'].items():
        assert np.isfinite([tr['peak'], tr['rms'], tr['peak_after']]).all()
        assert 0 < tr['rms'] <= tr['peak']
    assert len(s['tracking_sweep']) >= 4


def test_figures_are_pngs(summary):
    s, out = summary
    assert len(s['figures']) == 4
    for name in s['figures']:
        with open(os.path.join(out, name), 'rb') as f:
            assert f.read(8) == b'\x89PNG\r\n\x1a\n'
