"""
The demo (``scripts/demo``): Shiller's results on the built-in Table 1 arm.

Starts the node launch-free with its defaults (and 1 ms samples), sends the
example path through ``/te_planner/plan`` for several eps^2 and eps = 0, prints
a table, writes the paper's figures (phase plane, motion time against eps^2,
torques) and a simulated tracking experiment to a folder, and stops the node.

Everything shown is computed from the service's answers; the local core is
used only for what the service does not return (the maximum velocity curve,
and the arm's forward dynamics for the tracking simulation).
"""

import argparse
import json
import math
import os
import random
import sys
import time

import numpy as np

# The example path (joint space, rad). Figure 1 of the paper gives no numbers, so
# this is our choice: a bend through three waypoints along which, at small eps,
# the motion accelerates and brakes on joint 1's torque limit.
EXAMPLE_PATH = [[0.0, 0.0], [1.0, 0.5], [1.5, 1.5]]
JOINTS = ['joint1', 'joint2']
EPS2 = [1.0, 0.1, 0.01, 0.005, 0.001, 1e-4]
SAMPLE_PERIOD = 0.001
PAPER_EPS2 = 0.005       # the paper's UCLA experiment: +15 % time at eps^2 = 0.005
PAPER_INCREASE = 0.15


def _log(text):
    print(text, flush=True)


def _series(response):
    """Arrays t, q, qd, qdd, tau of a response's trajectory."""
    pts = response.trajectory.points
    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in pts])
    get = [np.array([getattr(p, f) for p in pts]) for f in
           ('positions', 'velocities', 'accelerations', 'effort')]
    return t, *get


def phase_plane(path, q, qd):
    """(s, sd) of sampled joint states on the path: nearest point of a dense table."""
    from scipy.spatial import cKDTree
    table_s = np.linspace(0.0, path.length, 20001)
    s = table_s[cKDTree(path(table_s)).query(np.asarray(q))[1]]
    sd = np.linalg.norm(qd, axis=1) / np.linalg.norm(path(s, 1), axis=1)
    return s, sd


def _plan(client, eps2, method='pmp'):
    t0 = time.monotonic()
    r = client.plan(JOINTS, EXAMPLE_PATH, math.sqrt(eps2), method)
    if not r.success:
        raise RuntimeError(f'plan at eps^2 = {eps2:g} failed: {r.message}')
    return r, time.monotonic() - t0


def _eps2_for_increase(client, t_opt, increase, lo=1e-5, hi=1e-2, iterations=12):
    """eps^2 whose motion time is (1 + increase) t_opt: bisection on log eps^2."""
    for _ in range(iterations):
        mid = math.sqrt(lo * hi)
        r, _ = _plan(client, mid)
        if r.motion_time / t_opt - 1 > increase:
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi)


