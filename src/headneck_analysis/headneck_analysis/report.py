"""Validation report: model vs experiment plots like the paper's Figs. 3 and 4, and a summary.

ROS-free (matplotlib, Agg backend). For each trial pair it writes

- ``<name>_x.png``: head x displacement and x velocity relative to trunk: time traces, gain,
  phase and coherence at the excited lines (Fig. 3);
- ``<name>_pitch.png``: head pitch and pitch rate, the same panels (Fig. 4);
- ``report.md``: VAF per signal (%) and the eight FRF objectives.

CLI (``report``)::

    report --experiment exp.csv --model run.csv [--label ap_0p3_2p0] --out report_dir
    report --bag runs/X/bag [--experiment exp.csv] [--profile ap_0p3_2p0] --out report_dir
    report --published happee2017_b8ec [--body body.yaml[:w.yaml] ...] [--weights w.yaml]
        --out report_dir

``--published NAME`` (repeatable; a reading, a set prefix, a condition such as B1EC, ``all``
or a CSV path, :func:`headneck_analysis.published.load_published`) overlays published FRF
readings on the gain and phase panels, converted to the model's units (per m/s^2 of trunk
acceleration). Without ``--experiment``/``--model``/``--bag`` it writes ``published.png`` and
``published.md``: the linearized FRF (bounds inactive) of the MPC of config/mpc.yaml (or
``--body`` / ``--weights``) against the readings, with the gains at 0.3, 1, 2.5 and 8 Hz, and
per condition at the readings' own frequencies the gain ratio and phase difference (printed,
and in ``published_comparison.csv`` and ``published_bode.png``,
:mod:`headneck_analysis.published_compare`).

Inputs are trial CSVs (:mod:`headneck_analysis.experiment`) or MCAP bags (``.mcap`` / a bag
directory); a simulator ``.npz`` needs ``simulate --out run.csv`` instead.

From a recorded trial (``--bag``): the bag's head response (the stack's model) is compared
with a reference. With ``--experiment`` that is the experiment CSV (same rate, both cut to
the shorter). Without it (our choice) the reference is the OFFLINE SIMULATION of the same
perturbation: the bag's recorded /trunk/accel samples replayed from rest through
headneck_analysis.simulator with the RTI MPC of config/mpc.yaml. A lockstep trial must match it
to round-off (VAF 100 %); a real-time trial shows what deadline misses and jitter cost.
The multisine period and lines (needed for the FRF and coherence) come from ``--profile``,
else from the installed perturbation profile whose samples match the recorded perturbation
(:func:`match_profile`); the compared window is that profile's analysis window (whole
periods after its fade-in), shifted to where the profile starts in the bag.

Longer than ~400 lines because it is one thing: the report a user reads, from its inputs (CSV
pair, bag, published readings) to its figures and report.md; the computations it shows live
elsewhere (metrics, published, sickness, simulator).
"""

import argparse
from pathlib import Path
import sys
from typing import Any, List, Optional, Sequence, Tuple

import matplotlib
import matplotlib.ticker
import numpy as np

from headneck_analysis.experiment import read_csv, read_mcap, Trial
from headneck_analysis.metrics import compare, Comparison, FRF_OBJECTIVES
from headneck_analysis.sickness_cli import sickness_section
from headneck_analysis.published import (
    comparison_rows, F_REPORT, load_published, model_frf, PublishedFrf, PublishedFrfError)
from headneck_analysis.published_compare import comparison_section, reading_frequencies
from headneck_analysis.report_reference import (  # noqa: F401 (offline_reference re-exported)
    bag_timing_mismatch, kept_up, MIN_OFFLINE_VAF, offline_reference, recorded_mpc_settings)
from headneck_common.conventions import HEAD_UNITS
from headneck_common.user_input import one_line, run_cli, UserInputError
from perturbation_player.signals import ProfileError

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)

LABELS = {'x_rh': 'head x displacement rel. trunk', 'v_rh': 'head x velocity rel. trunk',
          'pitch': 'head pitch rel. trunk', 'pitch_rate': 'head pitch rate rel. trunk'}
"""Axis titles of the head signals."""

