"""
Soak test: N requests (default 1000) to one node; prints the node's resident memory
every 100 requests, from /proc/<pid>/status. Run: .venv/bin/python bench/soak.py [N]
"""

import os
import random
import sys
import time

from te_planner.client import PlanClient, start_node, stop_node

CASES = [
    (['joint1', 'joint2'], [[0.0, 0.0], [1.0, 0.5], [1.5, 1.5]], 0.1, 'pmp'),
    (['joint1', 'joint2'], [[-1.0, -0.5], [1.2, 1.0]], 0.0, 'toppra'),
    (['joint1', 'joint2'], [[0.0, 0.0], [0.6, -0.4], [1.2, 0.3], [1.6, 1.2]], 0.05, 'pmp'),
    (['joint1', 'bogus'], [[0.0, 0.0], [1.0, 1.0]], 0.1, 'pmp'),      # a bad request
]


def rss_kib(pid):
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return -1


def main(n=1000):
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(30, 90)))
    proc = start_node([], stdout=open(os.devnull, 'w'), stderr=open(os.devnull, 'w'))
    t0 = time.monotonic()
    try:
        with PlanClient(wait=60) as c:
            print(f'{"requests":>8} {"node RSS [MiB]":>15} {"elapsed [s]":>12}')
            print(f'{0:8d} {rss_kib(proc.pid) / 1024:15.1f} {0.0:12.1f}')
            for i in range(1, n + 1):
                names, w, eps, method = CASES[i % len(CASES)]
                r = c.plan(names, w, eps, method)
                if r.success == (names[1] == 'bogus'):
                    raise SystemExit(f'request {i}: unexpected answer: {r.message}')
                if i % 100 == 0:
                    print(f'{i:8d} {rss_kib(proc.pid) / 1024:15.1f} '
                          f'{time.monotonic() - t0:12.1f}', flush=True)
    finally:
        stop_node(proc)


if __name__ == '__main__':
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
