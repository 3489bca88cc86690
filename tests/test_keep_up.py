"""A real-time run that did not keep up says so: the MPC made to skip 20 ticks in every 100
(20 % of the ticks on the policy whatever the host's speed), the launcher finishes the trial,
prints DID NOT KEEP UP with the fraction and exits 3; with the verdict off it exits 0."""

from pathlib import Path
import subprocess
import sys

import pytest
import yaml

from headneck_common.testing import ros_test_env

pytestmark = [pytest.mark.process, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[1]
STACK = ROOT / 'config' / 'stack.yaml'


def _stalling_stack(tmp_path: Path) -> Path:
    doc = yaml.safe_load(STACK.read_text().replace('${stack_dir}', str(STACK.parent)))
    nodes = doc['stack']['nodes']
    nodes['mpc'].setdefault('parameters', {}).update(
        stall_at_tick=100, stall_ticks=20, stall_every=100)
    for spec in nodes.values():
        if spec.get('params_file'):
            spec['params_file'] = str(STACK.parent / spec['params_file'])
    out = tmp_path / 'stack.yaml'
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


@pytest.mark.parametrize('limit, code', [(None, 3), ('1', 0)])
def test_a_run_with_too_many_deadline_misses_exits_3(tmp_path, limit, code):
    cmd = [sys.executable, '-m', 'headneck_bringup.launcher', '--stack',
           str(_stalling_stack(tmp_path)), '--no-progress', '--duration', '3', '--bag-dir',
           str(tmp_path / 'bag')]
    if limit is not None:
        cmd += ['--max-deadline-misses', limit]
    r = subprocess.run(cmd, env=ros_test_env(), capture_output=True, text=True, timeout=180)
    out = r.stdout + r.stderr
    assert r.returncode == code, out
    assert ('DID NOT KEEP UP: deadline misses' in out) == (code == 3), out
    assert '(exit 3)' in out if code == 3 else '[trial] exit 0' in out
    assert 'CPU over the run' in out and '; sum ' in out
