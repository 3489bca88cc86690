"""Offline simulator: tick protocol, result contents, limits, CLI."""

import numpy as np
import pytest

from headneck_plant.dynamics import Dynamics
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.model import default_body_path, load_body
from headneck_analysis.linear_loop import LinearMpcController
from headneck_analysis.simulator import main, simulate
from headneck_analysis.synthetic import Multisine

pytestmark = pytest.mark.unit


class Recorder:
    """A controller that records the protocol calls and returns a fixed torque."""

    def __init__(self):
        self.calls = []

    def make_step(self, x, d, d_preview=None):
        self.calls.append(('step', x.copy(), d.copy()))
        return np.zeros(6)

    def prepare(self):
        self.calls.append(('prepare',))

    def reset(self):
        self.calls.append(('reset',))


def test_tick_protocol_matches_manual_loop():
    dyn = Dynamics(load_body(default_body_path()))
    d = Multisine(2.0, periods=1, rms=0.2).samples(0.005)[:20]
    ctrl = Recorder()
    res = simulate(ctrl, dyn, d, x0=np.zeros(24))
    assert [c[0] for c in ctrl.calls[:3]] == ['reset', 'step', 'prepare']
    plant = PlantIntegrator(dyn, IntegratorSettings(0.005, 2))
    x = np.zeros(24)
    for k in range(20):
        assert np.array_equal(res.x[k], x)  # same objects, same order: bit-identical
        assert np.array_equal(ctrl.calls[1 + 2 * k][2], d[k])
        x = plant.step(x, np.zeros(6), d[k])
    assert res.completed and res.real_time_factor > 0


def test_stop_at_limits():
    dyn = Dynamics(load_body(default_body_path()))
    res = simulate(Recorder(), dyn, np.zeros((2000, 6)))  # no torque: the head falls
    assert not res.completed and res.stopped_at is not None
    assert np.isnan(res.signals['pitch'][-1])


def test_cli_writes_csv(tmp_path):
    from headneck_analysis.experiment import read_csv, write_csv
    from headneck_analysis.simulator import SimulationSettings
    dyn = Dynamics(load_body(default_body_path()))
    ms = Multisine(2.0, periods=1, rms=0.2)
    res = simulate(LinearMpcController(dyn), dyn, ms.samples(0.005)[:400],
                   SimulationSettings())
    src = write_csv(res.trial('in', ms.period, ms.excited_frequencies), tmp_path / 'in.csv')
    out = tmp_path / 'out.csv'
    assert main(['--trial', str(src), '--controller', 'linear', '--out', str(out)]) == 0
    back = read_csv(out)
    assert np.allclose(back.signals['pitch'], res.signals['pitch'], atol=1e-8)


def test_cli_weights_file_brings_its_timing(tmp_path, capsys):
    # simulate --weights FILE with a timing: section runs that timing (the linear controller,
    # which has none, refuses it with one line, exit 2)
    from headneck_common.resources import config_path
    timed = config_path('mpc.yaml', 'headneck_mpc')
    out = tmp_path / 'lin.csv'
    assert main(['--profile', 'ap_0p3_4p0', '--duration', '0.1', '--controller', 'linear',
                 '--weights', str(timed), '--out', str(out)]) == 2
    assert 'no neuromuscular timing' in capsys.readouterr().err and not out.exists()
