"""Every installed tool and node over a small corpus of bad files: exit 2, one line on stderr
naming the file (and the field or line), no traceback, nothing written.

The corpus is built in a temporary directory: malformed YAML, YAML with a field of the wrong
type, an empty CSV, a CSV with the wrong columns, a CSV with NaN, a truncated MCAP (a real
bag written with headneck_bag.bag, cut in the middle, as a killed recorder leaves it) and a
directory that is not a bag. Each executable is the installed console script
(``install/<pkg>/lib/<pkg>/<exe>``, found through the ament index like ``ros2 run``).
"""

from pathlib import Path
import re
import subprocess
from typing import List, Sequence

from ament_index_python.packages import get_package_prefix
from builtin_interfaces.msg import Time
from geometry_msgs.msg import AccelStamped
import pytest
from rclpy.serialization import serialize_message

from headneck_bag import bag
from headneck_common.testing import ros_test_env

pytestmark = pytest.mark.process

TIMEOUT = 120  # s per run, our choice: a tool's start (imports, CasADi model) takes ~5 s
TRIAL_HEADER = 't [s],trunk_ax [m/s^2],x_rh [m],v_rh [m/s],pitch [rad],pitch_rate [rad/s]\n'
IMU_HEADER = 't,fx,fy,fz,wx,wy,wz\n'


def _trial_rows(n: int = 10) -> str:
    return ''.join(f'{0.005 * k:.3f},0.1,0.0,0.0,0.0,0.0\n' for k in range(n))


def _imu_rows(n: int = 10) -> str:
    return ''.join(f'{0.01 * k:.2f},0,0,9.81,0,0,0\n' for k in range(n))