def run(out_dir, verbose=True):
    """Run the demo; returns the summary dict that is also written to summary.json."""
    from .client import PlanClient, start_node, stop_node
    from .model import RobotModel
    from .path import JointPath
    from .path_dynamics import compute_path_dynamics
    from .tracking import TrackingSetup, simulate_tracking

    os.makedirs(out_dir, exist_ok=True)
    env = os.environ.copy()
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(random.randint(30, 90)))
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    log_path = os.path.join(out_dir, 'node.log')
    _log(f'starting the node (python -m te_planner, ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, '
         f'log {log_path}) ...')
    with open(log_path, 'w') as log:
        proc = start_node(['-p', f'sample_period:={SAMPLE_PERIOD}'], env=env, stdout=log,
                          stderr=log)
    rows, responses = [], {}
    try:
        with PlanClient(wait=60.0) as client:
            _log(f'example path through {len(EXAMPLE_PATH)} waypoints {EXAMPLE_PATH} (rad)')
            topp, dt = _plan(client, 0.0, 'toppra')
            responses[0.0] = topp
            rows.append((0.0, topp, dt))
            _log(f'  eps = 0 (TOPP-RA): t_f = {topp.motion_time:.4f} s, {dt * 1e3:.0f} ms')
            for eps2 in EPS2:
                r, dt = _plan(client, eps2)
                responses[eps2] = r
                rows.append((eps2, r, dt))
                _log(f'  eps^2 = {eps2:g}: t_f = {r.motion_time:.4f} s ({r.method}), '
                     f'{dt * 1e3:.0f} ms')
            _log('searching eps^2 with the paper\'s +15 % motion time ...')
            eps2_15 = _eps2_for_increase(client, topp.motion_time, PAPER_INCREASE)
            r15, _ = _plan(client, eps2_15)
            responses['paper'] = r15
            _log(f'  eps^2 = {eps2_15:.3g}: t_f = {r15.motion_time:.4f} s '
                 f'({100 * (r15.motion_time / topp.motion_time - 1):+.1f} %)')
    finally:
        code = stop_node(proc)
        _log(f'node stopped (exit code {code})')

    model = RobotModel.builtin()
    path = JointPath(EXAMPLE_PATH)
    t_opt = topp.motion_time
    summary = {'path': EXAMPLE_PATH, 'time_optimal_time': t_opt, 'rows': []}
    _log('')
    _log(f'{"eps^2":>8} {"t_f [s]":>9} {"energy":>10} {"cost":>9} {"t_f/t_opt":>9} '
         f'{"peak|tau1|":>10} {"peak|tau2|":>10} {"method":>7} {"plan [ms]":>9}')
    for eps2, r, dt in rows:
        _, _, _, _, tau = _series(r)
        peak = np.max(np.abs(tau), axis=0)
        label = '0 (TO)' if eps2 == 0 else f'{eps2:g}'
        _log(f'{label:>8} {r.motion_time:9.4f} {r.energy:10.2f} {r.cost:9.4f} '
             f'{r.motion_time / t_opt:9.3f} {peak[0]:10.2f} {peak[1]:10.2f} {r.method:>7} '
             f'{dt * 1e3:9.0f}')
        summary['rows'].append({'eps2': eps2, 'motion_time': r.motion_time, 'energy': r.energy,
                                'cost': r.cost, 'method': r.method, 'peak_torque': peak.tolist(),
                                'planning_time': r.planning_time, 'round_trip': dt})
    r5 = responses[PAPER_EPS2]
    inc = r5.motion_time / t_opt - 1
    _log(f'\nat eps^2 = {PAPER_EPS2}: t_f = {r5.motion_time:.3f} s against {t_opt:.3f} s '
         f'time-optimal, {100 * inc:+.0f} % (the paper\'s UCLA arm: 0.628 s against 0.547 s, '
         '+15 %; another arm, path and torque scale, so eps^2 means another trade-off)')
    summary['increase_at_0.005'] = inc
    summary['eps2_for_15_percent'] = eps2_15
    summary['motion_time_at_15_percent'] = r15.motion_time

    # ---- tracking experiment
    setup = TrackingSetup()
    refs = [('time-optimal', topp), (f'eps^2 = {eps2_15:.2g} (+15 %)', r15),
            (f'eps^2 = {PAPER_EPS2}', r5)]
    _log(f'\ntracking experiment (simulated): independent joint PD, no feed-forward, '
         f'PD bandwidth {setup.pd_bandwidth:g} Hz, critical damping, first-order actuator '
         f'{setup.actuator_bandwidth:g} Hz, torque saturation at the limits, RK4 at '
         f'{1 / setup.dt:g} Hz')
    tracks = {}
    for name, r in refs:
        t, q, qd, _, _ = _series(r)
        tracks[name] = simulate_tracking(model, t, q, qd, setup)
        tr = tracks[name]
        _log(f'  {name:>22}: peak tip error {tr.peak * 1e3:8.2f} mm, RMS {tr.rms * 1e3:8.2f} mm'
             f' during the motion; peak {tr.peak_after * 1e3:8.2f} mm in the '
             f'{setup.settle:g} s after')
    summary['tracking'] = {name: {'peak': tr.peak, 'rms': tr.rms, 'peak_after': tr.peak_after}
                           for name, tr in tracks.items()}
    sweep = []
    _log('\n  how it changes with the loop bandwidths and a torque margin (peak / RMS tip '
         'error during the motion, mm):')
    _log(f'  {"PD [Hz]":>8} {"act. [Hz]":>9} {"margin":>6}   ' +
         '   '.join(f'{name:>22}' for name, _ in refs))
    for pd_bw, act_bw, margin in [(10, 100, 1.0), (20, 30, 1.0), (20, 100, 1.0),
                                  (40, 300, 1.0), (20, 100, 1.5), (20, 100, 2.0)]:
        s = TrackingSetup(pd_bandwidth=pd_bw, actuator_bandwidth=act_bw, saturation=margin)
        cells, entry = [], {'pd_bandwidth': pd_bw, 'actuator_bandwidth': act_bw,
                            'saturation': margin}
        for name, r in refs:
            t, q, qd, _, _ = _series(r)
            tr = simulate_tracking(model, t, q, qd, s)
            cells.append(f'{tr.peak * 1e3:9.2f} / {tr.rms * 1e3:8.2f}')
            entry[name] = {'peak': tr.peak, 'rms': tr.rms}
        sweep.append(entry)
        _log(f'  {pd_bw:8g} {act_bw:9g} {margin:6g}   ' + '   '.join(f'{c:>22}' for c in cells))
    summary['tracking_sweep'] = sweep

    # ---- figures
    pd = compute_path_dynamics(model, path, path.grid(1000))
    files = _figures(out_dir, path, pd, rows, responses, refs, tracks, model, t_opt)
    summary['figures'] = files
    with open(os.path.join(out_dir, 'summary.json'), 'w') as f:
        json.dump(summary, f, indent=1)
    _log(f'\nfigures and summary.json written to {os.path.abspath(out_dir)}/')
    for name in files:
        _log(f'  {name}')
    return summary


