"""Which policy law the plant should follow on a tick without u_k (headneck_plant.policy).

Offline closed loop of ``ap_0p3_4p0`` with the delay-free RTI MPC of
config/mpc_b8ec_untimed_fit.yaml (the timed MPC's policy is its plan without feedback gains,
headneck_mpc.timed); at two solves the policy is taken and, for the next 24 ticks, evaluated
by both laws at the states and base inputs the loop then reached. The fresh MPC answers at
those ticks are the truth: the receding law (row 0 at every step) must stay within 10 % of the
torque RMS of them (measured with these weights: 0.011 N m at most against 0.20 N m RMS,
5.6 %; with the paper's weights, which move the head 100x less, 4e-4 N m), the plan law (row
j, a shrinking horizon) is measured 0.2-0.4 N m off at j = 10 and 1.4 N m at worst (>100x the
receding law), which is why the plant's default is the receding law. Deterministic (no clock)."""

from typing import Dict, List, Optional

import numpy as np
import pytest

from headneck_analysis.simulator import load_profile, make_controller
from headneck_common.conventions import N_JOINT_STATE, N_STATE, NS_PER_S, TICK_DT
from headneck_common.resources import config_path
from headneck_mpc.simulate import run_closed_loop
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_plant.policy import make_policy, Policy

pytestmark = pytest.mark.unit

DT_NS = int(round(TICK_DT * NS_PER_S))
STEPS = 25
"""Policy steps: the MPC node's default policy_steps (the horizon of config/mpc.yaml)."""
TAKEN = (600, 900)
"""Ticks whose policy is followed (3 s and 4.5 s into the profile, after its fade-in)."""


class Recording:
    """The RTI controller, recording each tick's joint state and base input, and the policy of
    the ticks in TAKEN (for run_closed_loop, the one offline loop)."""

    def __init__(self, dyn: Dynamics) -> None:
        untimed = config_path('mpc_b8ec_untimed_fit.yaml', 'headneck_mpc')
        self.inner, self.dyn = make_controller('rti', dyn, mpc_config=untimed), dyn
        self.xs: List[np.ndarray] = []
        self.bs: List[np.ndarray] = []
        self.policies: Dict[int, Policy] = {}

    def make_step(self, x: np.ndarray, d: np.ndarray,
                  d_preview: Optional[np.ndarray] = None) -> np.ndarray:
        k = len(self.xs)
        self.xs.append(x[:N_JOINT_STATE].copy())
        self.bs.append(np.asarray(self.dyn.base_input(x, d)).ravel())
        u = self.inner.make_step(x, d, d_preview)
        if k in TAKEN:
            p = self.inner.policy()
            assert p.age == 0
            st = self.inner.settings
            self.policies[k] = make_policy(k * DT_NS, DT_NS, p.u, p.x, p.K, st.tau_min,
                                           st.tau_max, STEPS, p.Kb, p.b_plan)
        return u

    def prepare(self) -> None:
        self.inner.prepare()


def test_the_receding_law_answers_like_fresh_solves_and_the_plan_law_does_not():
    dyn = Dynamics(load_body(default_body_path()))
    d = load_profile('ap_0p3_4p0').samples(TICK_DT)[:TAKEN[-1] + STEPS]
    ctl = Recording(dyn)
    us = run_closed_loop(ctl, dyn, np.zeros(N_STATE), d).u
    xs, bs = ctl.xs, ctl.bs
    receding, planned, torque_rms = [], [], []
    for ks, p in ctl.policies.items():
        torque_rms.append(np.sqrt(np.mean(np.square(us[ks:ks + STEPS]))))
        for j in range(STEPS):
            k = ks + j
            receding.append(np.abs(p.torque(0, xs[k], bs[k]) - us[k]).max())
            planned.append(np.abs(p.torque(j, xs[k], bs[k]) - us[k]).max())
    assert len(ctl.policies) == len(TAKEN)
    assert min(torque_rms) > 0.1                       # the head is being driven (N m)
    assert max(receding) < 0.1 * min(torque_rms)
    assert max(planned) > 50 * max(receding)
