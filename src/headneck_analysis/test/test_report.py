"""Report: PNGs and Markdown with VAFs."""

import pytest

from headneck_analysis.experiment import write_csv
from headneck_analysis.linear_loop import LinearMpcController
from headneck_analysis.report import EXIT_NOT_KEPT_UP, main
from headneck_analysis.simulator import simulate
from headneck_analysis.synthetic import add_noise, Multisine
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body

pytestmark = pytest.mark.unit


def test_report_cli(tmp_path):
    dyn = Dynamics(load_body(default_body_path()))
    ms = Multisine(4.0, periods=2, rms=0.5)
    mod = simulate(LinearMpcController(dyn), dyn, ms.samples(0.005)).trial(
        'model', ms.period, ms.excited_frequencies)
    exp = add_noise(mod, 20.0, 1)
    pe, pm = write_csv(exp, tmp_path / 'exp.csv'), write_csv(mod, tmp_path / 'mod.csv')
    assert main(['--experiment', str(pe), '--model', str(pm), '--label', 'bw4',
                 '--out', str(tmp_path / 'rep')]) == 0
    md = (tmp_path / 'rep' / 'report.md').read_text()
    assert '| bw4 |' in md
    for name in ('bw4_x.png', 'bw4_pitch.png'):
        assert (tmp_path / 'rep' / name).stat().st_size > 10000


PROFILE_YAML = '''name: short_ap
description: test profile (ours), AP multisine 0.5-4 Hz, 4 s period, 3 periods
components:
  - type: multisine
    channel: ax
    f_min: 0.5
    f_max: 4.0
    period: 4.0
    n_periods: 3
    fade: 1.0
    rms: 0.5
'''


def _msgdef(pkg_type: str) -> str:
    """ROS 2 message definition text of pkg_type with its nested types, as rosbag2 writes it
    into a bag's schema (the recorder's function, headneck_bag.bag)."""
    from headneck_bag.bag import message_definition
    return message_definition(pkg_type)


