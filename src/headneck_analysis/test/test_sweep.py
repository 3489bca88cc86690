"""``sweep`` grid parsing, bad grids (exit 2 naming file and field), storage, table (no Dask)."""

from dataclasses import replace
import math
from pathlib import Path

import pytest
import yaml

from headneck_analysis import sweep_case
from headneck_analysis.sweep import case_file, COLUMNS, main, read_case, write_case, write_table
from headneck_analysis.sweep_grid import Case, case_seed, load_grid, SweepConfigError

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[3] / 'config'


def _grid(tmp_path, **over):
    tree = {'sweep': {'bodies': {'m50': str(CONFIG / 'body_50th_male.yaml'),
                                 'f05': str(CONFIG / 'body_p05_female.yaml')},
                      'profiles': ['step_ap', 'ap_0p3_2p0'],
                      'amplitude_scales': [0.5, 1.0],
                      'weight_sets': {'paper': None,
                                      'soft': {'w_q': [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]}},
                      'duration': 2.0}}
    for k, v in over.items():
        if v is None:
            tree['sweep'].pop(k)
        else:
            tree['sweep'][k] = v
    path = tmp_path / 'grid.yaml'
    path.write_text(yaml.safe_dump(tree, sort_keys=False))
    return path


def test_grid_expands_in_order_with_seeds(tmp_path):
    grid = load_grid(_grid(tmp_path, seed=7))
    assert len(grid.cases) == 2 * 2 * 2 * 2
    first = grid.cases[0]
    assert (first.body, first.profile, first.amplitude, first.weights) == \
        ('m50', 'step_ap', 0.5, 'paper')
    assert first.weights_value is None
    soft = grid.cases[1].weights_value
    assert soft.state[:6] == (1.0, 1.0, 1.0, 2.0, 2.0, 2.0)
    assert grid.cases[-1].body_model.subject.sex == 'female'
    # a profile's cases share its seed (common random numbers); profiles differ
    seeds = {c.profile: c.seed for c in grid.cases}
    assert seeds['step_ap'] == case_seed(7, 'step_ap') != seeds['ap_0p3_2p0']
    assert len({c.key for c in grid.cases}) == len(grid.cases)
    assert len({c.file_name for c in grid.cases}) == len(grid.cases)


def test_weight_sets_run_with_the_timing_they_were_fitted_with(tmp_path):
    # null: the MPC settings' weights and timing; weight fields and a weights file without a
    # timing: section (fitted without timing): zero timing; a timed file: its own
    from headneck_mpc.settings import DEFAULT_TIMING
    sets = {'own': None, 'fields': {'w_q': [1.0] * 6},
            'untimed': str(CONFIG / 'mpc_b8ec_untimed_fit.yaml'),
            'timed': str(CONFIG / 'mpc.yaml')}
    grid = load_grid(_grid(tmp_path, weight_sets=sets, profiles=['step_ap'],
                           amplitude_scales=[1.0]))
    timing = {c.weights: c.timing for c in grid.cases}
    assert timing['own'] is None and timing['timed'] == DEFAULT_TIMING
    assert timing['fields'].is_zero and timing['untimed'].is_zero
    assert len({c.key for c in grid.cases}) == len(grid.cases)


def test_random_phases_follow_the_seed(tmp_path):
    grid = load_grid(_grid(tmp_path, random_phases=True, profiles=['ap_0p3_2p0']))
    c = grid.cases[0]
    a = sweep_case.case_profile(c).samples(0.005)[:400]
    b = sweep_case.case_profile(c).samples(0.005)[:400]
    other = sweep_case.case_profile(replace(c, seed=c.seed + 1)).samples(0.005)[:400]
    assert (a == b).all() and not (a == other).all()


@pytest.mark.parametrize('over, field', [
    ({'bodies': None}, 'sweep.bodies: missing'),
    ({'bodies': {'x': 'nope.yaml'}}, 'sweep.bodies.x'),
    ({'profiles': ['no_such_profile']}, 'sweep.profiles[0]'),
    ({'profiles': ['step_ap', 'step_ap']}, 'sweep.profiles[1]'),
    ({'amplitude_scales': [1.0, -2.0]}, 'sweep.amplitude_scales[1]'),
    ({'amplitude_scales': []}, 'sweep.amplitude_scales'),
    ({'weight_sets': {'w': {'w_x': [1, 2, 3, 4, 5, 6]}}}, 'sweep.weight_sets.w.w_x'),
    ({'weight_sets': {'w': {'w_q': [1, 2]}}}, 'sweep.weight_sets.w.w_q'),
    ({'weight_sets': {'w': 'missing.yaml'}}, 'sweep.weight_sets.w'),
    ({'duration': 'long'}, 'sweep.duration'),
    ({'seed': -1}, 'sweep.seed'),
    ({'random_phases': 'yes'}, 'sweep.random_phases'),
    ({'references': {'braking': 'x.csv'}}, 'sweep.references.braking'),
    ({'colour': 'red'}, 'sweep.colour'),
])
def test_bad_grid_exits_2_naming_file_and_field(tmp_path, capsys, over, field):
    path = _grid(tmp_path, **over)
    with pytest.raises(SweepConfigError, match=field.replace('[', r'\[').replace(']', r'\]')):
        load_grid(path)
    assert main([str(path), '--out', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and str(path) in err and field in err
    assert not (tmp_path / 'out').exists()


def test_bad_body_field_is_named(tmp_path):
    tree = yaml.safe_load((CONFIG / 'body_p05_female.yaml').read_text())
    tree['body']['link1']['mass'] = -1.0
    bad = tmp_path / 'bad_body.yaml'
    bad.write_text(yaml.safe_dump(tree))
    with pytest.raises(SweepConfigError, match=r'sweep\.bodies\.b: .*link1\.mass'):
        load_grid(_grid(tmp_path, bodies={'b': 'bad_body.yaml'}))


def test_not_a_grid(tmp_path, capsys):
    path = tmp_path / 'g.yaml'
    path.write_text('other: 1\n')
    assert main([str(path), '--out', str(tmp_path / 'o')]) == 2
    assert 'sweep: missing' in capsys.readouterr().err


def test_case_files_round_trip_exactly_and_need_the_same_key(tmp_path):
    case = load_grid(_grid(tmp_path)).cases[0]
    row = {c: 0.1 + i / 3.0 for i, c in enumerate(COLUMNS)}
    row.update(case_id=case.case_id, completed=True, stopped_at=None,
               vaf_pitch_percent=float('nan'), pitch_peak_rad=float('-inf'))
    write_case(tmp_path, case, row)
    back = read_case(tmp_path, case)
    assert math.isnan(back.pop('vaf_pitch_percent'))
    assert back == {k: v for k, v in row.items() if k != 'vaf_pitch_percent'}
    assert not list(case_file(tmp_path, case).parent.glob('*.tmp'))
    other = replace(case, amplitude=0.25)          # another case: not finished
    assert read_case(tmp_path, other) is None
    table = write_table([row], tmp_path / 'r.csv').read_text().splitlines()
    assert table[0].split(',') == list(COLUMNS) and len(table) == 2
    assert repr(row['pitch_rms_rad']) in table[1]


def test_case_is_picklable():
    import pickle
    grid_case = Case('b', None, 'p', 'name: p\n', 1.0, 'w', None, 3)
    assert pickle.loads(pickle.dumps(grid_case)) == grid_case
