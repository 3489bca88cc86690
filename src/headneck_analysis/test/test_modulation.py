"""The modulation table: feedback blocks, feedforward and closed-loop modes of fitted weights."""

import numpy as np
import pytest
from scipy import linalg

from headneck_analysis import modulation
from headneck_analysis.linearized import default_weights, LinearModel, lq_gain
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body

pytestmark = pytest.mark.unit


def test_modes_of_a_known_oscillator_and_a_real_pole():
    dt, fn, zeta, f_real = 0.005, 1.3, 0.25, 0.4
    wn = 2.0 * np.pi * fn
    a_c = np.zeros((3, 3))
    a_c[:2, :2] = [[0.0, 1.0], [-wn ** 2, -2.0 * zeta * wn]]
    a_c[2, 2] = -2.0 * np.pi * f_real
    got = modulation.modes(linalg.expm(a_c * dt), dt)
    assert len(got) == 2
    assert got[0] == pytest.approx((f_real, 1.0), rel=1e-9)
    assert got[1] == pytest.approx((fn, zeta), rel=1e-9)


def test_properties_are_the_gain_blocks():
    model = LinearModel(Dynamics(load_body(default_body_path())))
    w = default_weights()
    p = modulation.properties(model, w, 25)
    k, kb, _ = lq_gain(model, w, 25, model.u_gravity)
    np.testing.assert_array_equal(p.stiffness, k[np.ix_([0, 3], [0, 3])])
    np.testing.assert_array_equal(p.damping, k[np.ix_([0, 3], [6, 9])])
    np.testing.assert_array_equal(p.feedforward, -(kb @ model.cbd)[[0, 3], 0])
    assert p.modes and all(f > 0.0 and z > 0.0 for f, z in p.modes)
    lines = modulation.table_lines({'A': p, 'B': p})
    assert len(lines) == 2 + 10 + 3 and lines[2].startswith('| stiffness lower torque per lower')


@pytest.mark.parametrize('spec, message', [
    ('B8EC', 'expected NAME=FILE'), ('X=no_such_weights.yaml', 'no such'),
    ('T=mpc.yaml', 'without neuromuscular timing'),
])
def test_bad_fit_exits_2_with_one_line(tmp_path, capsys, spec, message):
    assert modulation.main(['--fit', spec, '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / 'o').exists()