def _write_bag(path, res, dyn):
    """An MCAP of a run as the plant/player publish it (accel, head pose/twist, joints)."""
    import numpy as np
    from mcap_ros2.writer import Writer
    head = dyn.head.map(res.x.shape[0])(res.x.T)
    names = dyn.head.name_out()
    pos, quat = np.asarray(head[names.index('pos')]), np.asarray(head[names.index('quat')])
    vel, om = np.asarray(head[names.index('vel')]), np.asarray(head[names.index('omega_rel')])
    with open(path, 'wb') as f:
        w = Writer(f)
        sa = w.register_msgdef('geometry_msgs/AccelStamped', _msgdef('geometry_msgs/AccelStamped'))
        sp = w.register_msgdef('geometry_msgs/PoseStamped', _msgdef('geometry_msgs/PoseStamped'))
        st = w.register_msgdef('geometry_msgs/TwistStamped',
                               _msgdef('geometry_msgs/TwistStamped'))
        for k in range(res.x.shape[0]):
            ns = k * 5_000_000
            hdr = {'stamp': {'sec': ns // 10 ** 9, 'nanosec': ns % 10 ** 9}, 'frame_id': 'trunk'}
            d = res.d[k]
            w.write_message('/trunk/accel', sa, {'header': hdr, 'accel': {
                'linear': dict(zip('xyz', map(float, d[:3]))),
                'angular': dict(zip('xyz', map(float, d[3:])))}}, log_time=ns)
            w.write_message('/headneck/head_pose', sp, {'header': hdr, 'pose': {
                'position': dict(zip('xyz', map(float, pos[:, k]))),
                'orientation': dict(zip('xyzw', map(float, quat[:, k])))}}, log_time=ns)
            w.write_message('/headneck/head_twist', st, {'header': hdr, 'twist': {
                'linear': dict(zip('xyz', map(float, vel[:, k]))),
                'angular': dict(zip('xyz', map(float, om[:, k])))}}, log_time=ns)
        w.finish()


def test_report_from_a_bag_against_the_offline_simulation(tmp_path):
    # A bag of the offline RTI run itself: the report's default reference (the offline
    # simulation of the recorded perturbation) must reproduce it: VAF 100 % to round-off
    # (> 99.9999 %: the bag stores float64, pitch goes through a quaternion).
    import pytest
    pytest.importorskip('mcap_ros2.writer')
    from perturbation_player.signals import load_profile
    from headneck_analysis.simulator import make_controller
    prof_path = tmp_path / 'short_ap.yaml'
    prof_path.write_text(PROFILE_YAML)
    dyn = Dynamics(load_body(default_body_path()))
    d = load_profile(prof_path).samples(0.005)
    res = simulate(make_controller('rti', dyn), dyn, d)
    bag = tmp_path / 'bag'
    bag.mkdir()
    _write_bag(bag / 'bag_0.mcap', res, dyn)
    out = tmp_path / 'rep'
    assert main(['--bag', str(bag), '--profile', str(prof_path), '--out', str(out)]) == 0
    md = (out / 'report.md').read_text()
    assert 'offline simulation' in md and 'short_ap' in md
    row = [ln for ln in md.splitlines() if ln.startswith('| short_ap |')][0]
    vafs = [float(c) for c in row.strip('|').split('|')[1:5]]
    assert min(vafs) >= 99.9, row     # printed with one decimal: 100.0
    for name in ('short_ap_x.png', 'short_ap_pitch.png'):
        assert (out / name).stat().st_size > 10000
    # no profile given and none installed matches: a clear error, exit code 2
    assert main(['--bag', str(bag), '--out', str(tmp_path / 'rep2')]) == 2


def test_report_reference_runs_the_trials_mpc_settings(tmp_path):
    # A bag of an offline run with the paper's weights (config/mpc_paper.yaml): with
    # --mpc-config the reference is that run (VAF 100 %), without it the default weights'
    # (another response: the figure would mislead).
    import pytest
    pytest.importorskip('mcap_ros2.writer')
    from headneck_common.resources import config_path
    from perturbation_player.signals import load_profile
    from headneck_analysis.simulator import make_controller
    prof_path = tmp_path / 'short_ap.yaml'
    prof_path.write_text(PROFILE_YAML)
    paper = config_path('mpc_paper.yaml', 'headneck_mpc')
    dyn = Dynamics(load_body(default_body_path()))
    d = load_profile(prof_path).samples(0.005)
    res = simulate(make_controller('rti', dyn, mpc_config=paper), dyn, d)
    bag = tmp_path / 'bag'
    bag.mkdir()
    _write_bag(bag / 'bag_0.mcap', res, dyn)

    def pitch_vaf(*extra: str, code: int = 0) -> float:
        out = tmp_path / f'rep{len(extra)}'
        assert main(['--bag', str(bag), '--profile', str(prof_path), '--out', str(out),
                     *extra]) == code
        md = (out / 'report.md').read_text()
        assert ('**Did not keep up**' in md) == (code == EXIT_NOT_KEPT_UP)
        row = [ln for ln in md.splitlines() if ln.startswith('| short_ap |')][0]
        return float(row.strip('|').split('|')[3])

    assert pitch_vaf('--mpc-config', str(paper)) >= 99.9
    assert pitch_vaf(code=EXIT_NOT_KEPT_UP) < 90.0   # the default settings: flagged, exit 3


def test_match_profile_finds_the_installed_profile_and_its_offset():
    import numpy as np
    from perturbation_player.signals import load_profile
    from headneck_analysis.report import match_profile
    ps = load_profile('ap_0p3_4p0').samples(0.005)[:3000]
    d = np.vstack([np.zeros((37, 6)), ps])   # a zero pre-roll of 37 ticks, then the profile
    prof, offset = match_profile(d, 0.005)
    assert prof.name == 'ap_0p3_4p0' and offset == 37