FREQ_TICKS = (0.3, 0.5, 1.0, 2.0, 4.0, 8.0)
EXIT_NOT_KEPT_UP = 3
"""Exit code of ``report --bag`` for such a trial (as launch_trial's for one that missed too
many deadlines)."""
"""Labelled frequency ticks, Hz (the paper's band edges; plain numbers, not 3x10^-1)."""


PUBLISHED_STYLE = dict(marker='D', ls='--', color='tab:green', ms=4)
"""Matplotlib style of the published readings."""


def _phase_near(phase_deg: np.ndarray, freqs: np.ndarray, ref_freqs: np.ndarray,
                ref_phase_deg: np.ndarray) -> np.ndarray:
    """``phase_deg`` unwrapped and shifted by a multiple of 360 deg so that its first point
    lies within 180 deg of the reference curve at the nearest frequency (comparable branch)."""
    ph = np.degrees(np.unwrap(np.radians(phase_deg)))
    if ref_freqs.size == 0:
        return ph
    j = int(np.argmin(np.abs(np.log(ref_freqs / freqs[0]))))
    return ph - 360.0 * np.round((ph[0] - ref_phase_deg[j]) / 360.0)


def overlay_published(ax_gain: Any, ax_phase: Any, signal: str,
                      published: Sequence[PublishedFrf], ref_freqs: np.ndarray,
                      ref_phase_deg: np.ndarray) -> None:
    """Plot the readings that convert to ``signal`` on a gain and a phase axis."""
    for r in published:
        if signal not in r.model_signals:
            continue
        h = r.in_model_units(signal)
        ax_gain.loglog(r.freqs, np.abs(h), label=f'published: {r.name}', **PUBLISHED_STYLE)
        ax_phase.semilogx(r.freqs, _phase_near(np.degrees(np.angle(h)), r.freqs, ref_freqs,
                                               ref_phase_deg),
                          label=f'published: {r.name}', **PUBLISHED_STYLE)


def figure(exp: Trial, mod: Trial, cmp: Comparison, pair: Tuple[str, str], title: str,
           path: Path, labels: Tuple[str, str] = ('experiment', 'model'),
           published: Sequence[PublishedFrf] = ()) -> Path:
    """One 4-row x 2-column figure (time, gain, phase, coherence) for two signals;
    ``labels`` name the reference (``exp``) and the model curves; ``published`` readings are
    overlaid on the gain and phase panels (:func:`overlay_published`)."""
    le, lm = labels
    fig, axes = plt.subplots(4, 2, figsize=(12, 11), constrained_layout=True)
    a, b = cmp.window
    t = exp.t[a:b] - exp.t[a]
    fe, fm = cmp.frf_exp, cmp.frf_mod
    for col, k in enumerate(pair):
        unit = HEAD_UNITS[k]
        ax = axes[0, col]
        ax.plot(t, exp.signals[k][a:b], color='0.3', lw=0.8, label=le)
        ax.plot(t, mod.signals[k][a:b], color='tab:red', lw=0.8, label=lm)
        ax.set(title=f'{LABELS[k]} (VAF {cmp.vaf[k]:.1f} %)', xlabel='time (s)',
               ylabel=f'{k} ({unit})')
        ax.legend(loc='upper right')
        ax = axes[1, col]
        ax.loglog(fe.freqs, np.abs(fe.h[k]), 'o-', color='0.3', ms=3, label=le)
        ax.loglog(fm.freqs, np.abs(fm.h[k]), 's-', color='tab:red', ms=3, label=lm)
        ax.set(title='gain', xlabel='frequency (Hz)', ylabel=f'gain ({unit} per m/s$^2$)')
        ax.legend()
        ax = axes[2, col]
        ax.semilogx(fe.freqs, np.degrees(np.unwrap(np.angle(fe.h[k]))), 'o-', color='0.3',
                    ms=3, label=le)
        mod_phase = np.degrees(np.unwrap(np.angle(fm.h[k])))
        ax.semilogx(fm.freqs, mod_phase, 's-', color='tab:red', ms=3, label=lm)
        ax.set(title='phase', xlabel='frequency (Hz)', ylabel='phase (deg)')
        overlay_published(axes[1, col], ax, k, published, fm.freqs, mod_phase)
        axes[1, col].legend()
        ax.legend()
        ax = axes[3, col]
        ax.semilogx(fe.freqs, fe.coherence[k], 'o-', color='0.3', ms=3, label=le)
        ax.semilogx(fm.freqs, fm.coherence[k], 's-', color='tab:red', ms=3, label=lm)
        ax.set(title='coherence (trunk accel x -> signal)', xlabel='frequency (Hz)',
               ylabel='coherence (-)', ylim=(0.0, 1.05),
               xlim=(fe.freqs.min() * 0.9, fe.freqs.max() * 1.1))
        if not np.any(np.isfinite(fe.coherence[k])):
            ax.text(0.5, 0.5, 'coherence needs >= 2 periods in the window', ha='center',
                    transform=ax.transAxes)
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


