"""The start-up deadline counts from the last sign of progress (fake clock), the CPU shares
of a run and the keep-up verdict of the summary."""

import pytest

from headneck_bringup.proc_watch import CpuShares
from headneck_bringup.startup_watch import StartupWatch
from headneck_bringup.summary import EXIT_NOT_KEPT_UP, EXIT_OK, kept_up

pytestmark = pytest.mark.unit

NAMES = {'headneck_mpc': 'mpc', 'plant_node': 'plant'}


def test_progress_restarts_the_deadline():
    w = StartupWatch(timeout=10.0, started=0.0)
    w.node_status('headneck_mpc', 'preparing: building', 0.5)
    for t in range(2, 80, 2):      # a compile reporting every 2 s for 78 s
        w.node_status('headneck_mpc', f'preparing: compiling headneck_mpc_prepare: {t} s', t)
        assert not w.expired(t + 1.0)
    assert not w.expired(88.0)
    assert w.expired(88.5)         # 10 s after the last report
    line = w.failure('topic /trunk/accel: subscriber mpc (node headneck_mpc) not matched',
                     NAMES, 88.5)
    assert line.startswith('start-up timeout (no progress for 10 s): mpc (node headneck_mpc) '
                           'preparing: compiling headneck_mpc_prepare: 78 s')
    assert 'its last progress 10 s ago' in line and 'starting for 88 s' in line
    assert line.endswith('subscriber mpc (node headneck_mpc) not matched')


def test_a_ready_node_is_not_named_and_matching_is_progress():
    w = StartupWatch(timeout=5.0, started=0.0)
    w.node_status('plant_node', 'ready', 1.0)
    w.problems(9, 1.0)
    w.problems(9, 4.0)             # no change: no progress
    assert w.expired(6.5)
    w.problems(3, 6.0)             # three topics left: progress at 6 s
    assert not w.expired(10.0) and w.expired(11.5)
    assert w.failure('topic /x: no publisher', NAMES, 11.5) == \
        'start-up timeout (no progress for 5 s): topic /x: no publisher'


def test_cpu_shares_over_the_run():
    c = CpuShares(clk_tck=100)
    assert c.shares() == {}
    c.start(10.0, {'mpc': 1000, 'plant': 500})
    c.sample(20.0, {'mpc': 1400, 'plant': 800})
    c.sample(30.0, {'mpc': 1800})                     # the plant has exited: its last reading
    assert c.shares() == pytest.approx({'mpc': 40.0, 'plant': 15.0})
    assert c.seconds() == 20.0


def test_keep_up_verdict(capsys):
    assert kept_up({'deadline_misses': 12.0, 'tick': 12000.0}, 0.01) == EXIT_OK
    assert kept_up({}, 0.01) == EXIT_OK
    assert kept_up({'deadline_misses': 8790.0, 'tick': 12000.0}, 0.01) == EXIT_NOT_KEPT_UP
    out = capsys.readouterr().out
    assert 'DID NOT KEEP UP: deadline misses 8790 of 12000 ticks (73.25 % > 1 %)' in out
