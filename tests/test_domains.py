"""The tests' own ROS domains: runs side by side on one machine never share one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def _run_holding(n: int) -> subprocess.Popen:
    """Another test run: a process that picks n domains with ros_env and keeps them."""
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import ros_helpers as h; "
            "h.HELD_DOMAINS = 200; "
            "print(' '.join(h.ros_env()['ROS_DOMAIN_ID'] for _ in range(int(sys.argv[2]))), "
            "flush=True); sys.stdin.read()")
    return subprocess.Popen([sys.executable, "-c", code, str(TESTS), str(n)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def test_test_runs_side_by_side_never_share_a_domain():
    """One run holds 90 of the 101 domains (this one holds a few too); a second run's four
    picks are among those left, where picks from the pid alone would all but surely meet."""
    runs = [_run_holding(90)]
    try:
        theirs = set(runs[0].stdout.readline().split())
        runs.append(_run_holding(4))
        ours = set(runs[1].stdout.readline().split())
        assert len(theirs) == 90 and len(ours) == 4
        assert not ours & theirs, (sorted(ours), sorted(theirs))
    finally:
        for run in runs:
            run.stdin.close()
            run.wait(timeout=10)
