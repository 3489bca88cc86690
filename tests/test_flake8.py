"""Style as a test (requirements.in: "flake8 ... style check (99 columns) as a test"): flake8
over the sources, tests, benchmarks and scripts of the repository at 99 columns."""

from pathlib import Path

from flake8.api import legacy
import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
CHECKED = ('src', 'tests', 'benchmarks', 'scripts', 'conftest.py')
"""What is checked, relative to the repository root (scripts/ holds shell scripts; a Python
script there is checked too)."""
MAX_LINE_LENGTH = 99
"""Columns (the project's code style)."""


def test_flake8_clean(capsys):
    style = legacy.get_style_guide(max_line_length=MAX_LINE_LENGTH)
    report = style.check_files([str(ROOT / p) for p in CHECKED])
    assert report.total_errors == 0, capsys.readouterr().out   # flake8 printed each finding