def _write_bag(directory: Path, n: int = 400) -> Path:
    """A closed bag of n /trunk/accel messages (small chunks, so a cut keeps some)."""
    w = bag.BagWriter(directory, chunk_bytes=2048)
    ch = w.add_topic(bag.TopicInfo('/trunk/accel', 'geometry_msgs/msg/AccelStamped'))
    for k in range(n):
        msg = AccelStamped()
        msg.header.stamp = Time(sec=k // 200, nanosec=(k % 200) * 5_000_000)
        msg.accel.linear.x = 0.01 * k
        data = serialize_message(msg)
        w.write(ch, data, 1_000_000_000 + k * 5_000_000, bag.leading_stamp_ns(data))
    w.close()
    return directory


@pytest.fixture(scope='module')
def corpus(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp('corpus')
    (d / 'malformed.yaml').write_text('mpc:\n  w_q: [1, 2\n  w_qd: 3\n')
    (d / 'weights_type.yaml').write_text('mpc:\n  w_q: lots\n')
    (d / 'mpc_type.yaml').write_text('mpc:\n  horizon: many\n')
    (d / 'body_type.yaml').write_text('body: 5\n')
    (d / 'fit_type.yaml').write_text('fit:\n  popsize: many\n')
    (d / 'empty.csv').write_text('')
    (d / 'trial_columns.csv').write_text('t [s],foo [m]\n0,1\n0.005,2\n0.01,3\n')
    (d / 'trial_nan.csv').write_text(TRIAL_HEADER + _trial_rows(3)
                                     + '0.015,0.1,nan,0.0,0.0,0.0\n' + _trial_rows(0))
    (d / 'imu_columns.csv').write_text('t,fx,fy\n0,0,0\n0.01,0,0\n')
    (d / 'imu_nan.csv').write_text(IMU_HEADER + _imu_rows(2) + '0.02,0,0,nan,0,0,0\n')
    good = _write_bag(d / 'good_bag')
    cut = d / 'cut_bag'
    cut.mkdir()
    data = (good / 'good_bag_0.mcap').read_bytes()
    (cut / 'cut_bag_0.mcap').write_bytes(data[:len(data) // 2])   # no metadata.yaml: killed
    (d / 'not_a_bag').mkdir()
    (d / 'not_a_bag' / 'notes.txt').write_text('not a bag\n')
    (d / 'params_malformed.yaml').write_text('/**:\n  ros__parameters:\n    a: [1, 2\n')
    return d


def _exe(package: str, name: str) -> str:
    path = Path(get_package_prefix(package)) / 'lib' / package / name
    assert path.is_file(), f'{path}: not installed (build the workspace)'
    return str(path)


def _run(package: str, name: str, *args: object) -> subprocess.CompletedProcess:
    return subprocess.run([_exe(package, name), *map(str, args)], env=ros_test_env(),
                          capture_output=True, text=True, timeout=TIMEOUT)


def _assert_bad_input(r: subprocess.CompletedProcess, file: Path, needles: Sequence[str] = (),
                      pattern: str = '') -> None:
    """Exit 2, no traceback, one non-empty stderr line naming ``file`` and each needle."""
    err = r.stderr
    assert r.returncode == 2, (r.returncode, r.stdout, err)
    assert 'Traceback' not in err, err
    lines: List[str] = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert str(file) in lines[0], err
    for needle in needles:
        assert needle in lines[0], (needle, err)
    if pattern:
        assert re.search(pattern, lines[0]), (pattern, err)


# -- analysis tools ---------------------------------------------------------------------------

@pytest.mark.parametrize('option, name, needles', [
    ('--weights', 'malformed.yaml', ['not valid YAML']),
    ('--weights', 'weights_type.yaml', ['mpc.w_q']),
    ('--body', 'malformed.yaml', ['not valid YAML']),
    ('--body', 'body_type.yaml', ['body: expected a mapping']),
    ('--mpc-config', 'mpc_type.yaml', ['mpc.horizon']),
])
def test_simulate_bad_yaml(corpus, tmp_path, option, name, needles):
    out = tmp_path / 'run.csv'
    r = _run('headneck_analysis', 'simulate', '--profile', 'ap_0p3_2p0', '--duration', '0.1',
             option, corpus / name, '--out', out)
    pattern = r'malformed\.yaml:\d+: ' if name == 'malformed.yaml' else ''
    _assert_bad_input(r, corpus / name, needles, pattern)
    assert not out.exists()


@pytest.mark.parametrize('name, needles', [
    ('empty.csv', [':1: empty file']),
    ('trial_columns.csv', [':1: column 2', "'foo' is unknown"]),
    ('trial_nan.csv', [':5: column 3 (x_rh [m])', 'not finite']),
])
def test_simulate_report_fit_bad_trial_csv(corpus, tmp_path, name, needles):
    src = corpus / name
    out = tmp_path / 'out'
    _assert_bad_input(_run('headneck_analysis', 'simulate', '--trial', src, '--out',
                           out.with_suffix('.csv')), src, needles)
    _assert_bad_input(_run('headneck_analysis', 'report', '--experiment', src, '--model', src,
                           '--out', out), src, needles)
    _assert_bad_input(_run('headneck_analysis', 'fit', '--trials', src, '--out',
                           out.with_suffix('.yaml')), src, needles)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize('name, needles', [
    ('malformed.yaml', ['not valid YAML']),
    ('fit_type.yaml', ['fit.popsize']),
])
def test_fit_bad_config(corpus, tmp_path, name, needles):
    trial = corpus / 'trial_nan.csv'   # never read: the settings come first
    out = tmp_path / 'w.yaml'
    r = _run('headneck_analysis', 'fit', '--trials', trial, '--config', corpus / name,
             '--out', out)
    _assert_bad_input(r, corpus / name, needles)
    assert not out.exists()


@pytest.mark.parametrize('name, needles', [
    ('cut_bag', ['truncated', 'bag repair']),
    ('cut_bag/cut_bag_0.mcap', ['truncated', 'bag repair']),
    ('not_a_bag', ['not a bag']),
])
def test_report_and_sickness_bad_bag(corpus, tmp_path, name, needles):
    src = corpus / name
    _assert_bad_input(_run('headneck_analysis', 'report', '--bag', src, '--out', tmp_path / 'r'),
                      src, needles)
    _assert_bad_input(_run('headneck_analysis', 'sickness', '--bag', src, '--out', tmp_path / 's'),
                      src, needles)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize('name, needles', [
    ('empty.csv', [':1: empty file']),
    ('imu_columns.csv', [":1: missing column 'fz'"]),
    ('imu_nan.csv', [':4: column 4 (fz)', 'not finite']),
])
def test_sickness_bad_csv(corpus, tmp_path, name, needles):
    out = tmp_path / 'o.csv'
    r = _run('headneck_analysis', 'sickness', '--imu-csv', corpus / name, '--out', out)
    _assert_bad_input(r, corpus / name, needles)
    assert not out.exists()


@pytest.mark.parametrize('name, needles', [
    ('empty.csv', [':1: empty file']),
    ('imu_columns.csv', [':1: missing column(s) ax, ay, az']),
    ('imu_nan.csv', [':4: column 4 (fz)', 'not finite']),
    ('not_a_bag', ['cannot read']),
])
def test_vehicle_import_bad_recording(corpus, tmp_path, name, needles):
    out = tmp_path / 'trunk.csv'
    columns = 't=t,ax=fx,ay=fy,az=fz' if name == 'imu_nan.csv' else None
    r = _run('headneck_vehicle', 'vehicle', 'import', corpus / name, '-o', out,
             *(['--columns', columns] if columns else []))
    _assert_bad_input(r, corpus / name, needles)
    assert not out.parent.joinpath('trunk.json').exists() and not out.exists()


@pytest.mark.parametrize('command, name, needles', [
    ('info', 'cut_bag', ['metadata.yaml', 'bag repair']),
    ('info', 'not_a_bag', ['metadata.yaml']),
    ('repair', 'not_a_bag', ['no .mcap file']),
])
def test_bag_cli_bad_bag(corpus, command, name, needles):
    _assert_bad_input(_run('headneck_bag', 'bag', command, corpus / name), corpus / name,
                      needles)


def test_report_published_bad_weights(corpus, tmp_path):
    out = tmp_path / 'r'
    r = _run('headneck_analysis', 'report', '--published', 'happee2017_b8ec', '--weights',
             corpus / 'weights_type.yaml', '--out', out)
    _assert_bad_input(r, corpus / 'weights_type.yaml', ['mpc.w_q'])


# -- nodes: parameter files -------------------------------------------------------------------

LAB_NODES = ['recorder_node', 'sickness_node', 'live_view']
NODE_PACKAGE = {'recorder_node': 'headneck_bag', 'sickness_node': 'headneck_monitor',
                'live_view': 'headneck_monitor'}


@pytest.mark.parametrize('node', LAB_NODES)
def test_lab_node_malformed_params_file(corpus, node):
    src = corpus / 'params_malformed.yaml'
    r = _run(NODE_PACKAGE[node], node, '--ros-args', '--params-file', src)
    _assert_bad_input(r, src, ['not valid YAML'], r'params_malformed\.yaml:\d+: ')


@pytest.mark.parametrize('node, param', [
    ('recorder_node', 'compression: 5'),
    ('sickness_node', 'dt: fast'),
    ('live_view', 'queue: many'),
])
def test_lab_node_wrong_parameter_type(tmp_path, node, param):
    src = tmp_path / 'params.yaml'
    src.write_text(f'/**:\n  ros__parameters:\n    {param}\n')
    r = _run(NODE_PACKAGE[node], node, '--ros-args', '--params-file', src)
    _assert_bad_input(r, src, [param.split(':')[0]])


@pytest.mark.parametrize('node', LAB_NODES)
def test_lab_node_params_file_not_a_mapping(tmp_path, node):
    src = tmp_path / 'scalar.yaml'
    src.write_text('just a string\n')
    r = _run(NODE_PACKAGE[node], node, '--ros-args', '--params-file', src)
    _assert_bad_input(r, src, ['expected a mapping'])


# -- the stack's nodes, the sweep and the launcher --------------------------------------------

EXECUTABLE_PACKAGE = {'sweep': 'headneck_analysis', 'launch_trial': 'headneck_bringup'}


@pytest.mark.parametrize('package, node', [
    ('headneck_plant', 'plant_node'), ('headneck_mpc', 'mpc_node'),
    ('perturbation_player', 'player_node')])
def test_stack_node_malformed_params_file(corpus, package, node):
    src = corpus / 'params_malformed.yaml'
    r = _run(package, node, '--ros-args', '--params-file', src)
    _assert_bad_input(r, src, ['not valid YAML'])


@pytest.mark.parametrize('command', [['sweep', '{}', '--out', '{out}'],
                                     ['launch_trial', '--stack', '{}', '--bag-dir', '{out}']])
def test_sweep_and_launch_trial_malformed_yaml(corpus, tmp_path, command):
    src = corpus / 'malformed.yaml'
    args = [a.format(src, out=tmp_path / 'out') for a in command[1:]]
    r = _run(EXECUTABLE_PACKAGE[command[0]], command[0], *args)
    _assert_bad_input(r, src, ['not valid YAML'])
