"""Stack YAML loading: the shipped stack parses; bad files name the file and the field."""

import ctypes
import fnmatch
import os
from pathlib import Path
import threading

import pytest

from headneck_mpc.background import THREAD_NAME
from headneck_bringup.plan import make_plan, plan_context, substitute, trial_commands
from headneck_common.conventions import RECORDER_READY_TOPIC, START_PERMIT_TOPIC
from headneck_bringup.processes import (
    apply_fifo, apply_scheduling, apply_thread_cpus, fifo_refusal, thread_priority)
from headneck_bringup.stack import load_stack, RECORDER, Scheduling, StackError
from headneck_bringup.summary import plant_speed_up

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[3] / 'config'
PR_SET_NAME = 15
"""prctl option: set the calling thread's name (linux/prctl.h)."""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / 'stack.yaml'
    p.write_text(text)
    return p


def test_shipped_stack_parses_and_plans_both_modes(tmp_path):
    st = load_stack(CONFIG / 'stack.yaml')
    assert list(st.nodes)[0] == RECORDER  # recorder first: it must not miss the first tick
    assert {'player', 'plant', 'mpc'} <= set(st.nodes)
    for mode in ('realtime', 'lockstep'):
        plan = make_plan(st, mode=mode, duration=3.0, bag_dir=tmp_path / mode)
        plant = plan.commands['plant']
        assert '-p' in plant and 'end_time:=3.0' in plant and f'mode:={mode}' in plant
        assert f'output:={tmp_path / mode}' in plan.commands[RECORDER]
        clock = [w for w in plan.wires if w.topic == '/clock']
        assert bool(clock) == (mode == 'lockstep')
    lock = make_plan(st, mode='lockstep', duration=1.0, bag_dir=tmp_path / 'l')
    assert 'use_sim_time:=true' in lock.commands['player']
    assert 'use_sim_time:=true' in lock.commands[RECORDER]


def test_the_plant_takes_the_mpc_settings_file_as_its_timing(tmp_path):
    # one neuromuscular timing for controller and muscles: the plant's timing_file is the
    # MPC's settings file (the installed mpc.yaml, or its config_file), unless set
    from headneck_common.resources import config_path
    st = load_stack(CONFIG / 'stack.yaml')
    plant = make_plan(st, duration=1.0, bag_dir=tmp_path / 'a').commands['plant']
    assert 'timing_file:=' + str(config_path('mpc.yaml', 'headneck_mpc')) in plant
    st = load_stack(CONFIG / 'stack.yaml')
    st.nodes['mpc'].parameters['config_file'] = '/x/mine.yaml'
    plant = make_plan(st, duration=1.0, bag_dir=tmp_path / 'b').commands['plant']
    assert 'timing_file:=/x/mine.yaml' in plant
    st.nodes['plant'].parameters['timing_file'] = '/x/muscles.yaml'
    plant = make_plan(st, duration=1.0, bag_dir=tmp_path / 'c').commands['plant']
    assert 'timing_file:=/x/muscles.yaml' in plant and 'timing_file:=/x/mine.yaml' not in plant
    params = tmp_path / 'plant.yaml'
    params.write_text("/**:\n  ros__parameters:\n    timing_file: /x/own.yaml\n")
    st = load_stack(CONFIG / 'stack.yaml')
    st.nodes['plant'].params_file = params
    plant = make_plan(st, duration=1.0, bag_dir=tmp_path / 'd').commands['plant']
    assert not any(a.startswith('timing_file:=') for a in plant)   # its params file's


def test_shipped_stack_runs_the_sickness_node_off_the_tick_cpu(tmp_path):
    st = load_stack(CONFIG / 'stack.yaml')
    spec = st.nodes['sickness']
    assert spec.module == 'headneck_monitor.sickness_node'
    assert spec.scheduling.nice == 10 and spec.scheduling.cpus == [0]
    assert spec.scheduling.cpus != st.nodes['plant'].scheduling.cpus
    for topic in ('/headneck/head_imu', '/trunk/imu'):
        # the sickness node's input; a bag's IMUs are computed from its state (report)
        assert topic not in st.record_topics
        wire = next(w for w in st.wiring if w.topic == topic)
        assert wire.publisher == 'plant' and set(wire.subscribers) == {'sickness'}
    assert '/headneck/sickness' in st.record_topics
    plan = make_plan(st, mode='realtime', duration=3.0, bag_dir=tmp_path / 'b')
    assert any('headneck_monitor.sickness_node' in part for part in plan.commands['sickness'])


