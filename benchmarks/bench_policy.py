"""Policy ticks offline: how much of the head response survives ticks without a fresh command.

The one offline closed loop (headneck_mpc.simulate.run_closed_loop) of a perturbation profile,
delay-free RTI MPC of config/mpc_b8ec_untimed_fit.yaml (the timed MPC's policy has no feedback
gains, headneck_mpc.timed), once with a fresh command at every tick (the baseline) and then
with a seeded fraction of the ticks "missed" in bursts: on a missed tick the MPC does not run
and the torque is the newest policy (headneck_plant.policy, 25 steps) evaluated at the loop's
state and base input, as the real-time plant does on a deadline miss, by each law
(``receding``: the first row at every step, the plant's default; ``plan``: row j). Figures per
law and burst length: head-pitch and X_RH VAF (%) against the baseline over the whole run after
the first 2 s, and the largest torque difference (N m) at the missed ticks against the baseline
(not the same states once the runs part, so an upper bound of the law's own error). No ROS and
no clock: the same figures on every machine.

    python benchmarks/bench_policy.py [--seconds 30] [--rate 0.01] [--bursts 1 5 10 20 24]
"""

import time
from typing import Any, Dict, Optional

import numpy as np

import benchlib
from headneck_analysis.metrics import vaf
from headneck_analysis.simulator import load_profile, make_controller
from headneck_common.resources import config_path
from headneck_common.conventions import N_JOINT_STATE, N_STATE, NS_PER_S, TICK_DT
from headneck_mpc.simulate import run_closed_loop
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_plant.loop_settings import PlantSettings
from headneck_plant.policy import make_policy, POLICY_LAWS, PolicyFollower

DT_NS = int(round(TICK_DT * NS_PER_S))
STEPS = 25
"""Policy steps, the MPC node's default policy_steps (= the horizon of config/mpc.yaml)."""
SKIP_S = 2.0
"""s at the start left out of the VAF (the profile's fade-in)."""
SEED = 11


class MissedTicks:
    """A controller for run_closed_loop that, on the ticks of ``missed``, answers with the
    newest policy by ``law`` (no make_step, no prepare) and counts them."""

    def __init__(self, controller: Any, dynamics: Dynamics, missed: np.ndarray,
                 law: str) -> None:
        self.inner, self.dyn, self.missed = controller, dynamics, missed
        self.follower = PolicyFollower(DT_NS, PlantSettings().max_torque, law)
        self.k = -1
        self.policy_ticks = 0
        self.held_ticks = 0
        self._last = np.zeros(6)

    def make_step(self, x: np.ndarray, d: np.ndarray,
                  d_preview: Optional[np.ndarray] = None) -> np.ndarray:
        self.k += 1
        tick = self.k * DT_NS
        if self.missed[self.k]:
            got = self.follower.torque(tick, x[:N_JOINT_STATE],
                                       np.asarray(self.dyn.base_input(x, d)).ravel())
            if got is None:
                self.held_ticks += 1
                return self._last
            self.policy_ticks += 1
            return got[1]
        self._last = np.asarray(self.inner.make_step(x, d, d_preview), dtype=float).ravel()
        p = self.inner.policy()
        if p is not None:
            st = self.inner.settings
            self.follower.offer(make_policy(tick - p.age * DT_NS, DT_NS, p.u, p.x, p.K,
                                            st.tau_min, st.tau_max, STEPS, p.Kb, p.b_plan),
                                tick, 0)
        return self._last

    def prepare(self) -> None:
        if not self.missed[self.k]:
            self.inner.prepare()


def missed_mask(n: int, rate: float, burst: int, skip: int) -> np.ndarray:
    """Seeded: about ``rate`` of ``n`` ticks missed, in bursts of ``burst``, none before
    ``skip``."""
    rng = np.random.default_rng(SEED)
    mask = np.zeros(n, dtype=bool)
    for s in np.flatnonzero(rng.random(n) < rate / burst):
        mask[s:s + burst] = True
    mask[:skip] = False
    return mask


def main(argv=None) -> None:
    p = benchlib.parser(__doc__)
    benchlib.add_profile(p)
    p.add_argument('--seconds', type=float, default=30.0, help='s of the profile')
    p.add_argument('--rate', type=float, default=0.01, help='fraction of ticks missed')
    p.add_argument('--bursts', type=int, nargs='+', default=[1, 5, 10, 20, 24],
                   help='consecutive missed ticks per burst')
    benchlib.add_output(p, 'bench_policy')
    args = p.parse_args(argv)
    dyn = Dynamics(load_body(default_body_path()))
    d = load_profile(args.profile).samples(TICK_DT)[:int(round(args.seconds / TICK_DT))]
    skip = int(round(SKIP_S / TICK_DT))
    t0 = time.perf_counter()
    untimed = config_path('mpc_b8ec_untimed_fit.yaml', 'headneck_mpc')
    base = run_closed_loop(make_controller('rti', dyn, mpc_config=untimed), dyn,
                           np.zeros(N_STATE), d)
    out: Dict[str, Any] = {
        'profile': args.profile, 'seconds': args.seconds, 'rate': args.rate,
        'steps': STEPS, 'seed': SEED,
        'baseline_head_pitch_rms_deg': float(np.degrees(np.sqrt(np.mean(
            base.head_pitch[skip:] ** 2)))),
        'baseline_wall_s': base.wall_time, 'runs': {}}
    for law in POLICY_LAWS:
        for burst in args.bursts:
            mask = missed_mask(len(d), args.rate, burst, skip)
            ctl = MissedTicks(make_controller('rti', dyn, mpc_config=untimed), dyn, mask, law)
            res = run_closed_loop(ctl, dyn, np.zeros(N_STATE), d)
            done = res.stopped_at is None
            du = np.abs(res.u[mask] - base.u[mask]) if mask.any() else np.zeros(1)
            run = {'missed_ticks': int(mask.sum()), 'policy_ticks': ctl.policy_ticks,
                   'held_ticks': ctl.held_ticks, 'completed': done,
                   'vaf_pitch_pct': vaf(base.head_pitch[skip:], res.head_pitch[skip:]),
                   'vaf_x_rh_pct': vaf(base.head_x[skip:], res.head_x[skip:]),
                   'max_torque_diff_nm': float(np.nanmax(du))}
            out['runs'][f'{law}_burst{burst}'] = run
            print(f'[bench_policy] {law} burst {burst}: {run}', flush=True)
    out['total_s'] = time.perf_counter() - t0
    benchlib.save(out, args.output, default=float)


if __name__ == '__main__':
    main()
