"""Trial CSV format, resampling and MCAP import."""

from pathlib import Path

import numpy as np
import pytest

from headneck_analysis.experiment import read_csv, read_mcap, resample, Trial, TrialFormatError, \
    write_csv
from headneck_common.conventions import HEAD_SIGNALS

pytestmark = pytest.mark.unit


def _trial(rate=200.0, n=400):
    t = np.arange(n) / rate
    d = np.zeros((n, 6))
    d[:, 0] = np.sin(2 * np.pi * 0.5 * t)
    sig = {k: (i + 1) * 0.01 * np.sin(2 * np.pi * 0.5 * t + i) for i, k in
           enumerate(HEAD_SIGNALS)}
    return Trial(t, d, sig, 'demo', 2.0, np.array([0.5]))


def test_csv_round_trip(tmp_path: Path):
    tr = _trial()
    back = read_csv(write_csv(tr, tmp_path / 'a.csv'))
    assert back.name == 'demo' and back.period == 2.0
    assert np.allclose(back.d, tr.d, atol=1e-8)
    for k in HEAD_SIGNALS:
        assert np.allclose(back.signals[k], tr.signals[k], atol=1e-9)


def test_csv_errors_name_line_and_column(tmp_path: Path):
    p = tmp_path / 'bad.csv'
    p.write_text('t [s],trunk_ax [m/s^2],x_rh [m],v_rh [m/s],pitch [deg],pitch_rate [rad/s]\n')
    with pytest.raises(TrialFormatError, match=r'bad.csv:1: column 5 .pitch. has unit'):
        read_csv(p)
    write_csv(_trial(), p)
    lines = p.read_text().splitlines()
    cells = lines[10].split(',')
    cells[2] = 'abc'
    lines[10] = ','.join(cells)
    p.write_text('\n'.join(lines) + '\n')
    with pytest.raises(TrialFormatError, match=r'bad.csv:11: column 3'):
        read_csv(p)


def test_non_uniform_sampling_rejected(tmp_path: Path):
    tr = _trial()
    tr.t = tr.t.copy()
    tr.t[200:] += 0.005  # a dropped sample
    with pytest.raises(TrialFormatError, match='not uniform'):
        read_csv(write_csv(tr, tmp_path / 'gap.csv'))


def test_resample_1000_to_200_hz():
    tr = _trial(rate=1000.0, n=4000)
    out = resample(tr, 200.0)
    assert out.rate == pytest.approx(200.0)
    ref = 0.01 * np.sin(2 * np.pi * 0.5 * out.t)
    mid = slice(50, -50)  # away from the FIR edge effects
    assert np.max(np.abs(out.signals['x_rh'][mid] - ref[mid])) < 1e-5  # 0.1 % of amplitude


def _msgdef(pkg_type: str) -> str:
    """ROS 2 message definition text of pkg_type with its nested types, as rosbag2 writes it
    into a bag's schema (the recorder's function, headneck_bag.bag)."""
    from headneck_bag.bag import message_definition
    return message_definition(pkg_type)


def test_read_mcap(tmp_path: Path):
    mcap_writer = pytest.importorskip('mcap_ros2.writer')
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.model import default_body_path, load_body
    dyn = Dynamics(load_body(default_body_path()))
    path = tmp_path / 'trial.mcap'
    n = 50
    with open(path, 'wb') as f:
        w = mcap_writer.Writer(f)
        sa = w.register_msgdef('geometry_msgs/AccelStamped', _msgdef('geometry_msgs/AccelStamped'))
        sp = w.register_msgdef('geometry_msgs/PoseStamped', _msgdef('geometry_msgs/PoseStamped'))
        st = w.register_msgdef('geometry_msgs/TwistStamped',
                               _msgdef('geometry_msgs/TwistStamped'))
        for k in range(n):
            ns = k * 5_000_000
            hdr = {'stamp': {'sec': ns // 10 ** 9, 'nanosec': ns % 10 ** 9}, 'frame_id': 'trunk'}
            pitch = 0.01 * k
            w.write_message('/trunk/accel', sa, {'header': hdr, 'accel': {
                'linear': {'x': 0.1 * k, 'y': 0.0, 'z': 0.0},
                'angular': {'x': 0.0, 'y': 0.0, 'z': 0.0}}}, log_time=ns)
            w.write_message('/headneck/head_pose', sp, {'header': hdr, 'pose': {
                'position': {'x': dyn.head_neutral[0] + 0.001 * k, 'y': 0.0, 'z': 0.2},
                'orientation': {'x': 0.0, 'y': np.sin(pitch / 2), 'z': 0.0,
                                'w': np.cos(pitch / 2)}}}, log_time=ns)
            w.write_message('/headneck/head_twist', st, {'header': hdr, 'twist': {
                'linear': {'x': 0.2, 'y': 0.0, 'z': 0.0},
                'angular': {'x': 0.0, 'y': 2.0, 'z': 0.0}}}, log_time=ns)
        w.finish()
    tr = read_mcap(path, dynamics=dyn)
    assert tr.t.size == n and tr.rate == pytest.approx(200.0)
    assert np.allclose(tr.d[:, 0], 0.1 * np.arange(n))
    assert np.allclose(tr.signals['x_rh'], 0.001 * np.arange(n), atol=1e-12)
    assert np.allclose(tr.signals['pitch'], 0.01 * np.arange(n), atol=1e-12)
    assert np.allclose(tr.signals['pitch_rate'], 2.0)  # no joint states: twist angular y
