"""Trunk acceleration from a CSV file, and the writer of that format (ROS-free)."""

from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from headneck_common.csvio import CsvTable, read_table
from perturbation_player.profiles import (
    CHANNELS, check_magnitudes, check_rate, N_CHANNELS, ProfileError, SampledProfile,
    uniform_rate)

UNIT_ALIASES: Dict[str, Tuple[str, ...]] = {
    't': ('s',),
    'ax': ('m/s^2', 'm/s2', 'm s^-2'), 'ay': ('m/s^2', 'm/s2', 'm s^-2'),
    'az': ('m/s^2', 'm/s2', 'm s^-2'),
    'alpha_x': ('rad/s^2', 'rad/s2', 'rad s^-2'), 'alpha_y': ('rad/s^2', 'rad/s2', 'rad s^-2'),
    'alpha_z': ('rad/s^2', 'rad/s2', 'rad s^-2'),
}
"""CSV columns and accepted units (a header cell is ``name`` or ``name [unit]``)."""

CSV_COLUMNS: Tuple[str, ...] = ('t',) + CHANNELS


def load_csv(path: Union[str, Path], rate: Optional[float] = None) -> SampledProfile:
    """Load trunk acceleration from a CSV file.

    Format: optional comment lines starting with '#' (a comment ``# rate: <Hz>`` declares the
    rate, checked against the t column); one header line naming the columns
    ``t,ax,ay,az,alpha_x,alpha_y,alpha_z`` in any order, each optionally with its unit in
    brackets (``t [s]``, ``ax [m/s^2]``, ``alpha_x [rad/s^2]``); then one row per sample:
    t in s, linear acceleration in m/s^2, angular acceleration in rad/s^2, world frame,
    gravity not included. Times must be uniformly spaced; t is shifted to start at 0.

    Args:
        path: the file.
        rate: if given (Hz), the file's rate must equal it.

    Raises:
        ProfileError: naming the file and line (and column) of the first problem: missing or
            unknown column, wrong unit, wrong field count, non-numeric or non-finite value,
            non-increasing or non-uniform time, wrong rate, no data rows, an acceleration beyond
            the bounds of plant and MPC (profiles.check_magnitudes).
    """
    path = Path(path)
    where = str(path)

    def header_check(cells: List[str], lineno: int) -> List[int]:
        names: List[str] = []
        for cell in cells:
            name, unit = cell, None
            if '[' in name:
                name, _, rest = name.partition('[')
                name = name.strip()
                if not rest.endswith(']'):
                    raise ProfileError(f'{where}: line {lineno}: column {cell!r}: '
                                       'unit must be written as name [unit]')
                unit = rest[:-1].strip()
            if name not in UNIT_ALIASES:
                raise ProfileError(f'{where}: line {lineno}: unknown column {name!r} '
                                   f'(expected {",".join(CSV_COLUMNS)})')
            if unit is not None and unit not in UNIT_ALIASES[name]:
                raise ProfileError(f'{where}: line {lineno}: column {name!r}: wrong unit '
                                   f'{unit!r}, expected {UNIT_ALIASES[name][0]}')
            if name in names:
                raise ProfileError(f'{where}: line {lineno}: duplicate column {name!r}')
            names.append(name)
        missing = [c for c in CSV_COLUMNS if c not in names]
        if missing:
            raise ProfileError(f'{where}: line {lineno}: missing column(s) '
                               f'{", ".join(missing)}')
        return [names.index(c) for c in CSV_COLUMNS]

    table = read_table(path, header_check, error=ProfileError)
    declared = _declared_rate(table)
    if table.data.shape[0] == 0:
        raise ProfileError(f'{where}: no data rows after the header')
    t = table.data[:, 0]
    file_rate = uniform_rate(t, where, lambda i: f'line {int(table.lines[i])}')
    check_rate(file_rate, declared, where, 't column vs "# rate:" comment')
    check_rate(file_rate, rate, where, 't column')
    check_magnitudes(table.data[:, 1:], where, lambda i: f'line {int(table.lines[i])}')
    return SampledProfile(path.stem, f'CSV {path.name}', table.data[:, 1:], file_rate, 'csv')


def _declared_rate(table: CsvTable) -> Optional[float]:
    """The rate (Hz) of a ``# rate: <Hz>`` comment before the header (key case-insensitive,
    the first word of the value), None without one; ProfileError naming its line if the value
    is not a number."""
    keys = [k for k in table.meta if k.lower() == 'rate']
    if not keys:
        return None
    key = keys[-1]
    words = table.meta[key].split()
    try:
        return float(words[0] if words else '')
    except ValueError as exc:
        raise ProfileError(f'{table.path}: line {table.meta_lines[key]}: bad rate comment '
                           f'{key + ": " + table.meta[key]!r} '
                           '(expected "# rate: <Hz>")') from exc


def write_csv(path: Union[str, Path], d: np.ndarray, rate: float) -> None:
    """Write samples d (n, 6) at ``rate`` (Hz) in the format :func:`load_csv` reads (with units
    and a rate comment); values with 17 significant digits (exact round trip of float64)."""
    d = np.asarray(d, dtype=float)
    if d.ndim != 2 or d.shape[1] != N_CHANNELS:
        raise ValueError(f'd must have shape (n, {N_CHANNELS}), got {d.shape}')
    units = ['s'] + [UNIT_ALIASES[c][0] for c in CHANNELS]
    with open(path, 'w', newline='') as fh:
        fh.write(f'# rate: {rate:.17g}\n')
        fh.write(','.join(f'{c} [{u}]' for c, u in zip(CSV_COLUMNS, units)) + '\n')
        for k, row in enumerate(d):
            fh.write(','.join([f'{k / rate:.17g}'] + [f'{v:.17g}' for v in row]) + '\n')