def write_report(pairs: Sequence[Tuple[str, Trial, Trial]], out: Path, skip_periods: int = 1,
                 labels: Tuple[str, str] = ('experiment', 'model'),
                 notes: Sequence[str] = (), published: Sequence[PublishedFrf] = ()) -> Path:
    """Plots and ``report.md`` for (label, reference, model) pairs in directory ``out``;
    ``labels`` name the reference and model curves, ``notes`` are extra Markdown lines,
    ``published`` readings are overlaid on the FRF panels."""
    out.mkdir(parents=True, exist_ok=True)
    lines: List[str] = ['# headneck validation report', '', *notes, '',
                        f'Reference: {labels[0]}; model: {labels[1]}.', '',
                        f'Steady window: after {skip_periods} transient period(s). VAF = (1 - '
                        'var(y_exp - y_mod) / var(y_exp)) x 100 %.', '',
                        '| trial | VAF x_rh % | VAF v_rh % | VAF pitch % | VAF pitch rate % |',
                        '|---|---|---|---|---|']
    objs: List[str] = []
    for label, exp, mod in pairs:
        cmp = compare(exp, mod, skip_periods)
        figure(exp, mod, cmp, ('x_rh', 'v_rh'), f'{label}: head x (cf. paper Fig. 3)',
               out / f'{label}_x.png', labels, published)
        figure(exp, mod, cmp, ('pitch', 'pitch_rate'), f'{label}: head pitch (cf. Fig. 4)',
               out / f'{label}_pitch.png', labels, published)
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
    if published:
        lines += ['', 'Published readings overlaid (green, converted to per m/s^2 of trunk '
                  'acceleration): ' + ', '.join(f'`{r.name}` ({r.meta.get("source", "")[:60]}'
                                                '...)' for r in published)]
    path = out / 'report.md'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


PUBLISHED_GRID = np.geomspace(0.1, 10.0, 70)
"""Hz: frequency grid of the model curve in the published-only report (ours: spans the
readings, 0.12-8 Hz)."""


def _body_and_weights(entry: Optional[Path]) -> Tuple[Optional[Path], Optional[Path]]:
    """``BODY`` or ``BODY:WEIGHTS`` of ``report --body`` -> (body YAML, its own weights YAML)."""
    if entry is None:
        return None, None
    text = str(entry)
    if ':' in text:
        body, own = text.split(':', 1)
        return Path(body), Path(own)
    return Path(text), None


MODEL_COLOURS = ('tab:red', 'tab:blue', 'tab:purple', 'tab:orange')
"""Colours of the model curves of the published-only report, one per body (cycled)."""


