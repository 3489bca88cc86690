"""What changes between weight sets fitted to two conditions (ROS-free): the modulation.

The fits identify responses, not weights (docs/science.md, "What the fits leave open"), so the
comparison is in what the weights do: the first-step feedback of the linear MPC about upright
(headneck_analysis.linearized.lq_gain, u = u_ref - K x - K_b (b - b0) - k_1) restricted to
the two pitch joints: the stiffness block K[i, j] (N m/rad, torque of joint i per angle of
joint j), the damping block K[i, 6 + j] (N m s/rad), the feedforward on the trunk's x
acceleration -(K_b C_bd)[i, 0] (N m per m/s^2, + = pitch torque of the acceleration's sign),
and the modes of the closed anterior-posterior loop (the states trunk x acceleration reaches):
natural frequency (Hz) and damping ratio of each pole, from s = ln(z) / dt.

``python -m headneck_analysis.modulation --fit B8EC=mpc_b8ec_untimed_fit.yaml
--fit B1EC=mpc_b1ec_fit.yaml --out DIR`` writes ``DIR/modulation.md`` (the table) and
``DIR/modulation.png`` (stiffness, damping and the slowest mode per fit); both fits are of the
model without timing (the modulation analysis is the delay-free MPC's feedback).
"""

import argparse
from dataclasses import dataclass
import math
from pathlib import Path
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from headneck_analysis.linear_loop import closed_loop
from headneck_analysis.linearized import LinearModel, lq_gain, MpcWeights
from headneck_common.conventions import JOINT_NAMES, N_Q
from headneck_common.user_input import run_cli, UserInputError

PITCH_JOINTS = ('lower_pitch', 'upper_pitch')


@dataclass(frozen=True)
class LoopProperties:
    """The feedback and closed-loop modes of one weight set.

    Attributes:
        stiffness: (2, 2) N m/rad, rows torque of, columns angle of PITCH_JOINTS.
        damping: (2, 2) N m s/rad, the same for the rates.
        feedforward: (2,) N m per m/s^2 of trunk x acceleration per pitch joint.
        modes: (natural frequency Hz, damping ratio) per oscillatory pole pair and per real
            pole (ratio 1 or more), slowest first.
    """

    stiffness: np.ndarray
    damping: np.ndarray
    feedforward: np.ndarray
    modes: Tuple[Tuple[float, float], ...]


def modes(a: np.ndarray, dt: float) -> Tuple[Tuple[float, float], ...]:
    """(natural frequency Hz, damping ratio) of the discrete poles of ``a`` (step ``dt`` s):
    s = ln(z) / dt, one entry per conjugate pair, slowest first; poles at z = 0 (pure delays
    of the discretization) are left out."""
    out = []
    for z in np.linalg.eigvals(a):
        if abs(z) < 1e-12 or z.imag < -1e-12:
            continue
        s = np.log(complex(z)) / dt
        wn = abs(s)
        out.append((wn / (2.0 * math.pi), -s.real / wn if wn > 0.0 else 1.0))
    return tuple(sorted(out))


def properties(model: LinearModel, weights: MpcWeights, horizon: int,
               torque_reference: str = 'gravity') -> LoopProperties:
    """:class:`LoopProperties` of ``weights`` on ``model``."""
    u_ref = model.u_gravity if torque_reference == 'gravity' else np.zeros(N_Q)
    k, kb, _ = lq_gain(model, weights, horizon, u_ref)
    idx = [JOINT_NAMES.index(j) for j in PITCH_JOINTS]
    cl = closed_loop(model, weights, horizon, torque_reference, order=1)
    reach = cl.reachable([0])
    rates = [N_Q + i for i in idx]
    return LoopProperties(k[np.ix_(idx, idx)].copy(), k[np.ix_(idx, rates)].copy(),
                          -(kb @ model.cbd)[idx, 0], modes(cl.a[np.ix_(reach, reach)],
                                                           model.dt))


def _entries(p: LoopProperties) -> List[Tuple[str, float]]:
    short = [j.split('_')[0] for j in PITCH_JOINTS]
    out = []
    for what, m, unit, per in (('stiffness', p.stiffness, 'N m/rad', 'angle'),
                               ('damping', p.damping, 'N m s/rad', 'rate')):
        for i, a in enumerate(short):
            for j, b in enumerate(short):
                out.append((f'{what} {a} torque per {b} {per}, {unit}', float(m[i, j])))
    for i, a in enumerate(short):
        out.append((f'feedforward {a} torque per trunk x acc., N m/(m/s²)',
                    float(p.feedforward[i])))
    return out


