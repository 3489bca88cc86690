"""The ``ros2`` verbs of :mod:`headneck_bringup.ros2_verbs` over a fake install tree (pure:
nothing is run, every command line is checked as resolved)."""

from pathlib import Path
import time
from typing import Dict, List

import pytest

from headneck_bringup.ros2_verbs import (
    ament_prefixes, executables, packages, resolve, Result, USAGE)

pytestmark = pytest.mark.unit

NOW = time.struct_time((2026, 12, 17, 9, 5, 3, 3, 351, 0))
"""The local time naming a bag recorded without -o."""


def _install(root: Path, tree: Dict[str, List[str]]) -> Path:
    """A colcon-like prefix under ``root``: each package's ament index marker and its
    executables (mode 755) under lib/<pkg>."""
    index = root / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True, exist_ok=True)
    for pkg, exes in tree.items():
        (index / pkg).write_text('')
        for exe in exes:
            path = root / 'lib' / pkg / exe
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text('#!/bin/sh\n')
            path.chmod(0o755)
    return root


@pytest.fixture
def prefixes(tmp_path: Path) -> List[Path]:
    """Two prefixes: the workspace's isolated ones for headneck_bag and headneck_bringup, and
    an underlay with rclpy and a second headneck_bag (shadowed: the first prefix wins)."""
    bag = _install(tmp_path / 'install' / 'headneck_bag',
                   {'headneck_bag': ['bag', 'recorder_node', 'topic']})
    bringup = _install(tmp_path / 'install' / 'headneck_bringup',
                       {'headneck_bringup': ['launch_trial', 'ros2_verbs']})
    under = _install(tmp_path / 'venv', {'rclpy': [], 'headneck_bag': ['old_tool']})
    (bag / 'lib' / 'headneck_bag' / 'README').write_text('not executable\n')
    return [bag, bringup, under]


def _exe(prefixes: List[Path], pkg: str, exe: str) -> str:
    return str(next(p for p in prefixes if (p / 'lib' / pkg / exe).exists())
               / 'lib' / pkg / exe)


def test_ament_prefixes_in_order_empty_entries_skipped():
    assert ament_prefixes({'AMENT_PREFIX_PATH': '/a::/b:'}) == [Path('/a'), Path('/b')]
    assert ament_prefixes({}) == []


def test_run_finds_the_executable_and_passes_every_argument(prefixes):
    r = resolve(['run', 'headneck_bringup', 'launch_trial', '--help', '--mode', 'x'], prefixes)
    assert r.command == (_exe(prefixes, 'headneck_bringup', 'launch_trial'), '--help',
                         '--mode', 'x')
    r = resolve(['run', 'headneck_bag', 'recorder_node', '--ros-args', '-p', 'output:=b'],
                prefixes)
    assert r.command[1:] == ('--ros-args', '-p', 'output:=b')


def test_run_prefix_is_split_as_a_shell_would(prefixes):
    exe = _exe(prefixes, 'headneck_bag', 'topic')
    r = resolve(['run', '--prefix', "nice -n 5 'taskset' -c 0", 'headneck_bag', 'topic',
                 'list'], prefixes)
    assert r.command == ('nice', '-n', '5', 'taskset', '-c', '0', exe, 'list')
    assert resolve(['run', '--prefix=gdb --args', 'headneck_bag', 'topic'],
                   prefixes).command == ('gdb', '--args', exe)


def test_run_errors_are_ros2runs(prefixes):
    r = resolve(['run', 'no_such_pkg', 'x'], prefixes)
    assert (r.command, r.err, r.code) == ((), "Package 'no_such_pkg' not found\n", 1)
    r = resolve(['run', 'headneck_bag', 'nope'], prefixes)
    assert (r.command, r.err, r.code) == ((), 'No executable found\n', 1)
    r = resolve(['run', 'headneck_bag', 'README'], prefixes)     # not executable
    assert r.err == 'No executable found\n'
    r = resolve(['run', 'headneck_bag', 'old_tool'], prefixes)   # shadowed prefix
    assert r.err == 'No executable found\n'
    r = resolve(['run', 'headneck_bag'], prefixes)
    assert r.code == 2 and r.err.endswith(USAGE + '\n')


def test_run_with_two_executables_of_one_name_names_both(prefixes):
    twin = prefixes[0] / 'lib' / 'headneck_bag' / 'sub' / 'topic'
    twin.parent.mkdir()
    twin.write_text('#!/bin/sh\n')
    twin.chmod(0o755)
    hidden = prefixes[0] / 'lib' / 'headneck_bag' / '.hidden' / 'topic'
    hidden.parent.mkdir()
    hidden.write_text('#!/bin/sh\n')
    hidden.chmod(0o755)
    r = resolve(['run', 'headneck_bag', 'topic'], prefixes)
    assert r.code == 1 and r.err.startswith('Multiple executables found:\n- ')
    assert str(twin) in r.err and '.hidden' not in r.err


