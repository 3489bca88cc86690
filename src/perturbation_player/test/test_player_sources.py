"""File sources: CSV round trip and every bad-file case (message checked), and a rosbag2 MCAP
bag written with the rosbags writer, then loaded. No ROS runtime needed."""

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from perturbation_player.bag_source import load_bag
from perturbation_player.csv_source import load_csv, write_csv
from perturbation_player.profiles import ProfileError
from perturbation_player.signals import load_profile, load_source

pytestmark = pytest.mark.unit

DT = 0.005
HEADER = 't,ax,ay,az,alpha_x,alpha_y,alpha_z'


def _rows(n=5, dt=DT, t0=0.0):
    return [f'{t0 + k * dt:.6f},{0.1 * k},0,0,0,{-0.01 * k},0' for k in range(n)]


def _write(tmp_path: Path, name: str, lines) -> Path:
    path = tmp_path / name
    path.write_text('\n'.join(lines) + '\n')
    return path


def test_csv_round_trip_exact(tmp_path):
    p = load_profile('ap_0p3_1p2', n_periods=1)
    d = p.samples(DT)
    path = tmp_path / 'ap.csv'
    write_csv(path, d, 200.0)
    q = load_csv(path, rate=200.0)
    assert q.source == 'csv' and q.rate == pytest.approx(200.0)
    assert q.duration == pytest.approx(p.duration)
    np.testing.assert_array_equal(q.samples(DT), d)    # 17 significant digits: exact
    assert q.excited_frequencies.size == 0 and q.period is None


def test_csv_plain_header_offset_time_and_resampling(tmp_path):
    # Plain header (no units), time not starting at 0, 400 Hz data resampled to 200 Hz.
    t = 3.0 + np.arange(40) / 400.0
    a = np.sin(2 * np.pi * 2.0 * (t - 3.0))
    lines = [HEADER] + [f'{ti:.17g},{ai:.17g},0,0,0,0,0' for ti, ai in zip(t, a)]
    q = load_csv(_write(tmp_path, 'r.csv', lines))
    assert q.rate == pytest.approx(400.0, rel=1e-9)
    s = q.samples(DT)
    assert s.shape == (20, 6)     # duration 40 / 400 Hz = 0.1 s
    np.testing.assert_allclose(s[:, 0], a[::2], rtol=0, atol=1e-12)
    # Columns in another order are mapped by name.
    lines = ['ay,t,ax,az,alpha_x,alpha_y,alpha_z'] + [f'{k},{k * DT},7,0,0,0,0'
                                                      for k in range(4)]
    s = load_csv(_write(tmp_path, 'o.csv', lines)).samples(DT)
    np.testing.assert_array_equal(s[:, 1], [0, 1, 2, 3])
    np.testing.assert_array_equal(s[:, 0], 7.0)


BAD = {
    'missing_column': (['t,ax,ay,az,alpha_x,alpha_y'] + [r[:-2] for r in _rows()],
                       r'line 1: missing column\(s\) alpha_z'),
    'unknown_column': ([HEADER + ',gx'] + [r + ',0' for r in _rows()],
                       r"line 1: unknown column 'gx'"),
    'wrong_units': (['t [s],ax [g],ay [m/s^2],az,alpha_x,alpha_y,alpha_z'] + _rows(),
                    r"line 1: column 'ax': wrong unit 'g', expected m/s\^2"),
    'wrong_time_unit': (['t [ms],ax,ay,az,alpha_x,alpha_y,alpha_z'] + _rows(),
                        r"line 1: column 't': wrong unit 'ms', expected s"),
    'nan': ([HEADER] + _rows(3) + ['0.015000,nan,0,0,0,0,0'],
            r":5: column 2 \(ax\): 'nan' is not finite"),
    'not_a_number': ([HEADER] + _rows(2) + ['0.010000,0,zero,0,0,0,0'],
                     r":4: column 3 \(ay\): 'zero' is not a number"),
    'field_count': ([HEADER] + _rows(2) + ['0.010000,0,0'],
                    r':4: 3 fields, the header has 7'),
    'non_uniform': ([HEADER] + _rows(3) + ['0.025000,0,0,0,0,0,0'],
                    r'line 5: non-uniform sampling, step 0.015 s, expected 0.005 s'),
    'not_increasing': ([HEADER] + _rows(3) + ['0.005000,0,0,0,0,0,0'],
                       r'line 5: time 0.005 s does not increase'),
    'wrong_declared_rate': (['# rate: 100'] + [HEADER] + _rows(),
                            r'wrong rate 200 Hz, expected 100 Hz'),
    'bad_rate_comment': (['# rate: fast'] + [HEADER] + _rows(),
                         r"line 1: bad rate comment 'rate: fast' \(expected"),
    'empty': ([], r'empty file \(no header line\)'),
    'header_only': (['# just a comment', HEADER], r'no data rows after the header'),
    'one_row': ([HEADER] + _rows(1), r'need at least 2 samples'),
    # the bounds plant and MPC refuse above (|a| 50 m/s^2, |alpha| 100 rad/s^2): e.g. mm/s^2
    'implausible_linear': ([HEADER] + _rows(3) + ['0.015000,1e6,0,0,0,0,0'],
                           r'line 5: linear acceleration \|ax,ay,az\| 1e\+06 m/s\^2 > 50 '
                           r'm/s\^2'),
    'implausible_angular': ([HEADER] + _rows(2) + ['0.010000,0,0,0,90,0,-90'],
                            r'line 4: angular acceleration \|alpha_x,alpha_y,alpha_z\| 127.279 '
                            r'rad/s\^2 > 100 rad/s\^2'),
}