def _figures(out_dir, path, pd, rows, responses, refs, tracks, model, t_opt):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    files = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, name), dpi=110)
        plt.close(fig)
        files.append(name)

    # 1. phase plane (paper Fig. 2)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    mvc = pd.max_velocity_curve()
    ax.plot(pd.s, mvc, 'k:', lw=1.2, label='maximum velocity curve (torque limits)')
    for eps2, r, _ in rows:
        t, q, qd, _, _ = _series(r)
        s, sd = phase_plane(path, q, qd)
        style = dict(color='k', lw=2.2) if eps2 == 0 else dict(lw=1.3)
        ax.plot(s, sd, label='time-optimal (TOPP-RA)' if eps2 == 0 else f'eps^2 = {eps2:g}',
                **style)
    top = np.max(phase_plane(path, *_series(rows[0][1])[1:3])[1])
    ax.set_ylim(0, 1.2 * max(top, np.min(mvc)))
    ax.set_xlabel('s (path length in joint space) [rad]')
    ax.set_ylabel('ds/dt [rad/s]')
    ax.set_title('Phase plane: time-energy optimal motions lie below the time-optimal one')
    ax.legend(fontsize=8)
    save(fig, 'fig1_phase_plane.png')

    # 2. motion time against eps^2 (paper Fig. 3)
    fig, ax = plt.subplots(figsize=(6, 4))
    e = [eps2 for eps2, _, _ in rows if eps2 > 0]
    tf = [r.motion_time for eps2, r, _ in rows if eps2 > 0]
    ax.semilogx(e, tf, 'o-', label='time-energy optimal (pmp)')
    ax.axhline(t_opt, color='k', ls='--', label=f'time-optimal {t_opt:.3f} s')
    ax.set_xlabel('eps^2')
    ax.set_ylabel('motion time t_f [s]')
    ax.set_title('Motion time against eps^2')
    ax.legend()
    save(fig, 'fig2_motion_time.png')

    # 3. torques (paper Figs. 8 and 9)
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for (name, r), color in zip([refs[0], refs[2]], ['k', 'C1']):
        t, _, _, _, tau = _series(r)
        for j, ax in enumerate(axes):
            ax.plot(t, tau[:, j], color=color, label=name)
    for j, ax in enumerate(axes):
        lim = model.torque_limits[j]
        ax.axhline(lim, color='r', ls=':', lw=1)
        ax.axhline(-lim, color='r', ls=':', lw=1, label='limit')
        ax.set_ylabel(f'tau_{j + 1} [N m]')
        ax.legend(fontsize=8, loc='upper right')
    axes[-1].set_xlabel('t [s]')
    axes[0].set_title('Joint torques: time-optimal (bang-bang) against time-energy optimal')
    save(fig, 'fig3_torques.png')

    # 4. tracking
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, tr in tracks.items():
        ax.semilogy(tr.t, np.maximum(tr.tip_error * 1e3, 1e-4), label=name)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('tip tracking error [mm]')
    ax.set_title('Simulated PD tracking without feed-forward (torque saturation at limits)')
    ax.legend(fontsize=8)
    save(fig, 'fig4_tracking.png')
    return files


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default='demo_output', help='folder for figures and summary')
    args = parser.parse_args(argv)
    try:
        run(args.out)
    except (RuntimeError, TimeoutError) as exc:
        print(f'demo failed: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