def test_perturbation_bag_switches_player_source(tmp_path):
    st = load_stack(CONFIG / 'stack.yaml')
    plan = make_plan(st, duration=2.0, bag_dir=tmp_path / 'b',
                     perturbation_bag=Path('/data/old_bag'))
    assert 'source:=bag' in plan.commands['player']
    assert 'profile:=/data/old_bag' in plan.commands['player']


def test_duration_falls_back_to_profile_length(tmp_path):
    st = load_stack(CONFIG / 'stack.yaml')
    plan = make_plan(st, bag_dir=tmp_path / 'b', profile_duration=84.0)
    assert plan.duration == 84.0
    with pytest.raises(StackError, match='no trial duration'):
        make_plan(st, bag_dir=tmp_path / 'c')


@pytest.mark.parametrize('text, where', [
    ('stack:\n  mode: fast\n  nodes: {a: {module: m}}\n', 'stack.mode'),
    ('stack:\n  duration: -1\n  nodes: {a: {module: m}}\n', 'stack.duration'),
    ('stack:\n  nodes: {a: {modul: m}}\n', 'stack.nodes.a'),
    ('stack:\n  nodes: {a: {}}\n', 'stack.nodes.a.module'),
    ('stack:\n  nodes: {a: {module: m, parameters: {x: {y: 1}}}}\n',
     'stack.nodes.a.parameters.x'),
    ('stack:\n  nodes: {a: {module: m, modes: {slow: {}}}}\n', 'stack.nodes.a.modes.slow'),
    ('stack:\n  nodes: {a: {module: m}}\n  wiring: [{topic: /t, publisher: b}]\n',
     r'stack.wiring\[0\]'),
    ('stack:\n  record: {topics: [relative]}\n  nodes: {a: {module: m}}\n',
     r'stack.record.topics\[0\]'),
    ('stack:\n  nodes: {a: {module: m, params_file: nosuch.yaml}}\n', 'params_file'),
    ('stack:\n  nodes: {a: {module: m}}\n  extra: 1\n', 'unknown field'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {nice: 30}}}\n',
     'stack.nodes.a.scheduling.nice'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {cpus: []}}}\n',
     'stack.nodes.a.scheduling.cpus'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {cpus: [-1]}}}\n',
     'stack.nodes.a.scheduling.cpus'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {policy: fifo}}}\n',
     'stack.nodes.a.scheduling: unknown'),
    ('stack:\n  record: {scheduling: {nice: x}}\n  nodes: {a: {module: m}}\n',
     'stack.record.scheduling.nice'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {threads: {dds.asyn*: []}}}}\n',
     r'stack.nodes.a.scheduling.threads.dds.asyn\*'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {threads: [x]}}}\n',
     'stack.nodes.a.scheduling.threads: expected a mapping'),
    ('stack:\n  scheduling: {threads: {x: [0]}}\n  nodes: {a: {module: m}}\n',
     'stack.scheduling: unknown'),
    ('stack:\n  scheduling: {cpus: x}\n  nodes: {a: {module: m}}\n', 'stack.scheduling.cpus'),
    ('stack:\n  environment: {A: \'${nope}\'}\n  nodes: {a: {module: m}}\n',
     'stack.environment.A: unknown placeholder'),
    ('stack:\n  environment: {FASTRTPS_DEFAULT_PROFILES_FILE: \'${stack_dir}/no.xml\'}\n'
     '  nodes: {a: {module: m}}\n', 'stack.environment.FASTRTPS_DEFAULT_PROFILES_FILE: no such'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {fifo: 100}}}\n',
     'stack.nodes.a.scheduling.fifo'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {fifo: true}}}\n',
     'stack.nodes.a.scheduling.fifo'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {threads: {x: {fifo: -1}}}}}\n',
     'stack.nodes.a.scheduling.threads.x.fifo'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {threads: {x: {prio: 1}}}}}\n',
     'stack.nodes.a.scheduling.threads.x: unknown'),
    ('stack:\n  nodes: {a: {module: m, scheduling: {mlockall: 1}}}\n',
     'stack.nodes.a.scheduling.mlockall'),
    ('stack:\n  scheduling: {fifo: 10}\n  nodes: {a: {module: m}}\n',
     'stack.scheduling: unknown'),
    ('stack:\n  realtime_scheduling: yes please\n  nodes: {a: {module: m}}\n',
     'stack.realtime_scheduling'),
    ('stack:\n  warm_start: {timeout: -1}\n  nodes: {a: {module: m}}\n',
     'stack.warm_start.timeout'),
    ('stack:\n  warm_start: {windows: 1}\n  nodes: {a: {module: m}}\n',
     'stack.warm_start: unknown'),
    ('stack:\n  nodes: [a\n', r'stack\.yaml:3: not valid YAML'),
])
def test_bad_stack_names_file_and_field(tmp_path, text, where):
    p = _write(tmp_path, text)
    with pytest.raises(StackError, match=where) as err:
        load_stack(p)
    assert str(p) in str(err.value)


