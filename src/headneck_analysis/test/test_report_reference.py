"""The report's offline reference takes the MPC settings the trial recorded."""

from pathlib import Path

import pytest

from headneck_analysis.report_reference import recorded_mpc_settings

pytestmark = pytest.mark.unit


def _bag(path: Path, values) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    status = T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name='headneck_mpc: controller', message='ok', hardware_id='headneck_mpc',
        values=[T['diagnostic_msgs/msg/KeyValue'](key=k, value=v) for k, v in values])
    stamp = T['builtin_interfaces/msg/Time'](sec=1, nanosec=0)
    msg = T['diagnostic_msgs/msg/DiagnosticArray'](
        header=T['std_msgs/msg/Header'](stamp=stamp, frame_id=''), status=[status])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray',
                                typestore=store)
        w.write(conn, 10**9, store.serialize_cdr(msg, conn.msgtype))
    return path


def test_the_settings_file_of_the_mpc_diagnostics(tmp_path):
    settings = tmp_path / 'timed.yaml'
    settings.write_text('mpc: {}\n')
    bag = _bag(tmp_path / 'bag', [('status', 'ok'), ('settings_file', str(settings))])
    assert recorded_mpc_settings(bag) == settings
    assert recorded_mpc_settings(_bag(tmp_path / 'old', [('status', 'ok')])) is None
    gone = _bag(tmp_path / 'gone', [('settings_file', str(tmp_path / 'deleted.yaml'))])
    assert recorded_mpc_settings(gone) is None


def test_a_plant_timing_other_than_the_mpc_settings_is_named(tmp_path):
    from headneck_analysis.report_reference import bag_timing_mismatch, recorded_plant_timing
    timed = tmp_path / 'timed.yaml'
    timed.write_text('mpc: {}\ntiming: {motor_delay: 0.01, activation: 0.04}\n')
    plant = [('motor_delay_s', '0.0'), ('activation_s', '0.0'), ('deactivation_s', '0.0')]
    bag = _bag(tmp_path / 'bag', plant)
    assert recorded_plant_timing(bag) == {'motor_delay': 0.0, 'activation': 0.0,
                                          'deactivation': 0.0}
    text = bag_timing_mismatch(bag, timed)
    assert 'motor_delay 0 ms vs 10 ms' in text and 'activation 0 ms vs 40 ms' in text
    assert 'deactivation 0 ms vs 40 ms' in text      # the MPC's 0: its activation's 40 ms
    same = _bag(tmp_path / 'same', [('motor_delay_s', '0.01'), ('activation_s', '0.04'),
                                    ('deactivation_s', '0.0')])
    assert bag_timing_mismatch(same, timed) is None
    assert bag_timing_mismatch(_bag(tmp_path / 'old', [('status', 'ok')]), timed) is None


def test_deactivation_zero_is_the_activation_time_constant(tmp_path):
    from headneck_analysis.report_reference import timing_mismatch
    from headneck_plant.neuromuscular import NeuromuscularTiming
    plant = {'motor_delay': 0.01, 'activation': 0.04, 'deactivation': 0.0}
    assert timing_mismatch(plant, NeuromuscularTiming(0.005, 0.01, 0.04, 0.04)) is None
    assert 'deactivation 40 ms vs 60 ms' in timing_mismatch(
        plant, NeuromuscularTiming(0.005, 0.01, 0.04, 0.06))
    assert plant['deactivation'] == 0.0          # the caller's values are left as they were
