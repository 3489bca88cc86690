"""One reader for the numeric CSV files of the stack (trial CSVs, IMU CSVs, the player's trunk
acceleration CSVs; ROS-free).

A file is: optional ``# key: value`` comment lines (metadata, before the header; other ``#``
lines are skipped), one header line of comma-separated column names, then rows of numbers,
one per line (blank lines skipped). What spreadsheets write is accepted: a UTF-8 byte-order
mark, CRLF line ends and double-quoted header cells. The caller checks the header (names,
units) and says which columns it needs; the rows are parsed with ``numpy.loadtxt`` (the same
correctly rounded decimal-to-binary conversion as ``float()``). Every problem is raised as the
caller's :class:`~headneck_common.user_input.UserInputError` subclass with one line naming the
file and the line (1-based) and column: ``path:LINE: column C (name): 'abc' is not a number``.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Type, Union

import numpy as np

from headneck_common.user_input import one_line, UserInputError

HeaderCheck = Callable[[List[str], int], Sequence[int]]
"""Called with the header cells (stripped) and the header's line number; returns the indices of
the columns to parse, or raises the caller's error naming the column."""


@dataclass
class CsvTable:
    """The numbers of a CSV file.

    Attributes:
        path: the file.
        meta: ``# key: value`` lines before the header (key and value stripped).
        meta_lines: line number (1-based) of each ``meta`` key, for the caller's messages.
        header: the header cells, stripped.
        header_line: line number of the header (1-based).
        columns: the header indices that were parsed, in the caller's order.
        data: (rows, len(columns)) float64, every value finite.
        lines: (rows,) line number (1-based) of each row.
        line_count: lines in the file.
    """

    path: Path
    meta: Dict[str, str]
    meta_lines: Dict[str, int]
    header: List[str]
    header_line: int
    columns: Tuple[int, ...]
    data: np.ndarray
    lines: np.ndarray
    line_count: int

    def where(self, row: int, column: Optional[int] = None) -> str:
        """``path:LINE`` of data row ``row`` (with ``: column C (name)`` for the index
        ``column`` into :attr:`columns`), for the caller's own checks (e.g. the time axis)."""
        out = f'{self.path}:{int(self.lines[row])}'
        if column is not None:
            c = self.columns[column]
            out += f': column {c + 1} ({self.header[c]})'
        return out


def _unquote(cell: str) -> str:
    """A header cell without the double quotes a spreadsheet may put around it."""
    if len(cell) >= 2 and cell[0] == cell[-1] == '"':
        return cell[1:-1].replace('""', '"').strip()
    return cell


def read_table(path: Union[str, Path], header_check: HeaderCheck,
               error: Type[UserInputError] = UserInputError, comments: bool = True,
               exact_fields: bool = True) -> CsvTable:
    """Read the CSV file ``path`` (format in the module docstring).

    Args:
        header_check: checks the header, returns the columns to parse (see
            :data:`HeaderCheck`).
        error: the error type raised (a UserInputError subclass of the caller's domain).
        comments: treat lines starting with ``#`` as comments (metadata before the header);
            False: such a line is the header or a row like any other.
        exact_fields: every row has as many fields as the header; False: at least as many
            (extra fields ignored).

    Raises:
        error: the file cannot be read, has no header, a row has the wrong number of fields,
            a parsed value is not a number or not finite (named: file, line, column).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8-sig')   # a byte-order mark (Excel) dropped
    except FileNotFoundError:
        raise error(f'{path}: cannot read (no such file)') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f'{path}: cannot read ({one_line(exc)})') from None
    lines = text.splitlines()
    meta: Dict[str, str] = {}
    meta_lines: Dict[str, int] = {}
    header: Optional[List[str]] = None
    header_line = 0
    for i, raw in enumerate(lines, start=1):
        s = raw.strip()
        if not s:
            continue
        if comments and s.startswith('#'):
            if ':' in s:
                key, value = s[1:].split(':', 1)
                meta[key.strip()] = value.strip()
                meta_lines[key.strip()] = i
            continue
        header, header_line = [_unquote(c.strip()) for c in s.split(',')], i
        break
    if header is None:
        raise error(f'{path}:{len(lines) + 1}: empty file (no header line)')
    columns = tuple(header_check(header, header_line))
    rows: List[List[str]] = []
    row_lines: List[int] = []
    for i in range(header_line + 1, len(lines) + 1):
        s = lines[i - 1].strip()
        if not s or (comments and s.startswith('#')):
            continue
        rows.append(s.split(','))
        row_lines.append(i)
    data = np.empty((0, len(columns)))
    problem = False
    if any(len(r) != len(header) if exact_fields else len(r) < len(header) for r in rows):
        problem = True
    elif rows:
        try:
            data = np.loadtxt([','.join(r[c] for c in columns) for r in rows], delimiter=',',
                              comments=None, dtype=np.float64, ndmin=2)
        except ValueError:
            problem = True
        else:
            problem = not bool(np.all(np.isfinite(data)))
    if problem:
        # the numpy pass found something wrong: name the first bad row in file order
        for r, line in zip(rows, row_lines):
            _check_row(r, line, header, columns, exact_fields, path, error)
        raise error(f'{path}: rows {row_lines[0]}-{row_lines[-1]}: cannot be read as numbers')
    return CsvTable(path, meta, meta_lines, header, header_line, columns,
                    data.reshape(-1, len(columns)), np.asarray(row_lines, dtype=np.int64),
                    len(lines))


def _check_row(cells: List[str], line: int, header: List[str], columns: Tuple[int, ...],
               exact_fields: bool, path: Path, error: Type[UserInputError]) -> None:
    """Raise ``error`` for the first problem of one row (only called after a failed pass)."""
    if len(cells) != len(header) if exact_fields else len(cells) < len(header):
        raise error(f'{path}:{line}: {len(cells)} fields, the header has {len(header)}')
    for c in columns:
        cell = cells[c].strip()
        try:  # the conversion of the numpy pass, one cell (float() also takes e.g. '1_0')
            if not cell:
                raise ValueError('empty')
            v = float(np.loadtxt([cell], delimiter=',', comments=None, dtype=np.float64))
        except ValueError:
            raise error(f'{path}:{line}: column {c + 1} ({header[c]}): {cell!r} is not a '
                        'number') from None
        if not math.isfinite(v):
            raise error(f'{path}:{line}: column {c + 1} ({header[c]}): {cell!r} is not '
                        'finite')