def test_placeholders():
    ctx = {'duration': 3.0, 'profile': 'x'}
    assert substitute('${duration}', ctx) == 3.0  # a lone placeholder keeps its type
    assert substitute('p_${profile}', ctx) == 'p_x'
    with pytest.raises(StackError, match='unknown placeholder'):
        substitute('${nope}', ctx)


def test_shipped_stack_schedules_the_tick_path_apart():
    st = load_stack(CONFIG / 'stack.yaml')
    assert st.nodes[RECORDER].scheduling == Scheduling(nice=10, cpus=[0])
    assert st.nodes['plant'].scheduling.cpus == st.nodes['mpc'].scheduling.cpus == [1]
    assert st.nodes['player'].scheduling.cpus == [0]
    assert st.scheduling == Scheduling(nice=10, cpus=[0])  # the launcher itself
    assert st.nodes['plant'].scheduling.threads == {'dds.asyn*': [0]}
    mpc_threads = st.nodes['mpc'].scheduling.threads
    assert mpc_threads['dds.asyn*'] == [0]
    # the preparation thread's name (headneck_mpc.background) is one the stack moves to CPU 0
    assert [cpus for pat, cpus in mpc_threads.items() if fnmatch.fnmatchcase(THREAD_NAME, pat)
            ] == [[0]]
    profiles = Path(st.environment['FASTRTPS_DEFAULT_PROFILES_FILE'])
    assert profiles == CONFIG / 'fastdds_profiles.xml' and profiles.is_file()


def test_stack_dir_placeholder_in_environment(tmp_path):
    (tmp_path / 'p.xml').write_text('<dds/>')
    p = _write(tmp_path, 'stack:\n  environment: {FASTRTPS_DEFAULT_PROFILES_FILE: '
                         "'${stack_dir}/p.xml', B: x}\n  nodes: {a: {module: m}}\n")
    st = load_stack(p)
    assert st.environment == {'FASTRTPS_DEFAULT_PROFILES_FILE': str(tmp_path / 'p.xml'),
                              'B': 'x'}