@pytest.mark.parametrize('case', sorted(BAD))
def test_bad_csv(tmp_path, case):
    lines, pattern = BAD[case]
    path = _write(tmp_path, f'{case}.csv', lines)
    with pytest.raises(ProfileError, match=pattern) as info:
        load_csv(path)
    assert str(path) in str(info.value)


def test_csv_as_a_spreadsheet_exports_it(tmp_path):
    # Excel's "CSV UTF-8": a byte-order mark, CRLF line ends, quoted header cells
    lines = ['"t [s]","ax","ay","az","alpha_x","alpha_y","alpha_z"'] + _rows()
    path = tmp_path / 'excel.csv'
    path.write_bytes(b'\xef\xbb\xbf' + '\r\n'.join(lines).encode() + b'\r\n')
    plain = load_csv(_write(tmp_path, 'plain.csv', [HEADER] + _rows()))
    q = load_csv(path)
    assert q.rate == pytest.approx(200.0)
    np.testing.assert_array_equal(q.data, plain.data)


def test_csv_expected_rate_and_missing_file(tmp_path):
    path = _write(tmp_path, 'r.csv', [HEADER] + _rows())
    assert load_csv(path, rate=200.0).rate == pytest.approx(200.0)
    with pytest.raises(ProfileError, match=r'r\.csv: t column: wrong rate 200 Hz, expected '
                                           r'1000 Hz'):
        load_csv(path, rate=1000.0)
    with pytest.raises(ProfileError, match='nope.csv: cannot read'):
        load_csv(tmp_path / 'nope.csv')
    with pytest.raises(ProfileError, match="source: 'tape'"):
        load_source('tape', path)


def _write_bag(path: Path, d: np.ndarray, stamps_ns, topic='/trunk/accel',
               frame='world') -> None:
    store = get_typestore(Stores.ROS2_JAZZY)
    Accel = store.types['geometry_msgs/msg/AccelStamped']
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    Vec = store.types['geometry_msgs/msg/Vector3']
    AccelT = store.types['geometry_msgs/msg/Accel']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(topic, Accel.__msgtype__, typestore=store)
        other = writer.add_connection('/other', 'std_msgs/msg/Header', typestore=store)
        for row, ns in zip(d, stamps_ns):
            sec, nsec = divmod(int(ns), 1_000_000_000)
            msg = Accel(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame),
                        accel=AccelT(linear=Vec(x=row[0], y=row[1], z=row[2]),
                                     angular=Vec(x=row[3], y=row[4], z=row[5])))
            writer.write(conn, int(ns), store.serialize_cdr(msg, Accel.__msgtype__))
            writer.write(other, int(ns), store.serialize_cdr(msg.header, 'std_msgs/msg/Header'))


def test_bag_round_trip(tmp_path):
    d = load_profile('lane_change').samples(DT)[:300]
    t0 = 1_700_000_000 * 1_000_000_000
    stamps = t0 + np.arange(len(d)) * 5_000_000
    bag = tmp_path / 'trial'
    _write_bag(bag, d, stamps)
    q = load_bag(bag, rate=200.0)
    assert q.source == 'bag' and q.duration == pytest.approx(1.5)
    np.testing.assert_array_equal(q.samples(DT), d)
    mcap_files = sorted(bag.glob('*.mcap'))
    assert len(mcap_files) == 1
    np.testing.assert_array_equal(load_source('bag', mcap_files[0]).samples(DT), d)


def test_bad_bags(tmp_path):
    d = np.zeros((20, 6))
    stamps = np.arange(20) * 5_000_000
    bag = tmp_path / 'b'
    _write_bag(bag, d, stamps)
    with pytest.raises(ProfileError, match='no messages on topic /trunk/accelx'):
        load_bag(bag, topic='/trunk/accelx')
    with pytest.raises(ProfileError, match='topic /other: type std_msgs/msg/Header, expected '
                                           'geometry_msgs/msg/AccelStamped'):
        load_bag(bag, topic='/other')
    with pytest.raises(ProfileError, match='wrong rate 200 Hz, expected 100 Hz'):
        load_bag(bag, rate=100.0)
    gap = tmp_path / 'gap'
    _write_bag(gap, d, np.concatenate([stamps[:10], stamps[11:] + 0]))
    with pytest.raises(ProfileError, match=r'message 10 \(by stamp\): non-uniform sampling'):
        load_bag(gap)
    nan = tmp_path / 'nan'
    bad = d.copy()
    bad[4, 2] = np.nan
    _write_bag(nan, bad, stamps)
    with pytest.raises(ProfileError, match='message 4: non-finite acceleration'):
        load_bag(nan)
    frame = tmp_path / 'frame'
    _write_bag(frame, d, stamps, frame='trunk')
    with pytest.raises(ProfileError, match="frame_id 'trunk', expected world"):
        load_bag(frame)
    big = tmp_path / 'big'
    bad = d.copy()
    bad[7, 0] = 9.81e3        # mm/s^2 written as m/s^2
    _write_bag(big, bad, stamps)
    with pytest.raises(ProfileError, match=r'topic /trunk/accel: message 7 \(by stamp\): '
                                           r'linear acceleration .* > 50 m/s\^2'):
        load_bag(big)
    with pytest.raises(ProfileError, match='missing: no such file or directory'):
        load_bag(tmp_path / 'missing')
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    with pytest.raises(ProfileError, match='junk.mcap: not an MCAP file'):
        load_bag(junk)
