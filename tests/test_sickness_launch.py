"""The sickness node in a whole trial through ``launch_trial`` (config/stack.yaml, with the
IMUs added to the recorded topics): a short real-time trial whose bag holds the plant's head
and trunk IMUs at 100 Hz (every second step, the model's 0.01 s grid) and the node's
``/headneck/sickness`` with finite figures for both IMUs, the last of which equal the offline
model (the ``sickness`` CLI's) on the recorded IMUs. No timing figure is a pass/fail check
here (the IMU rate is the stamps')."""

import math
from pathlib import Path
import subprocess
import sys

import pytest
import yaml

from headneck_common.conventions import HEAD_IMU_TOPIC, SICKNESS_TOPIC, TRUNK_IMU_TOPIC
from headneck_common.testing import ros_test_env
from headneck_analysis import sickness as sk
from headneck_analysis.sickness_cli import imu_from_bag, on_model_grid
from headneck_bag.trial_summary import read_topics, read_trial

pytestmark = [pytest.mark.process, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[1]
STACK = ROOT / 'config' / 'stack.yaml'
DT_NS = 5_000_000
DURATION = 4.0
"""s: 800 ticks, 8 sickness messages at the default 2 Hz."""
KEYS = ('msi_percent', 'msi_max_percent', 'conflict', 'msdv_z', 'vomiting_percent')


def _stack_recording_the_imus(tmp_path: Path) -> Path:
    """The shipped stack with the IMUs recorded (``${stack_dir}`` resolved to config/)."""
    doc = yaml.safe_load(STACK.read_text().replace('${stack_dir}', str(STACK.parent)))
    st = doc['stack']
    st['record']['topics'] += [HEAD_IMU_TOPIC, TRUNK_IMU_TOPIC]
    for wire in st['wiring']:
        if wire['topic'] in (HEAD_IMU_TOPIC, TRUNK_IMU_TOPIC):
            wire['subscribers'].append('recorder')
    for spec in st['nodes'].values():
        if spec.get('params_file'):
            spec['params_file'] = str(STACK.parent / spec['params_file'])
    out = tmp_path / 'stack.yaml'
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def test_sickness_node_in_a_realtime_trial(tmp_path):
    d = tmp_path / 'bag'
    r = subprocess.run([sys.executable, '-m', 'headneck_bringup.launcher', '--stack',
                        str(_stack_recording_the_imus(tmp_path)), '--no-progress', '--mode',
                        'realtime', '--duration', str(DURATION), '--bag-dir', str(d),
                        '--max-deadline-misses', '1'], env=ros_test_env(),
                       capture_output=True, text=True, timeout=180)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert 'node sickness  exit 0' in out, out
    n = read_trial(d)
    ticks = int(n.plant_number('tick'))
    assert ticks == int(round(DURATION / 0.005)), n
    topics = read_topics(d, [HEAD_IMU_TOPIC, TRUNK_IMU_TOPIC, SICKNESS_TOPIC])
    for topic in (HEAD_IMU_TOPIC, TRUNK_IMU_TOPIC):
        stamps = [s for s, _ in topics[topic]]
        # one per second step x_k -> x_{k+1}, k = 0, 2, .., ticks-2, on the 10 ms grid from
        # t0: ~100 Hz
        assert stamps == sorted(set(stamps)), topic
        assert all((s - n.t0_ns) % (2 * DT_NS) == 0 and s >= n.t0_ns for s in stamps), topic
        assert len(stamps) == ticks // 2, (topic, len(stamps), ticks)
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)
        assert 95.0 <= rate <= 105.0, (topic, rate)
        frame = 'head' if topic == HEAD_IMU_TOPIC else 'trunk'
        assert all(m.header.frame_id == frame for _, m in topics[topic])
        fz = [m.linear_acceleration.z for _, m in topics[topic]]
        assert all(5.0 < v < 15.0 for v in fz), (topic, min(fz), max(fz))  # gravity, upright
    msgs = [m for _, m in topics[SICKNESS_TOPIC]]
    assert len(msgs) >= 3, len(msgs)
    for m in msgs:
        assert [st.name for st in m.status] == ['sickness: head', 'sickness: trunk']
        for st in m.status:
            values = {kv.key: kv.value for kv in st.values}
            for key in KEYS:
                v = float(values[key])
                assert math.isfinite(v) and v >= 0.0, (st.name, key, v)
            # the running maximum holds the current MSI; ISO 2631-1's vomiting % = MSDV_z / 3
            assert float(values['msi_max_percent']) >= float(values['msi_percent']), values
            assert float(values['vomiting_percent']) == pytest.approx(
                float(values['msdv_z']) / 3.0, rel=1e-8, abs=1e-12), values
            assert int(values['steps']) > 0
    last = {st.name: {kv.key: kv.value for kv in st.values} for st in msgs[-1].status}
    # most of the trial was stepped (the last message is <= 0.5 s before the end)
    assert int(last['sickness: head']['steps']) >= 0.5 * ticks / 2, last
    assert float(last['sickness: head']['msdv_z']) > 0.0, last   # the trunk was perturbed
    # online == offline on the recorded stream: the CLI's model over the same grid samples
    recs, source = imu_from_bag(d)
    assert source == 'imu topics'
    for key in ('head', 'trunk'):
        steps = int(last[f'sickness: {key}']['steps'])
        f, om, _ = on_model_grid(recs[key], sk.DEFAULT_DT)
        res = sk.simulate_svc(f[:steps], om[:steps])
        assert float(last[f'sickness: {key}']['msi_percent']) == pytest.approx(
            res.msi[-1], rel=1e-7, abs=1e-12), key
        assert float(last[f'sickness: {key}']['msdv_z']) == pytest.approx(
            sk.msdv(f[:steps, 2] - sk.SVC_G_NORM, 1.0 / sk.DEFAULT_DT), rel=1e-7), key
    log = Path(f'{d}_logs') / 'sickness.log'
    assert 'final head: MSI' in log.read_text(), log.read_text()
    diag = [{kv.key: kv.value for kv in st.values} for _, m in
            read_topics(d, ['/diagnostics'])['/diagnostics'] for st in m.status
            if st.name == 'sickness_node: sickness']
    for key in ('head', 'trunk'):
        assert diag and all(int(diag[-1][f'{key} {c}']) == 0
                            for c in ('dropped', 'rejected', 'held_steps')), diag[-1]
    print(f'sickness: {len(msgs)} messages, head {last["sickness: head"]}, plant IMU publish '
          f'p50 {n.plant.get("run_imu_p50_ms")} p99 '
          f'{n.plant.get("run_imu_p99_ms")} max {n.plant.get("run_imu_max_ms")}'
          f' ms, node cpu_share {diag[-1]["cpu_share"]}, compute max '
          f'{diag[-1]["compute_max_ms"]} ms')
