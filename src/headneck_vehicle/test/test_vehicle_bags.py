"""vehicle import of rosbag2 bags (MCAP and sqlite3) with Imu and Odometry, as CARLA's ROS
bridge and Autoware name them: the same trunk as the drive's CSV."""

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from headneck_vehicle.cli import main
from headneck_vehicle.synthetic import device_csv
from perturbation_player.csv_source import load_csv

pytestmark = pytest.mark.unit

STORE = get_typestore(Stores.ROS2_JAZZY)
CARLA = {'imu': '/carla/ego_vehicle/imu', 'imu_frame': 'ego_vehicle/imu',
         'odom': '/carla/ego_vehicle/odometry', 'odom_frame': 'map',
         'child': 'ego_vehicle', 'orientation_covariance': 0.0}
AUTOWARE = {'imu': '/sensing/imu/imu_data', 'imu_frame': 'tamagawa/imu_link',
            'odom': '/localization/kinematic_state', 'odom_frame': 'map',
            'child': 'base_link', 'orientation_covariance': -1.0}
"""Topic names and frames of the two conventions; an Imu without orientation marks it with
orientation_covariance[0] = -1 (sensor_msgs/Imu), which the import does not use."""


def write_bag(path: Path, csv: Path, names: dict, storage=StoragePlugin.MCAP,
              t0: int = 1_700_000_000 * 10**9, extra_imu: bool = False) -> None:
    """The drive of ``csv`` (t,ax..wz,speed) as a bag: Imu + Odometry at the CSV's rate."""
    data = np.loadtxt(csv, delimiter=',', skiprows=1)
    T = STORE.types
    Header, Time = T['std_msgs/msg/Header'], T['builtin_interfaces/msg/Time']
    Vec, Quat = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Quaternion']
    Imu, Odom = T['sensor_msgs/msg/Imu'], T['nav_msgs/msg/Odometry']
    Pose, PoseCov = T['geometry_msgs/msg/Pose'], T['geometry_msgs/msg/PoseWithCovariance']
    Point = T['geometry_msgs/msg/Point']
    Twist, TwistCov = T['geometry_msgs/msg/Twist'], T['geometry_msgs/msg/TwistWithCovariance']
    cov = np.zeros(9)
    ocov = cov.copy()
    ocov[0] = names['orientation_covariance']
    with Writer(path, version=9, storage_plugin=storage) as w:
        ci = w.add_connection(names['imu'], Imu.__msgtype__, typestore=STORE)
        cx = (w.add_connection('/other/imu', Imu.__msgtype__, typestore=STORE)
              if extra_imu else None)
        co = w.add_connection(names['odom'], Odom.__msgtype__, typestore=STORE)
        for row in data:
            ns = t0 + int(round(row[0] * 1e9))
            stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            imu = Imu(header=Header(stamp=stamp, frame_id=names['imu_frame']),
                      orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                      orientation_covariance=ocov,
                      angular_velocity=Vec(x=row[4], y=row[5], z=row[6]),
                      angular_velocity_covariance=cov,
                      linear_acceleration=Vec(x=row[1], y=row[2], z=row[3]),
                      linear_acceleration_covariance=cov)
            raw = STORE.serialize_cdr(imu, Imu.__msgtype__)
            w.write(ci, ns, raw)
            if cx is not None:
                w.write(cx, ns, raw)
            odom = Odom(header=Header(stamp=stamp, frame_id=names['odom_frame']),
                        child_frame_id=names['child'],
                        pose=PoseCov(pose=Pose(position=Point(x=0.0, y=0.0, z=0.0),
                                               orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)),
                                     covariance=np.zeros(36)),
                        twist=TwistCov(twist=Twist(linear=Vec(x=row[7], y=0.0, z=0.0),
                                                   angular=Vec(x=0.0, y=0.0, z=0.0)),
                                       covariance=np.zeros(36)))
            w.write(co, ns, STORE.serialize_cdr(odom, Odom.__msgtype__))


@pytest.mark.parametrize('names, storage', [(CARLA, StoragePlugin.MCAP),
                                            (AUTOWARE, StoragePlugin.SQLITE3)])
def test_bag_and_csv_of_one_drive_give_the_same_trunk(tmp_path, names, storage):
    csv = tmp_path / 'drive.csv'
    device_csv(csv, 50.0, [3.0, -8.0, 95.0])
    bag = tmp_path / 'bag'
    write_bag(bag, csv, names, storage)
    a, b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    assert main(['import', str(csv), '-o', str(a)]) == 0
    assert main(['import', str(bag), '-o', str(b)]) == 0
    # stamps in integer ns: the times differ from the CSV's by < 1 ns
    np.testing.assert_allclose(load_csv(b).data, load_csv(a).data, atol=1e-6)


def test_bad_bags_exit_2_naming_the_topics(tmp_path, capsys):
    csv = tmp_path / 'drive.csv'
    device_csv(csv, 20.0, [0.0, 0.0, 0.0])
    two = tmp_path / 'two'
    write_bag(two, csv, AUTOWARE, extra_imu=True)
    out = tmp_path / 'o.csv'
    assert main(['import', str(two), '-o', str(out)]) == 2
    err = capsys.readouterr().err
    assert '2 sensor_msgs/msg/Imu topics (/other/imu, /sensing/imu/imu_data)' in err, err
    assert '--imu-topic' in err and not out.exists()
    assert main(['import', str(two), '-o', str(out), '--imu-topic', '/nope']) == 2
    assert '--imu-topic /nope: no sensor_msgs/msg/Imu topic' in capsys.readouterr().err
    assert main(['import', str(two), '-o', str(out), '--imu-topic', '/other/imu']) == 0
    out.unlink()
    assert main(['import', str(two), '-o', str(out), '--frame', 'frd']) == 2
    assert '--frame applies to CSV recordings' in capsys.readouterr().err
    none = tmp_path / 'none'
    with Writer(none, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/chatter', 'std_msgs/msg/Header', typestore=STORE)
        T = STORE.types
        stamp = T['builtin_interfaces/msg/Time'](sec=1, nanosec=0)
        hdr = T['std_msgs/msg/Header'](stamp=stamp, frame_id='x')
        w.write(c, 10**9, STORE.serialize_cdr(hdr, 'std_msgs/msg/Header'))
    assert main(['import', str(none), '-o', str(out)]) == 2
    assert 'no sensor_msgs/msg/Imu topic (topics: /chatter)' in capsys.readouterr().err
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag')
    assert main(['import', str(junk), '-o', str(out)]) == 2
    assert 'cannot read the bag' in capsys.readouterr().err
    assert not out.exists()
