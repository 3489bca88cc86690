"""The ``fit`` command: MPC weights fitted to experimental trials (ROS-free).

Usage::

    fit --trials exp_1p2.csv exp_2p0.csv ... [--validate other.csv ...] [--config fit.yaml]
        --out fitted_weights.yaml [--checkpoint fit.ckpt.json] [--workers 2] [--no-confirm]
        [--bounds-from-data] [--timing]
    fit --published happee2017_b8ec [--body body.yaml] [--mpc-config mpc.yaml] --out w.yaml
    fit --published happee2017_b8ec --timing --out timed.yaml
    fit --published LatEC --out lateral.yaml        # head roll: the roll weights

Writes the weights YAML, ``<out>.fit.json`` (the whole result) and
``<out>.identifiability.csv``; the method is in :mod:`headneck_analysis.fitting`.
"""

import argparse
import json
from pathlib import Path
import sys
from typing import Dict, Optional, Sequence

import yaml

from headneck_analysis.experiment import read_csv
from headneck_analysis.fitting import (
    confirm_nonlinear, fit, identifiability_table, load_fit_settings)
from headneck_common.user_input import run_cli, UserInputError


def res_timing(res):
    """The NeuromuscularTiming of a FitResult (zero without a timing fit: the model fitted)."""
    from headneck_plant.neuromuscular import NeuromuscularTiming
    return NeuromuscularTiming() if res.timing is None else NeuromuscularTiming(**res.timing)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='fit', description=__doc__.split('\n')[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument('--trials', type=Path, nargs='+', help='trial CSVs to fit')
    src.add_argument('--published', metavar='NAME',
                     help='fit to published FRF readings instead (name or set prefix of '
                          'config/published_frf, or a CSV; headneck_analysis.fit_published)')
    p.add_argument('--body', type=Path,
                   help='with --published: body YAML (default the MPC settings\' body)')
    p.add_argument('--timing', action='store_true',
                   help='also fit the neuromuscular timing (total delay, activation) with the '
                        'weights (--published: headneck_analysis.fit_timing; --trials: the '
                        'fit settings\' timing, on the timed linear loop)')
    p.add_argument('--vestibular-delays', type=float, nargs='+', metavar='MS',
                   help='with --published --timing: also try these delays of the sensed trunk '
                        'motion (ms, whole ticks; default: the joint state\'s sensory delay)')
    p.add_argument('--no-global', action='store_true',
                   help='with --published: local least squares from the starts only')
    p.add_argument('--validate', type=Path, nargs='*', default=(), help='held-out trial CSVs')
    p.add_argument('--config', type=Path, help='fit settings YAML (default config fit.yaml)')
    p.add_argument('--mpc-config', type=Path,
                   help='MPC settings YAML: dt, horizon, substeps (default config mpc.yaml '
                   'without its timing)')
    p.add_argument('--out', type=Path, required=True, help='weights YAML to write')
    p.add_argument('--checkpoint', type=Path, help='JSON checkpoint (resumed if present)')
    p.add_argument('--workers', type=int, help='processes (overrides the config)')
    p.add_argument('--no-confirm', action='store_true', help='skip nonlinear confirmation')
    p.add_argument('--bounds-from-data', action='store_true',
                   help="the paper's Eq. 1: bound the pitch angles and rates of both joints by "
                        "the fitted trials' min/max head pitch and rate (written to the "
                        'output and used by the nonlinear confirmation)')
    p.add_argument('--quiet', action='store_true', help='no progress bars')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``fit``: 0, or 2 (bad input, one line on stderr)."""
    args = _parser().parse_args(argv)
    return run_cli('fit', lambda: _run(args))


def _run(args: argparse.Namespace) -> int:
    from dataclasses import replace
    if args.vestibular_delays and not (args.published is not None and args.timing):
        raise UserInputError('--vestibular-delays goes with --published and --timing')
    if args.published is not None:
        from headneck_analysis.fit_published import PublishedFitSettings, run
        from headneck_analysis.published import load_published
        readings = load_published(args.published)
        sagittal = [r for r in readings if {'pitch', 'x_rh'} & set(r.model_signals)]
        if not sagittal and any('roll' in r.model_signals for r in readings):
            if args.timing:
                raise UserInputError('--timing fits head pitch and X_RH readings, '
                                     f'{args.published} holds head roll only')
            from headneck_analysis import fit_lateral
            _, lines = fit_lateral.run(readings, args.out, args.mpc_config, args.body,
                                       PublishedFitSettings(global_search=not args.no_global))
            print('\n'.join(lines))
            return 0
        if args.timing:
            from headneck_analysis import fit_timing
            settings = fit_timing.TimingFitSettings(
                vestibular_delays=fit_timing.vestibular_grid(args.vestibular_delays))
            _, lines = fit_timing.run(readings, args.out, args.mpc_config, args.body,
                                      settings, quiet=args.quiet, confirm=not args.no_confirm)
            print('\n'.join(lines))
            return 0
        _, lines = run(readings, args.out, args.mpc_config, args.body,
                       PublishedFitSettings(global_search=not args.no_global))
        print('\n'.join(lines))
        return 0
    if args.body is not None or args.no_global:
        raise UserInputError('--body and --no-global go with --published')
    from headneck_analysis.mpc_adapter import data_bounds, write_mpc_config, write_weights_yaml
    from headneck_common.resources import config_path
    settings = load_fit_settings(args.config or config_path('fit.yaml', 'headneck_analysis'))
    if args.workers is not None:
        settings = replace(settings, workers=args.workers)
    if args.no_confirm:
        settings = replace(settings, confirm=False)
    if args.timing:
        settings = replace(settings, timing=True)    # validates (controller rti)
    trials = [read_csv(p) for p in args.trials]
    mpc_config, extra = args.mpc_config, {}
    if args.bounds_from_data:
        # the fast path is the unconstrained linear MPC (the bounds cannot act there); the
        # nonlinear confirmation runs the RTI MPC with them
        extra = data_bounds(trials)
        mpc_config = write_mpc_config(
            extra, args.out.with_suffix('.mpc.yaml'), args.mpc_config,
            'MPC settings of fit --bounds-from-data: '
            f'{args.mpc_config or "mpc.yaml without timing"} with the pitch bounds of the '
            'fitted trials (Eq. 1)')
    res = fit(trials, settings, checkpoint=args.checkpoint, progress=not args.quiet,
              mpc_config=mpc_config)
    lines = [f'fitted to {", ".join(str(p) for p in args.trials)}',
             f'MPC settings: {json.dumps(res.mpc)}',
             f'pitch bounds: {json.dumps(extra) if extra else "as in the MPC settings"}',
             f'times (s): {json.dumps({k: round(v, 1) for k, v in res.times.items()})}',
             f'evaluations: {json.dumps(res.evaluations)}',
             f'VAF fast path: {json.dumps(_round(res.vaf_linear))}']
    if res.vaf_nonlinear:
        lines.append(f'VAF nonlinear: {json.dumps(_round(res.vaf_nonlinear))}')
    if res.vaf_fast_vs_nonlinear:
        lines.append(f'VAF fast path vs nonlinear loop (final weights): '
                     f'{json.dumps(_round(res.vaf_fast_vs_nonlinear))}')
    if args.validate:
        val = [read_csv(p) for p in args.validate]
        if settings.confirm:
            vv = confirm_nonlinear(res.weights, val, settings.controller,
                                   settings.skip_periods, settings.workers,
                                   torque_reference=settings.torque_reference,
                                   mpc_config=mpc_config, timing=res_timing(res))
            lines.append(f'VAF validation (nonlinear): {json.dumps(_round(vv))}')
    table = identifiability_table(res.identifiability)
    lines += ['identifiability:'] + table.splitlines()
    if res.timing is not None:
        lines.insert(1, 'neuromuscular timing (s, the total delay in whole ticks, motor delay '
                     f'fixed): {json.dumps({k: round(v, 6) for k, v in res.timing.items()})}')
    write_weights_yaml(res.weights, args.out, 'headneck fit result\n' + '\n'.join(lines), extra)
    if res.timing is not None:
        with args.out.open('a', encoding='utf-8') as fh:
            fh.write(yaml.safe_dump({'timing': {k: round(v, 6) for k, v in res.timing.items()}},
                                    sort_keys=False))
    summary = args.out.with_suffix('.fit.json')
    summary.write_text(json.dumps(res.summary(), indent=1, default=float), encoding='utf-8')
    csv = args.out.with_suffix('.identifiability.csv')
    csv.write_text('weight,fitted,conditional_factor,marginal_factor\n' + ''.join(
        f'{k},{r["value"]:.6g},{r["conditional_factor"]:.6g},{r["marginal_factor"]:.6g}\n'
        for k, r in res.identifiability.items() if not k.startswith('_')), encoding='utf-8')
    print('\n'.join(lines + [f'wrote {args.out}, {summary}, {csv}']))
    return 0


def _round(d: Dict[str, Dict[str, float]]) -> Dict[str, Dict[str, float]]:
    return {k: {s: round(v, 2) for s, v in row.items()} for k, row in d.items()}


if __name__ == '__main__':
    sys.exit(main())