def test_apply_thread_cpus_moves_named_threads_only():
    """A named thread of this process is moved to one allowed CPU, the others keep theirs;
    a pattern matching nothing and CPUs that do not exist are warnings."""
    allowed = sorted(os.sched_getaffinity(0))
    stop, named = threading.Event(), threading.Event()

    def run() -> None:
        # the kernel's thread name (comm), what the launcher matches; Python 3.11 sets none
        libc = ctypes.CDLL(None, use_errno=True)
        assert libc.prctl(PR_SET_NAME, b'hn_probe_thr', 0, 0, 0) == 0
        named.set()
        stop.wait()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    assert named.wait(5.0)
    try:
        target = [allowed[-1]]
        done, warns = apply_thread_cpus(os.getpid(), Scheduling(threads={
            'hn_probe_*': target, 'no_such_thread*': target,
            'hn_probe_thr': [max(allowed) + 1000]}))
        assert len(done) == 1 and 'hn_probe_thr' in done[0], done
        assert sorted(os.sched_getaffinity(t.native_id)) == target
        assert sorted(os.sched_getaffinity(0)) == allowed       # the main thread untouched
        assert len(warns) == 2, warns
        assert any('no_such_thread*' in w and 'no thread' in w for w in warns), warns
        assert any('not available' in w for w in warns), warns
    finally:
        stop.set()
        t.join()


def test_apply_scheduling_sets_what_it_can_and_warns_for_the_rest():
    """On this process itself: nice raised by 0 (allowed without privilege), affinity to the
    allowed CPUs; a CPU that does not exist is dropped with a warning naming it."""
    allowed = sorted(os.sched_getaffinity(0))
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        missing = max(allowed) + 1000
        warnings = apply_scheduling(os.getpid(), Scheduling(nice=nice, cpus=allowed + [missing]))
        assert len(warnings) == 1 and str(missing) in warnings[0], warnings
        assert sorted(os.sched_getaffinity(0)) == allowed
        assert os.getpriority(os.PRIO_PROCESS, 0) == nice
        warnings = apply_scheduling(os.getpid(), Scheduling(cpus=[missing]))
        assert len(warnings) == 1 and sorted(os.sched_getaffinity(0)) == allowed
        assert apply_scheduling(os.getpid(), Scheduling()) == []
    finally:
        os.sched_setaffinity(0, allowed)


def test_plant_speed_up_from_its_diagnostics():
    # 400 ticks of 5 ms at 260 ticks per wall second: x1.3
    assert plant_speed_up({'run_tick_rate_hz': 260.0, 'plant_time_s': 2.0,
                           'tick': 400.0}) == pytest.approx(1.3)
    assert plant_speed_up({'run_tick_rate_hz': 260.0, 'tick': 400.0}) is None
    assert plant_speed_up({'run_tick_rate_hz': float('nan'), 'plant_time_s': 2.0,
                           'tick': 400.0}) is None
    assert plant_speed_up({'run_tick_rate_hz': 260.0, 'plant_time_s': 0.0, 'tick': 0.0}) is None


def test_real_time_priorities_parse_in_both_thread_forms(tmp_path):
    p = _write(tmp_path, 'stack:\n  realtime_scheduling: true\n'
                         '  warm_start: {timeout: 0}\n  nodes:\n'
                         '    a: {module: m, scheduling: {fifo: 50, mlockall: true, threads: {'
                         "'dds.*': {cpus: [0], fifo: 0}, 'prep': {fifo: 40}, 'b*': [0]}}}\n")
    st = load_stack(p)
    assert st.realtime_scheduling and st.warm_start.timeout == 0.0
    sched = st.nodes['a'].scheduling
    assert sched == Scheduling(cpus=None, threads={'dds.*': [0], 'b*': [0]}, fifo=50,
                               thread_fifo={'dds.*': 0, 'prep': 40}, mlockall=True)
    assert [thread_priority(n, sched) for n in ('dds.asyn.0', 'prep', 'python', 'bx')] == [
        0, 40, 50, 50]
    assert thread_priority('x', Scheduling()) is None


