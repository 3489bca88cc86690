"""The preparation thread (ROS-free): ordering, errors, naming, identical results."""

from dataclasses import replace
import math
import os
import threading
import time

import numpy as np
import pytest

from headneck_common.resources import config_path
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_mpc.background import PREPARE_LATE_MS, PreparationThread, PrepareWaits, THREAD_NAME
from headneck_mpc.ocp import load_mpc_settings, prediction_dynamics
from headneck_mpc.timed import make_rti

pytestmark = pytest.mark.unit


def test_wait_returns_after_the_preparation_and_errors_stick():
    log = []

    def prepare():
        time.sleep(0.02)
        log.append('prepared')
        if len(log) == 3:
            raise ValueError('third preparation fails')

    worker = PreparationThread(prepare)
    try:
        worker.wait(1.0)                       # nothing submitted: returns at once
        worker.submit()
        assert worker.busy
        with pytest.raises(RuntimeError, match='previous one runs'):
            worker.submit()
        worker.wait(1.0)
        assert log == ['prepared'] and not worker.busy
        worker.submit()
        with pytest.raises(TimeoutError):
            worker.wait(0.001)
        worker.wait(1.0)
        worker.submit()
        with pytest.raises(ValueError, match='third preparation fails'):
            worker.wait(1.0)
        with pytest.raises(ValueError):        # sticky: the linearization is half-written
            worker.wait(1.0)
        with pytest.raises(ValueError):
            worker.submit()
        assert len(log) == 3
    finally:
        assert worker.close()


@pytest.mark.skipif(not os.path.isdir('/proc/self/task'), reason='Linux /proc only')
def test_the_thread_has_its_os_name_and_runs_every_preparation():
    ran_on = []
    worker = PreparationThread(lambda: ran_on.append(threading.get_native_id()))
    try:
        assert worker.named
        with open(f'/proc/self/task/{worker._thread.native_id}/comm') as f:
            assert f.read().strip() == THREAD_NAME
        for _ in range(2):
            worker.submit()
            worker.wait(5.0)
        assert ran_on == [worker._thread.native_id] * 2
    finally:
        assert worker.close()


def test_only_waits_for_a_busy_preparation_count_and_late_is_above_the_limit():
    waits = PrepareWaits()
    assert not waits.record(False, 5_000_000) and waits.longest_ms == 0.0   # idle: no wait
    limit_ns = int(PREPARE_LATE_MS * 1e6)
    assert not waits.record(True, limit_ns) and waits.longest_ms == PREPARE_LATE_MS
    assert waits.record(True, limit_ns + 1)
    assert not waits.record(True, 1_000) and waits.longest_ms == (limit_ns + 1) / 1e6


def test_threaded_preparation_gives_the_inline_results():
    """The same closed loop twice, preparation inline and on the thread: identical torques."""
    settings = load_mpc_settings(config_path('mpc.yaml', 'headneck_mpc'))
    settings = replace(settings, feedback_budget_ms=math.inf)
    dyn = prediction_dynamics(settings)
    runs = []
    for threaded in (False, True):
        ctrl = make_rti(settings, dyn)
        worker = PreparationThread(ctrl.prepare) if threaded else None
        plant = PlantIntegrator(dyn, IntegratorSettings(settings.dt, 4))
        x = np.zeros(24)
        x[0] = 0.05
        us = []
        try:
            for k in range(120):
                d = np.array([0.8 * math.sin(2 * math.pi * 1.5 * k * settings.dt), 0, 0, 0, 0, 0])
                if worker is not None:
                    worker.wait(1.0)
                u = ctrl.make_step(x, d)
                us.append(u.copy())
                x = plant.step(x, u, d)
                if worker is not None:
                    worker.submit()
                else:
                    ctrl.prepare()
        finally:
            if worker is not None:
                worker.close()
        runs.append(np.array(us))
    assert np.array_equal(runs[0], runs[1])
    assert np.abs(runs[0]).max() > 0.1          # the controller did work
