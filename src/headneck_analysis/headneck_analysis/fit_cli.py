"""The ``fit`` command: MPC weights fitted to experimental trials (ROS-free).

Usage::

    fit --trials exp_1p2.csv exp_2p0.csv ... [--validate other.csv ...] [--config fit.yaml]
        --out fitted_weights.yaml [--checkpoint fit.ckpt.json] [--workers 2] [--no-confirm]

Writes the weights YAML, ``<out>.fit.json`` (the whole result) and
``<out>.identifiability.csv``; the method is in :mod:`headneck_analysis.fitting`.
"""

import argparse
import json
from pathlib import Path
import sys
from typing import Dict, Optional, Sequence


from headneck_analysis.experiment import read_csv
from headneck_common.user_input import run_cli
from headneck_analysis.fitting import (
    confirm_nonlinear, fit, identifiability_table, load_fit_settings)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='fit', description=__doc__.split('\n')[0])
    p.add_argument('--trials', type=Path, nargs='+', required=True, help='trial CSVs to fit')
    p.add_argument('--validate', type=Path, nargs='*', default=(), help='held-out trial CSVs')
    p.add_argument('--config', type=Path, help='fit settings YAML (default config fit.yaml)')
    p.add_argument('--mpc-config', type=Path,
                   help='MPC settings YAML: dt, horizon, substeps (default config mpc.yaml)')
    p.add_argument('--out', type=Path, required=True, help='weights YAML to write')
    p.add_argument('--checkpoint', type=Path, help='JSON checkpoint (resumed if present)')
    p.add_argument('--workers', type=int, help='processes (overrides the config)')
    p.add_argument('--no-confirm', action='store_true', help='skip nonlinear confirmation')
    p.add_argument('--quiet', action='store_true', help='no progress bars')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``fit``: 0, or 2 (bad input, one line on stderr)."""
    args = _parser().parse_args(argv)
    return run_cli('fit', lambda: _run(args))


def _run(args: argparse.Namespace) -> int:
    from dataclasses import replace
    from headneck_analysis.mpc_adapter import write_weights_yaml
    from headneck_common.resources import config_path
    settings = load_fit_settings(args.config or config_path('fit.yaml', 'headneck_analysis'))
    if args.workers is not None:
        settings = replace(settings, workers=args.workers)
    if args.no_confirm:
        settings = replace(settings, confirm=False)
    trials = [read_csv(p) for p in args.trials]
    res = fit(trials, settings, checkpoint=args.checkpoint, progress=not args.quiet,
              mpc_config=args.mpc_config)
    lines = [f'fitted to {", ".join(str(p) for p in args.trials)}',
             f'MPC settings: {json.dumps(res.mpc)}',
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
                                   mpc_config=args.mpc_config)
            lines.append(f'VAF validation (nonlinear): {json.dumps(_round(vv))}')
    table = identifiability_table(res.identifiability)
    lines += ['identifiability:'] + table.splitlines()
    write_weights_yaml(res.weights, args.out, 'headneck fit result\n' + '\n'.join(lines))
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
