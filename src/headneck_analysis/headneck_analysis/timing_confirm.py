"""A timed fit confirmed in the nonlinear closed loop (ROS-free).

``fit --published NAME --timing`` fits on the linear loop with timing
(:mod:`headneck_analysis.timed_loop`). :func:`confirm` runs the fitted settings file (weights
and ``timing:`` section) in the offline loop of the stack: the nonlinear RTI MPC with
neuromuscular timing (:class:`headneck_mpc.timed.TimedController`) on the nonlinear plant
with its motor path, through the condition's multisine profile (:data:`PROFILES`), and
computes the periodic FRF at the profile's excited lines (:func:`headneck_analysis.metrics.
frf`, first period skipped). It reports

- the largest |gain ratio - 1| and |phase difference| of that FRF against the linear timed
  loop's at every line (how far the fit's linear loop is from the model the stack runs), and
- per published reading the gain ratio and phase difference of the nonlinear FRF at the
  excited line nearest the reading's frequency (the lines of the B8 multisine lie within
  0.03 Hz of the readings).
"""

from pathlib import Path
import time
from typing import Dict, List, Sequence

import numpy as np

from headneck_analysis.published import PublishedFrf
from headneck_common.conventions import HEAD_SIGNALS

PROFILES: Dict[str, str] = {'B8EC': 'ap_0p3_8p0', 'B1EC': 'ap_0p3_1p2'}
"""The shipped multisine profile of each sagittal published condition (its bandwidth)."""


def confirm(settings_file: Path, readings: Sequence[PublishedFrf], body=None) -> List[str]:
    """Summary lines of the nonlinear confirmation of ``settings_file`` (module docstring);
    no lines when the readings' condition has no profile here."""
    from headneck_analysis.experiment import Trial
    from headneck_analysis.fit_published import fit_model
    from headneck_analysis.metrics import frf
    from headneck_analysis.mpc_adapter import weights_from_settings
    from headneck_analysis.simulator import make_controller, simulate
    from headneck_analysis.timed_loop import timed_closed_loop
    from perturbation_player.signals import load_profile
    conditions = sorted({r.condition for r in readings})
    if len(conditions) != 1 or conditions[0] not in PROFILES:
        return []
    profile = load_profile(PROFILES[conditions[0]])
    mpc, dyn, model = fit_model(settings_file, body, timing_ok=True)
    start = time.monotonic()
    d = profile.samples(mpc.dt)
    res = simulate(make_controller('rti', dyn, mpc_config=settings_file), dyn, d)
    if not res.completed:
        return [f'nonlinear confirmation ({profile.name}): the loop left the limits at '
                f't = {res.t[res.stopped_at]:.2f} s']
    trial = Trial(res.t, d, res.signals, profile.name, profile.period,
                  np.asarray(profile.excited_frequencies))
    nl = frf(trial, skip_periods=1)
    lin = timed_closed_loop(model, weights_from_settings(mpc), mpc.horizon, mpc.timing,
                            mpc.torque_reference).frf(nl.freqs)
    gain = phase = 0.0
    for i, k in enumerate(HEAD_SIGNALS):
        ratio = nl.h[k] / lin[:, i]
        gain = max(gain, float(np.max(np.abs(np.abs(ratio) - 1.0))))
        phase = max(phase, float(np.degrees(np.max(np.abs(np.angle(ratio))))))
    lines = [f'nonlinear confirmation: the RTI MPC with timing on the nonlinear plant through '
             f'{profile.name} ({res.t.size} ticks, {time.monotonic() - start:.0f} s with any '
             f'compiling): against the linear timed loop at its {nl.freqs.size} lines, '
             f'|gain ratio - 1| <= {gain:.3f}, |phase difference| <= {phase:.1f} deg',
             '| signal | reading, Hz | line, Hz | gain nonlinear/published | phase nonlinear '
             '- published, deg |', '|---|---|---|---|---|']
    for r in readings:
        sig = r.model_signals[0] if r.model_signals else ''
        if sig not in nl.h:
            continue
        for f, h_pub in zip(r.freqs, r.in_model_units(sig)):
            j = int(np.argmin(np.abs(nl.freqs - f)))
            h = nl.h[sig][j]
            lines.append(f'| {sig} | {f:.3g} | {nl.freqs[j]:.3g} | {abs(h) / abs(h_pub):.3g} | '
                         f'{np.degrees(np.angle(h / h_pub)):+.0f} |')
    return lines
