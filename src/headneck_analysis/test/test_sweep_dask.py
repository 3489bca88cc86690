"""``sweep`` on a 2-worker Dask LocalCluster (processes): bit-identical to serial runs, a killed
worker's case is retried, resume skips finished cases, the per-process controller cache."""

from dataclasses import replace
import math
import os
from pathlib import Path

import pytest
import yaml

from headneck_analysis.sweep import (
    case_file, local_client, main, NONDETERMINISTIC_COLUMNS, run_sweep)
from headneck_analysis.sweep_case import finish_row, process_builds, run_case
from headneck_analysis.sweep_grid import load_grid

pytestmark = pytest.mark.process

CONFIG = Path(__file__).resolve().parents[3] / 'config'


def _same(a, b):
    """Rows equal bit for bit (NaN == NaN), timing/worker columns aside."""
    keys = (set(a) | set(b)) - set(NONDETERMINISTIC_COLUMNS)
    for k in sorted(keys):
        x, y = a.get(k), b.get(k)
        if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            continue
        if x != y or type(x) is not type(y):
            return k, x, y
    return None


@pytest.fixture(scope='module')
def grid(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('grid')
    tree = {'sweep': {'bodies': {'m50': str(CONFIG / 'body_50th_male.yaml')},
                      'profiles': ['braking'],       # the pulse starts at 1 s
                      'amplitude_scales': [0.5, 1.0],
                      'weight_sets': {'paper': None,
                                      'soft': {'w_q': [7.4e3, 7.4e3, 7.4e3, 2.4e4, 2.4e4,
                                                       2.4e4]}},
                      'duration': 2.0}}
    path = tmp / 'grid.yaml'
    path.write_text(yaml.safe_dump(tree))
    return load_grid(path)


def test_dask_equals_serial_retries_killed_worker_and_resumes(grid, tmp_path, capsys):
    cases = list(grid.cases)
    assert len(cases) == 4
    # serial reference in this process: fresh controllers for the first two cases (one per
    # weight set: the plain offline loop), the process cache for the rest
    serial = [finish_row(run_case(c, reuse=i >= 2)) for i, c in enumerate(cases)]
    assert all(r['completed'] for r in serial)
    assert serial[0]['pitch_peak_rad'] > 0 and serial[0]['tau_peak_Nm'] > 0
    assert serial[0]['pitch_peak_rad'] != serial[1]['pitch_peak_rad']   # weights matter
    marker = tmp_path / 'killed_once'
    run = list(cases)
    run[1] = replace(cases[1], kill_marker=str(marker))       # kills its worker once
    out = tmp_path / 'out'
    client = local_client(2)
    try:
        res = run_sweep(run, out, client=client, progress=False, prebuild=False)
        assert not res.failed and res.ran == 4 and res.skipped == 0
        assert marker.is_file()                                # a worker did die ...
        dead = int(marker.read_text())
        with pytest.raises(ProcessLookupError):
            os.kill(dead, 0)
        assert int(res.rows[1]['worker'].split(':')[1]) != dead  # ... and the case reran
        for s, r in zip(serial, res.rows):
            assert _same(s, r) is None, _same(s, r)
        assert res.table.is_file() and all(p.is_file() for p in res.plots)
        # one body: each worker process built at most one controller per timing (the settings'
        # own with 'paper': null, none with the soft weight fields)
        assert all(n <= 2 for n in client.run(process_builds).values())

        # resume: everything finished, nothing runs (no cluster started)
        again = run_sweep(cases, out, workers=2, progress=False)
        assert (again.ran, again.skipped) == (0, 4) and again.wall_s == 0.0
        # one result lost: only that case reruns, the other files are left alone
        case_file(out, cases[2]).unlink()
        stamps = {c.key: case_file(out, c).stat().st_mtime_ns for c in cases if c != cases[2]}
        # (through the scheduler address, as `sweep --scheduler tcp://host:8786` does)
        part = run_sweep(cases, out, scheduler=client.scheduler.address, progress=False)
        assert (part.ran, part.skipped) == (1, 3)
        assert stamps == {c.key: case_file(out, c).stat().st_mtime_ns for c in cases
                          if c != cases[2]}
        assert _same(serial[2], part.rows[2]) is None
        # the CLI on the finished grid: resumes with nothing to run (exit 0, no cluster)
        assert main([str(grid.source), '--out', str(out), '--no-progress']) == 0
        assert 'wrote' in capsys.readouterr().out
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