def test_topic_verbs_go_to_the_topic_executable(prefixes):
    exe = _exe(prefixes, 'headneck_bag', 'topic')
    for argv in (['list', '-t'], ['echo', '/headneck/joint_states', '--once'],
                 ['hz', '/trunk/accel', '--window', '100'], ['info', '/clock', '-v']):
        assert resolve(['topic', *argv], prefixes).command == (exe, *argv)
    for argv in (['topic'], ['topic', 'pub', '/x']):
        r = resolve(argv, prefixes)
        assert r.code == 2 and not r.command and len(r.err.splitlines()) == 2


def test_bag_info_and_play_flags_as_ros2bag(prefixes):
    exe = _exe(prefixes, 'headneck_bag', 'bag')
    assert resolve(['bag', 'info', 'runs/a'], prefixes).command == (exe, 'info', 'runs/a')
    r = resolve(['bag', 'play', 'runs/a', '-r', '2', '-l', '--topics', '/trunk/accel'],
                prefixes)
    assert r.command == (exe, 'play', 'runs/a', '--rate', '2', '--loop', '--topics',
                         '/trunk/accel')
    assert resolve(['bag', 'repair', 'runs/a'], prefixes).code == 2


def test_bag_record_starts_the_recorder_node(prefixes):
    exe = _exe(prefixes, 'headneck_bag', 'recorder_node')
    r = resolve(['bag', 'record', '-o', 'runs/mine', '/trunk/accel', 'headneck/joint_states'],
                prefixes)
    assert r.command == (exe, '--ros-args', '-p', 'output:=runs/mine',
                         '-p', "topics:=['/trunk/accel', '/headneck/joint_states']")
    r = resolve(['bag', 'record', '--output=o', '--topics', '/a', '/b', '--use-sim-time',
                 '--ros-args', '-p', 'compression:=lz4'], prefixes)
    assert r.command == (exe, '--ros-args', '-p', 'output:=o', '-p', "topics:=['/a', '/b']",
                         '-p', 'use_sim_time:=true', '-p', 'compression:=lz4')


def test_bag_record_all_and_the_default_name(prefixes, monkeypatch):
    exe = _exe(prefixes, 'headneck_bag', 'recorder_node')
    monkeypatch.setattr(time, 'localtime', lambda *a: NOW)
    r = resolve(['bag', 'record', '-a'], prefixes)
    assert r.command == (exe, '--ros-args', '-p', 'output:=rosbag2_2026_12_17-09_05_03')


@pytest.mark.parametrize('argv', [
    ['bag', 'record'],                          # neither topics nor -a
    ['bag', 'record', '-a', '/x'],              # both
    ['bag', 'record', '-o'],                    # -o without a directory
    ['bag', 'record', '-a', '--compression-mode', 'file'],   # not a recorder option
])
def test_bag_record_bad_command_lines_exit_2(prefixes, argv):
    r = resolve(argv, prefixes)
    assert r.code == 2 and not r.command and r.err.endswith(USAGE + '\n')


def test_pkg_list_and_executables_as_ros2pkg(prefixes):
    assert packages(prefixes) == ['headneck_bag', 'headneck_bringup', 'rclpy']
    assert resolve(['pkg', 'list'], prefixes).out == 'headneck_bag\nheadneck_bringup\nrclpy\n'
    r = resolve(['pkg', 'executables', 'headneck_bag'], prefixes)
    assert r == Result(out='headneck_bag bag\nheadneck_bag recorder_node\nheadneck_bag topic\n')
    r = resolve(['pkg', 'executables'], prefixes)
    assert r.out.splitlines() == ['headneck_bag bag', 'headneck_bag recorder_node',
                                  'headneck_bag topic', 'headneck_bringup launch_trial',
                                  'headneck_bringup ros2_verbs']
    r = resolve(['pkg', 'executables', '--full-path', 'headneck_bringup'], prefixes)
    assert r.out.splitlines()[0] == _exe(prefixes, 'headneck_bringup', 'launch_trial')
    r = resolve(['pkg', 'executables', 'nope'], prefixes)
    assert (r.err, r.code) == ('Package not found\n', 1)
    assert executables('nope', prefixes) is None


@pytest.mark.parametrize('argv', [[], ['launch', 'headneck_bringup', 'trial.launch.py'],
                                  ['node', 'list'], ['pkg'], ['pkg', 'create', 'x']])
def test_unknown_verbs_exit_2_with_the_usage_line(prefixes, argv):
    r = resolve(argv, prefixes)
    assert r.code == 2 and not r.command and r.err.splitlines()[-1] == USAGE


def test_help(prefixes):
    r = resolve(['--help'], prefixes)
    assert r.code == 0 and 'ros2 run' in r.out and 'ros2 bag' in r.out
    r = resolve(['run', '-h'], prefixes)
    assert r.code == 0 and r.out.startswith('usage: ros2 run')
