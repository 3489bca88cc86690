"""headneck_common.node's in-process real-time setup (memory lock switch): decisions
without rclpy spinning; the mlockall call itself runs in a child process."""

import resource
import subprocess
import sys

import pytest

from headneck_common.realtime import (
    CAP_IPC_LOCK, has_capability, memory_lock_refusal, MLOCKALL_ENV, realtime_setup)

STATUS = 'Name:\tpython\nCapPrm:\t0000000000000000\nCapEff:\t{eff}\nCapBnd:\t000001ffffffffff\n'


@pytest.mark.unit
def test_capability_from_the_status_text():
    assert has_capability(CAP_IPC_LOCK, STATUS.format(eff='0000000000004000'))
    assert not has_capability(CAP_IPC_LOCK, STATUS.format(eff='000001ffffffbfff'))
    assert not has_capability(CAP_IPC_LOCK, 'Name:\tx\n')


@pytest.mark.unit
def test_memory_lock_refused_with_a_finite_limit_and_no_capability():
    reason = memory_lock_refusal(8192 * 1024, capable=False)
    assert 'RLIMIT_MEMLOCK is 8192 KiB' in reason and 'CAP_IPC_LOCK' in reason
    assert memory_lock_refusal(8192 * 1024, capable=True) is None
    assert memory_lock_refusal(resource.RLIM_INFINITY, capable=False) is None


@pytest.mark.unit
def test_switch_off_does_nothing():
    assert realtime_setup({}) == () and realtime_setup({MLOCKALL_ENV: '0'}) == ()


@pytest.mark.process
def test_switch_on_locks_or_names_the_reason():
    """In a child: either VmLck becomes > 0 (locked) or one warning names why not."""
    code = (f'from headneck_common.node import realtime_setup; '
            f'w = realtime_setup({{"{MLOCKALL_ENV}": "1"}}); '
            f'lck = [l for l in open("/proc/self/status") if l.startswith("VmLck")][0]; '
            f'print(len(w), int(lck.split()[1]), *w)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    n, locked_kb, *reason = out.stdout.split(maxsplit=2)
    if n == '0':
        assert int(locked_kb) > 1024, out.stdout
    else:
        assert n == '1' and int(locked_kb) == 0 and 'memory not locked' in reason[0], out.stdout
