"""Report: PNGs and Markdown with VAFs."""

from headneck_lab.experiment import write_csv
from headneck_lab.linearized import LinearMpcController
from headneck_lab.report import main
from headneck_lab.simulator import simulate
from headneck_lab.synthetic import add_noise, Multisine
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body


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
