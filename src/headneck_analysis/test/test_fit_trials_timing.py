"""fit --trials with the neuromuscular timing: recovered from trials of a timed loop."""

import numpy as np
import pytest

from headneck_analysis.experiment import Trial
from headneck_analysis.fitting import fit, FitConfigError, FitSettings, TIMING_PARAMETERS
from headneck_analysis.linearized import LinearModel, MpcWeights
from headneck_analysis.synthetic import add_noise, Multisine
from headneck_analysis.timed_loop import timed_closed_loop
from headneck_common.conventions import HEAD_SIGNALS
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_plant.neuromuscular import NeuromuscularTiming

pytestmark = pytest.mark.unit

TRUTH = {'q_lower_pitch': 2e4, 'q_upper_pitch': 9.5e4, 'qd_lower_pitch': 3e3,
         'qd_upper_pitch': 1e4, 'tau_lower_pitch': 1e2, 'tau_upper_pitch': 2e2}
"""Synthetic subject (ours): the fixed q_upper_pitch at its paper value, the others 0.3-1.5
decades from the paper's."""
TIMING = NeuromuscularTiming(sensory_delay=0.01, motor_delay=0.01, activation=0.02)
"""Its timing (ours, inside the fit's box): 20 ms total delay, 20 ms activation."""


@pytest.fixture(scope='module')
def setup():
    model = LinearModel(Dynamics(load_body(default_body_path())))
    cl = timed_closed_loop(model, MpcWeights.from_dict(TRUTH), 25, TIMING)
    idx = cl.reachable([0])        # the AP loop (roll and yaw are not excited)
    assert np.max(np.abs(np.linalg.eigvals(cl.a[np.ix_(idx, idx)]))) < 1.0
    trials = []
    for i, f in enumerate((2.0, 8.0)):
        ms = Multisine(f, periods=2, rms=0.5, name=f'bw{f}')
        d = ms.samples(model.dt)
        y = cl.simulate_fast(d, outputs=range(len(HEAD_SIGNALS)))
        t = Trial(np.arange(d.shape[0]) * model.dt, d,
                  {k: y[:, j] for j, k in enumerate(HEAD_SIGNALS)}, ms.name, ms.period,
                  ms.excited_frequencies)
        trials.append(add_noise(t, 30.0, 10 + i))
    return model, trials


@pytest.mark.timeout(300)
def test_timing_fit_recovers_the_delay_and_the_activation(setup):
    # Measured (seeded GA and noise): total delay 20 ms, activation 22.2 ms, VAF 99.8 %, in
    # ~22 s. Delay and activation trade against each other: a GA of 6 x 20 generations ends at
    # 25 ms / 10 ms (cost 1.29e-4 against 1.12e-4 at the truth), so the GA here is the
    # default's size, 8 x 40.
    model, trials = setup
    settings = FitSettings(popsize=8, maxiter=40, minimax_maxiter=10, workers=2,
                           confirm=False, timing=True)
    res = fit(trials, settings, model=model, progress=False)
    assert res.parameters[-2:] == TIMING_PARAMETERS
    assert res.timing['sensory_delay'] + res.timing['motor_delay'] == pytest.approx(0.020)
    assert abs(res.timing['activation'] - TIMING.activation) < 0.005
    for name, v in res.vaf_linear.items():
        assert v['pitch'] >= 95.0 and v['x_rh'] >= 95.0, (name, v)
    assert 'activation' not in res.summary()['weights']


def test_timing_fit_settings_are_checked(setup, tmp_path):
    model, trials = setup
    with pytest.raises(FitConfigError, match='controller'):
        FitSettings(timing=True, controller='linear')
    with pytest.raises(FitConfigError, match='fit.timing: true or false'):
        FitSettings(timing='yes')
    timed = tmp_path / 'timed.yaml'
    timed.write_text('mpc: {horizon: 25}\ntiming: {activation: 0.02}\n')
    with pytest.raises(FitConfigError, match='timing: section'):
        fit(trials, FitSettings(confirm=False), model=model, mpc_config=timed, progress=False)


def test_fit_command_writes_the_timing_the_mpc_loads(setup, tmp_path, capsys):
    # `fit --trials ... --timing`: the output carries a timing: section the MPC runs with
    from headneck_analysis.experiment import write_csv
    from headneck_analysis.fit_cli import main
    from headneck_mpc.settings import load_mpc_settings
    import yaml
    _, trials = setup
    csv = write_csv(trials[0], tmp_path / 'bw.csv')
    cfg = tmp_path / 'fit.yaml'
    cfg.write_text(yaml.safe_dump({'fit': {
        'popsize': 2, 'maxiter': 1, 'minimax_maxiter': 1, 'workers': 1}}), encoding='utf-8')
    out = tmp_path / 'w.yaml'
    assert main(['--trials', str(csv), '--config', str(cfg), '--out', str(out), '--quiet',
                 '--timing', '--no-confirm']) == 0
    written = yaml.safe_load(out.read_text(encoding='utf-8'))['timing']
    timing = load_mpc_settings(out).timing
    assert timing.as_dict() == pytest.approx(written) and timing.activation >= 0.01
    assert 'neuromuscular timing (s' in capsys.readouterr().out


def test_timed_settings_are_refused_where_timing_would_be_ignored(tmp_path):
    from headneck_analysis.fit_published import fit_model
    from headneck_analysis.published import model_frf
    from headneck_analysis.simulator import make_controller
    from headneck_common.user_input import UserInputError
    timed = tmp_path / 'timed.yaml'
    timed.write_text('mpc: {horizon: 25}\ntiming: {sensory_delay: 0.01, activation: 0.02}\n')
    with pytest.raises(UserInputError, match='timing: section'):
        fit_model(timed)                           # fit --published without --timing
    with pytest.raises(UserInputError, match='linear controller has no'):
        make_controller('linear', Dynamics(load_body(default_body_path())), mpc_config=timed)
    # the linearized FRF of the report takes the timing into account
    from headneck_plant.neuromuscular import NeuromuscularTiming
    plain = model_frf([8.0], mpc_config=timed, timing=NeuromuscularTiming())  # same weights
    with_timing = model_frf([8.0], mpc_config=timed)
    assert abs(with_timing['pitch'][0] - plain['pitch'][0]) > 1e-3 * abs(plain['pitch'][0])
