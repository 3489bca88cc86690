"""Validation report: model vs experiment plots like the paper's Figs. 3 and 4, and a summary.

ROS-free (matplotlib, Agg backend). For each trial pair it writes

- ``<name>_x.png``: head x displacement and x velocity relative to trunk: time traces, gain,
  phase and coherence at the excited lines (Fig. 3);
- ``<name>_pitch.png``: head pitch and pitch rate, the same panels (Fig. 4);
- ``report.md``: VAF per signal (%) and the eight FRF objectives.

CLI (``report``)::

    report --experiment exp.csv --model run.csv [--label ap_0p3_2p0] --out report_dir

Inputs are trial CSVs (:mod:`headneck_lab.experiment`) or MCAP bags (``.mcap`` / a bag
directory); a simulator ``.npz`` needs ``simulate --out run.csv`` instead.
"""

import argparse
from pathlib import Path
import sys
from typing import List, Optional, Sequence, Tuple

import matplotlib
import matplotlib.ticker
import numpy as np

from headneck_lab.experiment import read_csv, read_mcap, Trial
from headneck_lab.linearized import HEAD_UNITS
from headneck_lab.metrics import compare, Comparison, FRF_OBJECTIVES

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)

LABELS = {'x_rh': 'head x displacement rel. trunk', 'v_rh': 'head x velocity rel. trunk',
          'pitch': 'head pitch rel. trunk', 'pitch_rate': 'head pitch rate rel. trunk'}
"""Axis titles of the head signals."""

FREQ_TICKS = (0.3, 0.5, 1.0, 2.0, 4.0, 8.0)
"""Labelled frequency ticks, Hz (the paper's band edges; plain numbers, not 3x10^-1)."""


def figure(exp: Trial, mod: Trial, cmp: Comparison, pair: Tuple[str, str], title: str,
           path: Path) -> Path:
    """One 4-row x 2-column figure (time, gain, phase, coherence) for two signals."""
    fig, axes = plt.subplots(4, 2, figsize=(12, 11), constrained_layout=True)
    a, b = cmp.window
    t = exp.t[a:b] - exp.t[a]
    fe, fm = cmp.frf_exp, cmp.frf_mod
    for col, k in enumerate(pair):
        unit = HEAD_UNITS[k]
        ax = axes[0, col]
        ax.plot(t, exp.signals[k][a:b], color='0.3', lw=0.8, label='experiment')
        ax.plot(t, mod.signals[k][a:b], color='tab:red', lw=0.8, label='model')
        ax.set(title=f'{LABELS[k]} (VAF {cmp.vaf[k]:.1f} %)', xlabel='time (s)',
               ylabel=f'{k} ({unit})')
        ax.legend(loc='upper right')
        ax = axes[1, col]
        ax.loglog(fe.freqs, np.abs(fe.h[k]), 'o-', color='0.3', ms=3, label='experiment')
        ax.loglog(fm.freqs, np.abs(fm.h[k]), 's-', color='tab:red', ms=3, label='model')
        ax.set(title='gain', xlabel='frequency (Hz)', ylabel=f'gain ({unit} per m/s$^2$)')
        ax.legend()
        ax = axes[2, col]
        ax.semilogx(fe.freqs, np.degrees(np.unwrap(np.angle(fe.h[k]))), 'o-', color='0.3',
                    ms=3, label='experiment')
        ax.semilogx(fm.freqs, np.degrees(np.unwrap(np.angle(fm.h[k]))), 's-', color='tab:red',
                    ms=3, label='model')
        ax.set(title='phase', xlabel='frequency (Hz)', ylabel='phase (deg)')
        ax.legend()
        ax = axes[3, col]
        ax.semilogx(fe.freqs, fe.coherence[k], 'o-', color='0.3', ms=3, label='experiment')
        ax.semilogx(fm.freqs, fm.coherence[k], 's-', color='tab:red', ms=3, label='model')
        ax.set(title='coherence (trunk accel x -> signal)', xlabel='frequency (Hz)',
               ylabel='coherence (-)', ylim=(0.0, 1.05))
        ax.legend(loc='lower left')
        for ax in axes[:, col]:
            ax.grid(True, which='both', alpha=0.3)
        ticks = [f for f in FREQ_TICKS if fe.freqs.min() * 0.9 <= f <= fe.freqs.max() * 1.1]
        for ax in axes[1:, col]:
            ax.set_xticks(ticks, [f'{f:g}' for f in ticks])
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    fig.suptitle(title)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_report(pairs: Sequence[Tuple[str, Trial, Trial]], out: Path, skip_periods: int = 1
                 ) -> Path:
    """Plots and ``report.md`` for (label, experiment, model) pairs in directory ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    lines: List[str] = ['# headneck validation report', '',
                        f'Steady window: after {skip_periods} transient period(s). VAF = (1 - '
                        'var(y_exp - y_mod) / var(y_exp)) x 100 %.', '',
                        '| trial | VAF x_rh % | VAF v_rh % | VAF pitch % | VAF pitch rate % |',
                        '|---|---|---|---|---|']
    objs: List[str] = []
    for label, exp, mod in pairs:
        cmp = compare(exp, mod, skip_periods)
        figure(exp, mod, cmp, ('x_rh', 'v_rh'), f'{label}: head x (cf. paper Fig. 3)',
               out / f'{label}_x.png')
        figure(exp, mod, cmp, ('pitch', 'pitch_rate'), f'{label}: head pitch (cf. Fig. 4)',
               out / f'{label}_pitch.png')
        v = cmp.vaf
        lines.append(f'| {label} | {v["x_rh"]:.1f} | {v["v_rh"]:.1f} | {v["pitch"]:.1f} | '
                     f'{v["pitch_rate"]:.1f} |')
        objs.append(f'| {label} | ' + ' | '.join(f'{cmp.objectives[k]:.3f}'
                                                 for k in FRF_OBJECTIVES) + ' |')
    lines += ['', '## FRF objectives (normalised gain RMSE, phase RMSE in rad)', '',
              '| trial | ' + ' | '.join(FRF_OBJECTIVES) + ' |',
              '|---|' + '---|' * len(FRF_OBJECTIVES)] + objs
    lines += ['', '## Figures', ''] + [f'- {label}: `{label}_x.png`, `{label}_pitch.png`'
                                       for label, _, _ in pairs]
    path = out / 'report.md'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def _load(path: Path) -> Trial:
    if path.suffix == '.mcap' or path.is_dir():
        return read_mcap(path)
    return read_csv(path)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``report``."""
    p = argparse.ArgumentParser(prog='report', description=__doc__.split('\n')[0])
    p.add_argument('--experiment', type=Path, required=True, help='trial CSV or MCAP bag')
    p.add_argument('--model', type=Path, required=True, help='trial CSV or MCAP bag')
    p.add_argument('--label', help='trial label (default: experiment file stem)')
    p.add_argument('--skip-periods', type=int, default=1)
    p.add_argument('--out', type=Path, required=True, help='output directory')
    args = p.parse_args(argv)
    exp, mod = _load(args.experiment), _load(args.model)
    if mod.period is None:
        mod.period, mod.excited = exp.period, exp.excited
    path = write_report([(args.label or args.experiment.stem, exp, mod)], args.out,
                        args.skip_periods)
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