def test_shipped_stack_real_time_scheduling():
    st = load_stack(CONFIG / 'stack.yaml')
    plant, mpc = st.nodes['plant'].scheduling, st.nodes['mpc'].scheduling
    assert st.realtime_scheduling and plant.mlockall and mpc.mlockall
    # the plant's timer starts each tick: above the MPC; the preparation below both; the
    # announcements (off the tick path, CPU 0) FIFO too but lowest (starved at SCHED_OTHER by
    # other work on CPU 0, the tick threads waited on them: config/stack.yaml)
    assert plant.fifo > mpc.fifo > thread_priority(THREAD_NAME, mpc) > 0
    prep = thread_priority(THREAD_NAME, mpc)
    assert 0 < thread_priority('dds.asyn.0.0', plant) == thread_priority('dds.asyn.0.0', mpc) \
        < prep
    # the player is on the tick path too (the MPC answers x_k with the newest d it holds):
    # FIFO on CPU 0, above the announcements, below the preparation, d_k sent 4 ticks early
    player = st.nodes['player']
    assert not player.scheduling.mlockall
    assert 0 < thread_priority('dds.asyn.0.0', mpc) < player.scheduling.fifo < prep
    assert player.modes['realtime']['lead_ticks'] == 4
    assert 0 < st.warm_start.timeout <= 10.0


def test_the_plant_starts_on_the_launchers_permit_only_under_the_launcher(tmp_path):
    st = load_stack(CONFIG / 'stack.yaml')
    plan = make_plan(st, 'realtime', 5.0, bag_dir=tmp_path / 'b')
    cmd = ' '.join(plan.commands['plant'])
    assert f'recorder_ready_topic:={START_PERMIT_TOPIC}' in cmd
    assert 'wait_for_recorder:=true' in cmd
    plan = make_plan(st, 'realtime', 5.0, record=False)
    assert 'wait_for_recorder:=true' in ' '.join(plan.commands['plant'])
    assert plan_context(plan)['start_topic'] == START_PERMIT_TOPIC
    # trial.launch.py: nobody publishes the permit, the plant waits for the recorder
    plan, params = trial_commands(CONFIG / 'stack.yaml', 'realtime', 5.0)
    assert params['plant']['recorder_ready_topic'] == RECORDER_READY_TOPIC
    assert params['plant']['wait_for_recorder'] is True     # the shipped stack records


def _probe_thread(name: bytes):
    stop, named = threading.Event(), threading.Event()

    def run() -> None:
        libc = ctypes.CDLL(None, use_errno=True)
        assert libc.prctl(PR_SET_NAME, name, 0, 0, 0) == 0
        named.set()
        stop.wait()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    assert named.wait(5.0)
    return t, stop


def test_apply_fifo_sets_named_threads_or_names_the_refusal():
    """A named probe thread of this process: SCHED_OTHER explicitly (always allowed), then
    SCHED_FIFO 1 where permitted (root here), else one warning naming the reason."""
    t, stop = _probe_thread(b'hn_fifo_probe')
    try:
        done, warns = apply_fifo(os.getpid(), Scheduling(thread_fifo={'hn_fifo_*': 0}))
        assert warns == [] and done == ['SCHED_OTHER on 1 thread(s) (hn_fifo_probe)']
        assert os.sched_getscheduler(t.native_id) == os.SCHED_OTHER
        done, warns = apply_fifo(os.getpid(), Scheduling(thread_fifo={'hn_fifo_*': 1}))
        if warns:
            assert done == [] and len(warns) == 1 and 'not permitted' in warns[0], warns
            assert os.sched_getscheduler(t.native_id) == os.SCHED_OTHER
        else:
            assert done == ['SCHED_FIFO 1 on 1 thread(s) (hn_fifo_probe)']
            assert os.sched_getscheduler(t.native_id) == os.SCHED_FIFO
            assert os.sched_getparam(t.native_id).sched_priority == 1
        assert os.sched_getscheduler(0) == os.SCHED_OTHER        # the main thread untouched
        assert apply_fifo(os.getpid(), Scheduling()) == ([], [])
    finally:
        os.sched_setscheduler(t.native_id, os.SCHED_OTHER, os.sched_param(0))
        stop.set()
        t.join()


def test_fifo_refusal_names_the_reason():
    text = fifo_refusal(capable=False, rtprio=0)
    assert 'CAP_SYS_NICE' in text and 'RLIMIT_RTPRIO 0' in text
    assert 'CAP_SYS_NICE is held' in fifo_refusal(capable=True, rtprio=0)
