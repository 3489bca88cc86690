"""``ros2`` through scripts/shim/ros2 (what scripts/env.sh puts on PATH without ros2cli): the
shim runs headneck_bringup's ``ros2_verbs``, which finds the installed executables."""

import os
from pathlib import Path
import subprocess

import pytest

pytestmark = pytest.mark.process

SHIM = Path(__file__).resolve().parents[1] / 'scripts' / 'shim' / 'ros2'
TIMEOUT = 60.0
"""s, per command (a Python start-up and an argparse help)."""


def _ros2(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(SHIM), *args], capture_output=True, text=True, timeout=TIMEOUT,
                          env=dict(os.environ))


def test_ros2_run_launch_trial_help():
    r = _ros2('run', 'headneck_bringup', 'launch_trial', '--help')
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith('usage: launch_trial') and '--mode' in r.stdout


def test_ros2_pkg_executables_headneck_bag():
    r = _ros2('pkg', 'executables', 'headneck_bag')
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ['headneck_bag bag', 'headneck_bag recorder_node',
                                     'headneck_bag topic']


def test_ros2_unknown_package_and_verb():
    r = _ros2('run', 'no_such_package', 'x')
    assert (r.returncode, r.stderr) == (1, "Package 'no_such_package' not found\n")
    r = _ros2('launch', 'headneck_bringup', 'trial.launch.py')
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 2