def published_report(published: Sequence[PublishedFrf], out: Path,
                     bodies: Sequence[Optional[Path]] = (None,),
                     weights: Optional[Path] = None) -> Path:
    """``published.png`` and ``published.md`` in ``out``: the linearized FRF of the MPC of
    config/mpc.yaml with each body of ``bodies`` (None: the MPC settings' body; ``weights``
    YAML overrides the weights and its ``timing:`` section the timing, zero without one)
    against the readings, gain and phase of every head signal in one figure; the table gives
    gains and phases at :data:`F_REPORT` (readings interpolated, log-log). A body whose
    closed loop is unstable is listed as such (no curve)."""
    from headneck_analysis.mpc_adapter import load_weights_yaml
    from headneck_plant.neuromuscular import load_timing_file
    signals = ('pitch', 'pitch_rate', 'x_rh', 'v_rh')
    f4, fr = np.asarray(F_REPORT), reading_frequencies(published)
    models = []          # (label, FRF on the grid, at f4 and at fr (or None), why unstable)
    for entry in bodies:
        body, own = _body_and_weights(entry)
        wfile = own or weights
        w = load_weights_yaml(wfile) if wfile is not None else None
        timing = load_timing_file(wfile) if wfile is not None else None
        label = Path(body).stem if body is not None else 'default body'
        if own is not None:
            label += f' ({Path(own).stem})'
        try:
            both = model_frf(np.concatenate([PUBLISHED_GRID, f4, fr]), body_path=body,
                             weights=w, timing=timing)
        except PublishedFrfError as exc:
            models.append((label, None, None, None, one_line(exc)))
            continue
        cut = np.cumsum([PUBLISHED_GRID.size, f4.size])
        models.append((label, *({k: np.split(v, cut)[i] for k, v in both.items()}
                                for i in range(3)), ''))
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 4, figsize=(18, 7.5), constrained_layout=True)
    for col, k in enumerate(signals):
        unit = HEAD_UNITS[k]
        ph = None
        for i, (label, grid, _, _, _) in enumerate(models):
            if grid is None:
                continue
            colour = MODEL_COLOURS[i % len(MODEL_COLOURS)]
            phase = np.degrees(np.unwrap(np.angle(grid[k])))
            ph = phase if ph is None else ph
            axes[0, col].loglog(PUBLISHED_GRID, np.abs(grid[k]), '-', color=colour, label=label)
            axes[1, col].semilogx(PUBLISHED_GRID, phase, '-', color=colour, label=label)
        overlay_published(axes[0, col], axes[1, col], k, published, PUBLISHED_GRID,
                          ph if ph is not None else np.zeros(PUBLISHED_GRID.size))
        axes[0, col].set(title=f'{LABELS[k]}: gain', xlabel='frequency (Hz)',
                         ylabel=f'gain ({unit} per m/s$^2$)')
        axes[1, col].set(title='phase', xlabel='frequency (Hz)', ylabel='phase (deg)')
        for ax in axes[:, col]:
            ax.grid(True, which='both', alpha=0.3)
            ax.set_xticks(FREQ_TICKS, [f'{f:g}' for f in FREQ_TICKS])
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.legend(fontsize=8)
    fig.suptitle('linearized MPC loop vs published readings, per m/s$^2$ of trunk x '
                 'acceleration')
    fig.savefig(out / 'published.png', dpi=90)
    plt.close(fig)
    lines = ['# Model vs published FRF readings', '',
             f'Model: linearized MPC loop (bounds inactive), weights '
             f'`{weights or "of config/mpc.yaml"}` unless a body names its own, bodies: '
             + ', '.join(f'`{b or "of config/mpc.yaml"}`' for b in bodies) + '. '
             'Gains per m/s^2 of trunk x acceleration (SI: rad, rad/s, m, m/s); readings '
             'interpolated log-log (* = extrapolated beyond the reading).', '',
             '| body | reading | signal | f (Hz) | published gain | model gain | '
             'model/published | published phase (deg) | model phase (deg) |',
             '|---|---|---|---|---|---|---|---|---|']
    for label, _, at_f4, _, why in models:
        if at_f4 is None:
            lines.append(f'| {label} | unstable closed loop: {why} | | | | | | | |')
            continue
        for r in comparison_rows(published, at_f4, f4):
            star = '*' if r['extrapolated'] else ''
            lines.append(f'| {label} | {r["reading"]} | {r["signal"]} | '
                         f'{r["frequency_hz"]:g}{star} | {r["published_gain"]:.4g} | '
                         f'{r["model_gain"]:.4g} | {r["gain_ratio"]:.3g} | '
                         f'{r["published_phase_deg"]:.0f} | {r["model_phase_deg"]:.0f} |')
    stable = [m for m in models if m[1] is not None]
    section = comparison_section(published, [(m[0], m[3]) for m in stable], fr,
                                 [(m[0], m[1]) for m in stable], PUBLISHED_GRID, out)
    print('\n'.join(section))
    lines += section
    for pr in published:
        lines += ['', f'## {pr.name}', '']
        lines += [f'- {k}: {v}' for k, v in pr.meta.items()]
    lines += ['', 'Figure: `published.png`.']
    path = out / 'published.md'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def _load(path: Path) -> Trial:
    if path.suffix == '.mcap' or path.is_dir():
        return read_mcap(path)
    return read_csv(path)