def table_lines(props: Dict[str, LoopProperties]) -> List[str]:
    """Markdown table: one column per fit, rows stiffness, damping, slowest modes."""
    names = list(props)
    out = ['| | ' + ' | '.join(names) + ' |', '|---|' + '---|' * len(names)]
    rows = {n: _entries(props[n]) for n in names}
    for r, (label, _) in enumerate(rows[names[0]]):
        out.append(f'| {label} | ' + ' | '.join(f'{rows[n][r][1]:.3g}' for n in names) + ' |')
    for m in range(3):
        cells = []
        for n in names:
            md = props[n].modes
            cells.append(f'{md[m][0]:.3g} Hz, ζ {md[m][1]:.2f}' if m < len(md) else '')
        out.append(f'| mode {m + 1} (slowest first) | ' + ' | '.join(cells) + ' |')
    return out


def figure(props: Dict[str, LoopProperties], path: Path) -> Path:
    """Bars of the feedback and feedforward entries and the slowest mode per fit."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = list(props)
    fig, ax = plt.subplots(1, 4, figsize=(13, 4), gridspec_kw={'width_ratios': [4, 4, 2, 2]})
    width = 0.8 / len(names)
    groups = (('stiffness, N m/rad', 0, 4), ('damping, N m s/rad', 4, 8),
              ('feedforward, N m/(m/s²)', 8, 10))
    for i, n in enumerate(names):
        e = _entries(props[n])
        for a, (_, lo, hi) in zip(ax, groups):
            a.bar(np.arange(hi - lo) + i * width, [v for _, v in e[lo:hi]], width, label=n)
        ax[3].bar(i, props[n].modes[0][0] if props[n].modes else np.nan, 0.6)
    e = _entries(props[names[0]])
    for a, (what, lo, hi) in zip(ax, groups):
        labels = [lab.split(',')[0].split(' ', 1)[1].replace(' torque per ', '<-')
                  for lab, _ in e[lo:hi]]
        a.set_xticks(np.arange(hi - lo) + 0.4 - width / 2, labels, rotation=30, fontsize=8)
        a.set_ylabel(what)
        a.axhline(0.0, color='k', lw=0.5)
    ax[3].set_xticks(range(len(names)), names)
    ax[3].set_ylabel('slowest closed-loop mode, Hz')
    ax[0].legend()
    fig.suptitle('first-step feedback of the linear MPC per fitted condition')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='modulation', description=__doc__.split('\n\n')[0])
    p.add_argument('--fit', action='append', required=True, metavar='NAME=FILE',
                   help='a weight set: its label and its weights YAML (an mpc: section)')
    p.add_argument('--out', type=Path, required=True, help='directory to write')
    return p


def _fits(specs: Sequence[str]) -> List[Tuple[str, Path]]:
    out = []
    for spec in specs:
        name, sep, file = spec.partition('=')
        if not sep or not name or not file:
            raise UserInputError(f'modulation: --fit {spec!r}: expected NAME=FILE')
        path = Path(file)
        if not path.is_absolute() and not path.exists():
            from headneck_common.resources import config_path
            try:
                path = config_path(file, 'headneck_mpc')
            except FileNotFoundError:
                pass
        if not path.is_file():
            raise UserInputError(f'modulation: --fit {name}: {file}: no such file (here or '
                                 'among the installed MPC configs)')
        from headneck_plant.neuromuscular import refuse_timing, timing_section
        refuse_timing(timing_section(path), f'modulation: --fit {name}: {path}',
                      "the modulation analysis is the delay-free MPC's first-step feedback; "
                      'give a fit without neuromuscular timing')
        out.append((name, path))
    return out


def run(specs: Sequence[str], out: Path) -> Dict[str, LoopProperties]:
    """The command's work: properties per fit, ``out/modulation.md`` and ``.png``."""
    from headneck_analysis.mpc_adapter import default_settings, load_weights_yaml
    from headneck_mpc.ocp import prediction_dynamics
    fits = _fits(specs)
    settings = default_settings(None)
    model = LinearModel(prediction_dynamics(settings), settings.dt, settings.substeps)
    props = {name: properties(model, load_weights_yaml(path), settings.horizon,
                              settings.torque_reference) for name, path in fits}
    out.mkdir(parents=True, exist_ok=True)
    lines = ['# Modulation between fitted conditions', '',
             'Fits: ' + ', '.join(f'{n} = `{p}`' for n, p in fits) + '.', ''] + \
        table_lines(props) + ['', '![stiffness, damping, slowest mode](modulation.png)', '']
    (out / 'modulation.md').write_text('\n'.join(lines), encoding='utf-8')
    figure(props, out / 'modulation.png')
    print('\n'.join(table_lines(props)))
    print(f'modulation: wrote {out / "modulation.md"}, {out / "modulation.png"}')
    return props


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = _parser().parse_args(argv)

    def work() -> int:
        run(args.fit, args.out)
        return 0
    return run_cli('modulation', work)


if __name__ == '__main__':
    sys.exit(main())
