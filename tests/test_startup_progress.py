"""Start-up with a cold cache and a compiler slowed past the start-up deadline: the launcher
waits while the nodes report progress and fails, naming the node and what it was doing, once
the progress stops."""

from pathlib import Path
import subprocess
import sys
import time

import pytest

from headneck_common.testing import ros_test_env

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[1]
BUSY_S = 14
"""s the fake compiler works (a busy loop) before it hangs: past the deadline below."""
TIMEOUT_S = 5
"""s, the test stack's start-up deadline without progress."""


def test_the_deadline_counts_from_the_last_progress(tmp_path):
    stack = (ROOT / 'config' / 'stack.yaml').read_text()
    assert 'startup_timeout: 60.0' in stack and 'shutdown_timeout: 10.0' in stack
    stack = stack.replace('startup_timeout: 60.0', f'startup_timeout: {TIMEOUT_S}.0')
    stack = stack.replace('shutdown_timeout: 10.0', 'shutdown_timeout: 3.0')
    (tmp_path / 'stack.yaml').write_text(stack)
    (tmp_path / 'fastdds_profiles.xml').write_text(
        (ROOT / 'config' / 'fastdds_profiles.xml').read_text())
    cc = tmp_path / 'slow_cc'
    cc.write_text(f'#!/bin/sh\ntimeout {BUSY_S} sh -c "while :; do :; done"\nexec sleep 600\n')
    cc.chmod(0o755)
    env = ros_test_env({'HEADNECK_CACHE': str(tmp_path / 'cold-cache'), 'CC': str(cc)})
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, '-m', 'headneck_bringup.launcher', '--stack',
         str(tmp_path / 'stack.yaml'), '--no-progress', '--duration', '2', '--bag-dir',
         str(tmp_path / 'bag')], env=env, capture_output=True, text=True, timeout=180)
    took = time.monotonic() - start
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert took > BUSY_S, f'gave up after {took:.1f} s while the compiler worked:\n{out}'
    assert '[trial] mpc: preparing: compiling headneck_mpc_prepare (' in out, out
    failed = [ln for ln in out.splitlines() if ln.startswith('[trial] FAILED: start-up')]
    assert failed, out
    assert failed[0].startswith(f'[trial] FAILED: start-up timeout (no progress for '
                                f'{TIMEOUT_S} s): ')
    assert 'mpc (node headneck_mpc) preparing: compiling headneck_mpc_prepare' in failed[0]
    assert 'Traceback' not in out