PROFILE_DIR_PROBE = 'ap_0p3_2p0'
"""A profile name used only to locate the installed profiles directory (perturbation_player
has no listing function)."""

MATCH_TOL = 1e-9
"""m/s^2: recorded and profile samples are the same float64 values (CDR keeps doubles), so a
match is exact to round-off (ours)."""


def _first_active(d: np.ndarray) -> int:
    nz = np.nonzero(np.any(d != 0.0, axis=1))[0]
    return int(nz[0]) if nz.size else -1


def match_profile(d: np.ndarray, dt: float) -> Tuple[Any, int]:
    """(profile, offset): the installed perturbation profile whose samples equal the recorded
    perturbation ``d`` (n, 6) from its first nonzero sample on, and the bag sample index of the
    profile's sample 0. Raises UserInputError if none matches (pass ``--profile``)."""
    from perturbation_player.signals import load_profile, profile_path
    i0 = _first_active(d)
    if i0 < 0:
        raise UserInputError('bag: the recorded perturbation is all zero (no profile to match)')
    for path in sorted(profile_path(PROFILE_DIR_PROBE).parent.glob('*.yaml')):
        prof = load_profile(path)
        ps = prof.samples(dt)
        j0 = _first_active(ps)
        m = min(ps.shape[0] - j0, d.shape[0] - i0)
        if j0 < 0 or m < 10 or i0 - j0 < 0:
            continue
        if np.max(np.abs(ps[j0:j0 + m] - d[i0:i0 + m])) <= MATCH_TOL:
            return prof, i0 - j0
    raise UserInputError('bag: no installed perturbation profile matches the recorded '
                         '/trunk/accel samples; pass --profile NAME')


