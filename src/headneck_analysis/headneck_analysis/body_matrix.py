"""Every shipped body in every shipped profile through the offline closed loop (ROS-free).

Each case is :func:`headneck_analysis.simulator.simulate` of the plant and the RTI MPC of
mpc.yaml (or ``--mpc-config``, its neuromuscular timing in MPC and plant alike) predicting
with the case's body (its weights and torque bounds scaled to the body by ``body_scaling``,
:mod:`headneck_mpc.body_scaling`), from upright rest. The figures per case:
whether the run completed inside the body's limits, the peak head pitch relative to the trunk
(rad, + flexion) and head roll (lower + upper roll joint, rad, + to the left), the peak torque
(N m), and the peak pitch and roll over those of the reference body in the same profile.

CLI (docs/science.md, "Bodies", prints a Markdown table, writes JSON with ``--out``)::

    python -m headneck_analysis.body_matrix [--bodies ...] [--profiles ...]
        [--duration 42] [--mpc-config FILE] [--out matrix.json]
"""

import argparse
from dataclasses import asdict, dataclass
import json
from pathlib import Path
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

from headneck_common.conventions import TICK_DT
from headneck_common.user_input import run_cli

BODIES = ('body_50th_male.yaml', 'body_p05_female.yaml', 'body_p50_male.yaml',
          'body_p95_male.yaml', 'body_two_rod.yaml')
"""The shipped bodies; the first is the reference body of the default weights."""
PROFILES = ('ap_0p3_1p2', 'ap_0p3_2p0', 'ap_0p3_4p0', 'ap_0p3_8p0', 'lat_0p3_4p0', 'braking',
            'lane_change', 'slalom')
"""The shipped profiles of the body check: the four AP multisines, the lateral multisine and
the three manoeuvres."""


@dataclass(frozen=True)
class MatrixRow:
    """One body in one profile.

    Attributes:
        body: body file name.
        profile: profile name.
        seconds: simulated time, s.
        completed: the run stayed inside the body's run-stopping limits.
        pitch_peak_rad: peak |head pitch| relative to the trunk, rad.
        roll_peak_rad: peak |lower + upper roll|, rad.
        tau_peak_nm: peak |joint torque|, N m.
        qp_failures: QPs the MPC failed to solve.
    """

    body: str
    profile: str
    seconds: float
    completed: bool
    pitch_peak_rad: float
    roll_peak_rad: float
    tau_peak_nm: float
    qp_failures: int


def run_case(body_file: str, profile: str, duration: Optional[float] = None,
             mpc_config: Optional[Path] = None) -> MatrixRow:
    """``body_file`` (a shipped body name or a path) riding ``profile`` (cropped to
    ``duration`` s if given) with the MPC settings of ``mpc_config`` (default mpc.yaml)."""
    from headneck_analysis.simulator import load_profile, make_controller, simulate
    from headneck_common.resources import config_path
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.model import load_body
    path = Path(body_file)
    dyn = Dynamics(load_body(path if path.is_file() else config_path(body_file)))
    d = load_profile(profile).samples(TICK_DT)
    if duration is not None:
        d = d[:int(round(duration / TICK_DT))]
    ctrl = make_controller('rti', dyn, mpc_config=mpc_config)
    res = simulate(ctrl, dyn, d)
    n = res.t.size if res.stopped_at is None else res.stopped_at
    pitch = np.abs(res.signals['pitch'][:n])
    roll = np.abs(res.x[:n, 1] + res.x[:n, 4])
    return MatrixRow(path.name, profile, d.shape[0] * TICK_DT, bool(res.completed),
                     float(pitch.max()) if n else float('nan'),
                     float(roll.max()) if n else float('nan'),
                     float(np.abs(res.u[:n]).max()) if n else float('nan'),
                     int(ctrl.stats.qp_failures))


def run_matrix(bodies: Sequence[str] = BODIES, profiles: Sequence[str] = PROFILES,
               duration: Optional[float] = None,
               mpc_config: Optional[Path] = None) -> List[MatrixRow]:
    """:func:`run_case` of every body in every profile (bodies outermost)."""
    return [run_case(b, p, duration, mpc_config) for b in bodies for p in profiles]


def markdown_table(rows: Sequence[MatrixRow], reference: str = BODIES[0]) -> str:
    """Rows as a Markdown table: peaks in degrees and, against ``reference``'s row of the
    same profile, the ratios of the peaks ('-' without a reference row)."""
    ref: Dict[str, MatrixRow] = {r.profile: r for r in rows if r.body == reference}
    out = ['| body | profile | completed | peak pitch (deg) | peak roll (deg) | pitch / ref. '
           '| roll / ref. | peak torque (N m) |', '|---|---|---|---|---|---|---|---|']

    def ratio(a: float, b: Optional[float]) -> str:
        return '-' if b is None or not b > 1e-6 else f'{a / b:.2f}'

    for r in rows:
        rr = ref.get(r.profile)
        out.append(
            f'| {Path(r.body).stem} | {r.profile} | {"yes" if r.completed else "NO"} | '
            f'{np.degrees(r.pitch_peak_rad):.2f} | {np.degrees(r.roll_peak_rad):.2f} | '
            f'{ratio(r.pitch_peak_rad, rr.pitch_peak_rad if rr else None)} | '
            f'{ratio(r.roll_peak_rad, rr.roll_peak_rad if rr else None)} | '
            f'{r.tau_peak_nm:.2f} |')
    return '\n'.join(out)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='body_matrix', description=__doc__.split('\n')[0])
    p.add_argument('--bodies', nargs='+', default=list(BODIES), help='body files')
    p.add_argument('--profiles', nargs='+', default=list(PROFILES), help='profile names')
    p.add_argument('--duration', type=float, help='s, crop of every profile (default: whole)')
    p.add_argument('--mpc-config', type=Path,
                   help='MPC settings file (default: the shipped mpc.yaml)')
    p.add_argument('--out', type=Path, help='JSON of the rows')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point: 0 when every case completed, 1 otherwise, 2 for bad input."""
    from perturbation_player.signals import ProfileError
    args = _parser().parse_args(argv)
    return run_cli('body_matrix', lambda: _run(args), errors=(ProfileError,))


def _run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        from headneck_common.user_input import UserInputError
        raise UserInputError(f'--duration: expected s > 0, got {args.duration}')
    if args.mpc_config is not None:
        from headneck_analysis.mpc_adapter import default_settings
        default_settings(args.mpc_config)  # a bad file fails here, before any case runs
    rows = []
    for b in args.bodies:
        for p in args.profiles:
            rows.append(run_case(b, p, args.duration, args.mpc_config))
            print(f'{b} {p}: {asdict(rows[-1])}', file=sys.stderr, flush=True)
    print(markdown_table(rows))
    if args.out is not None:
        args.out.write_text(json.dumps([asdict(r) for r in rows], indent=1) + '\n',
                            encoding='utf-8')
    return 0 if all(r.completed for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