def bag_report(bag_path: Path, out: Path, experiment: Optional[Path] = None,
               profile: Optional[str] = None, label: Optional[str] = None,
               skip_periods: int = 1, published: Sequence[PublishedFrf] = (),
               mpc_config: Optional[Path] = None) -> Path:
    """Report of a recorded trial (module docstring: reference, profile, window);
    ``published`` readings are overlaid on the FRF panels; ``mpc_config``: the MPC settings
    the trial ran with, for the offline reference (default the installed mpc.yaml)."""
    from perturbation_player.signals import load_profile
    bag = read_mcap(bag_path, name='bag (stack)')
    if profile is not None:
        prof = load_profile(profile)
        j0 = _first_active(prof.samples(bag.dt))
        offset = _first_active(bag.d) - j0
    else:
        prof, offset = match_profile(bag.d, bag.dt)
    if prof.period is None or prof.analysis_window is None:
        raise UserInputError(f'profile {prof.name}: not a multisine (no period/lines for the FRF)')
    p = int(round(prof.period / bag.dt))
    a = offset + int(round(prof.analysis_window[0] / bag.dt))
    whole = (min(offset + int(round(prof.analysis_window[1] / bag.dt)), bag.t.size) - a) // p
    notes = [f'Bag: `{bag_path}`; perturbation profile `{prof.name}` (period {prof.period:g} s, '
             f'{prof.excited_frequencies.size} lines), starting at bag sample {offset}.']
    if whole < 1:
        raise UserInputError(f'bag {bag_path}: no whole period of {prof.name} after its '
                             f'fade-in ({bag.t.size} samples); record a longer trial')
    if whole <= skip_periods:
        notes.append(f'Only {whole} whole period(s) recorded: no transient period skipped, '
                     'coherence undefined with one period.')
        skip_periods = 0
    bag.period, bag.excited = prof.period, prof.excited_frequencies
    if experiment is not None:
        ref = read_csv(experiment)
        ref_label = f'experiment ({experiment.name})'
        n = min(ref.t.size, bag.t.size)
        ref, model = ref.slice(0, n), bag.slice(0, n)
        ref.period, ref.excited = prof.period, prof.excited_frequencies
        a = max(a, 0)
        whole = min(whole, (n - a) // p)
    else:
        if mpc_config is None:
            mpc_config = recorded_mpc_settings(bag_path)
        ref, model = offline_reference(bag, mpc_config), bag
        ref_label = 'offline simulation'
        mismatch = bag_timing_mismatch(bag_path, mpc_config)
        if mismatch is not None:
            notes.append(f'**Timing differs**: {mismatch}.')
        notes.append('Reference: the offline simulation of the recorded perturbation (RTI '
                     f'MPC of {"mpc.yaml" if mpc_config is None else mpc_config}, plant from '
                     'rest); lockstep trials match it to round-off.')
    ref, model = ref.slice(a, a + whole * p), model.slice(a, a + whole * p)
    kept = None if experiment is not None else kept_up(compare(ref, model, skip_periods).vaf)
    if kept is not None:
        notes.append(f'**Did not keep up**: {kept}')
    path = write_report([(label or prof.name, ref, model)], out, skip_periods,
                        (ref_label, 'stack (bag)'), notes, published)
    with path.open('a', encoding='utf-8') as fh:
        fh.write('\n'.join(sickness_section(bag_path, out)) + '\n')
    return path, kept


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``report``."""
    p = argparse.ArgumentParser(prog='report', description=__doc__.split('\n')[0])
    p.add_argument('--bag', type=Path, help='recorded trial (bag directory or .mcap)')
    p.add_argument('--experiment', type=Path, help='trial CSV or MCAP bag')
    p.add_argument('--model', type=Path, help='trial CSV or MCAP bag (without --bag)')
    p.add_argument('--profile', help='perturbation profile of --bag (default: matched)')
    p.add_argument('--label', help='trial label (default: experiment file stem / profile)')
    p.add_argument('--skip-periods', type=int, default=1)
    p.add_argument('--published', action='append', default=[], metavar='NAME',
                   help='overlay published FRF readings (name, set prefix or CSV; repeatable)')
    p.add_argument('--body', type=Path, action='append', default=[],
                   help='body YAML of the published-only report, BODY or BODY:WEIGHTS (its own '
                        'weights YAML); repeatable: one curve each')
    p.add_argument('--weights', type=Path, help='weights YAML of the published-only report')
    p.add_argument('--mpc-config', type=Path,
                   help="--bag: the MPC settings YAML the trial ran with (the offline "
                        "reference's; default: the installed mpc.yaml)")
    p.add_argument('--out', type=Path, required=True, help='output directory')
    args = p.parse_args(argv)
    return run_cli('report', lambda: _run(p, args), errors=(ProfileError,))


def _run(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    published = [r for name in args.published for r in load_published(name)]
    if published and args.bag is None and args.experiment is None and args.model is None:
        try:
            path = published_report(published, args.out, args.body or [None], args.weights)
        except (ValueError, OSError) as exc:
            print(f'report: {one_line(exc)}', file=sys.stderr)
            return 2
        print(f'wrote {path}')
        return 0
    if args.bag is not None:
        if args.model is not None:
            p.error('--model and --bag exclude each other (the bag is the model)')
        try:
            path, kept = bag_report(args.bag, args.out, args.experiment, args.profile,
                                    args.label, args.skip_periods, published, args.mpc_config)
        except (ValueError, RuntimeError) as exc:
            print(f'report: {one_line(exc)}', file=sys.stderr)
            return 2
        print(f'wrote {path}')
        if kept is not None:
            print(f'report: did not keep up: {kept} (exit {EXIT_NOT_KEPT_UP})', file=sys.stderr)
            return EXIT_NOT_KEPT_UP
        return 0
    if args.experiment is None or args.model is None:
        p.error('give --bag, or both --experiment and --model')
    exp, mod = _load(args.experiment), _load(args.model)
    if mod.period is None:
        mod.period, mod.excited = exp.period, exp.excited
    path = write_report([(args.label or args.experiment.stem, exp, mod)], args.out,
                        args.skip_periods, published=published)
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
