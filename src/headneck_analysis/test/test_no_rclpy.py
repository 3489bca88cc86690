"""headneck_analysis imports no rclpy, directly or through what it imports.

A fresh interpreter sets ``sys.modules['rclpy'] = None`` (any ``import rclpy``, also of a
submodule, then raises ImportError) and imports every module of the package, then runs every
import statement written anywhere in the package's sources, the ones inside functions too
(they run later: in a report, a fit, a sweep worker).
"""

import ast
from pathlib import Path
import pkgutil
import subprocess
import sys
import textwrap

import pytest

import headneck_analysis

pytestmark = pytest.mark.process   # each test runs a child interpreter

PACKAGE_DIR = Path(headneck_analysis.__file__).resolve().parent
TIMEOUT = 300.0
"""s: generous bound on importing everything (casadi, scipy, matplotlib, dask)."""

CHILD = textwrap.dedent('''
    import importlib
    import sys
    sys.modules['rclpy'] = None
    try:
        import rclpy  # noqa: F401
    except ImportError:
        pass
    else:
        sys.exit('rclpy still importable: the check would prove nothing')
    failed = []
    for name in sys.argv[1].split(','):
        try:
            importlib.import_module(name)
        except Exception as exc:
            failed.append(f'import {name}: {type(exc).__name__}: {exc}')
    for statement in sys.argv[2].split(';'):
        try:
            exec(statement, {})
        except Exception as exc:
            failed.append(f'{statement}: {type(exc).__name__}: {exc}')
    print('\\n'.join(failed))
    sys.exit(1 if failed else 0)
''')


def package_modules():
    """Dotted names of every module of headneck_analysis."""
    return sorted(f'headneck_analysis.{m.name}'
                  for m in pkgutil.iter_modules([str(PACKAGE_DIR)]))


def import_statements():
    """Every absolute import statement of the package's sources (top level or in a
    function), as source text, each once."""
    out = set()
    for path in sorted(PACKAGE_DIR.glob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), str(path))):
            if isinstance(node, ast.Import) or (isinstance(node, ast.ImportFrom)
                                                and node.level == 0):
                out.add(ast.unparse(node))
    return sorted(out)


def test_the_statement_list_covers_the_lazy_imports():
    statements = import_statements()
    assert 'from headneck_mpc.timed import make_rti' in statements   # in a function
    assert any(s.startswith('from dask.distributed import') for s in statements)
    assert not any('rclpy' in s for s in statements), statements


def test_every_module_imports_without_rclpy():
    modules = package_modules()
    assert {'headneck_analysis.report', 'headneck_analysis.sweep',
            'headneck_analysis.sickness_cli'} <= set(modules)
    out = subprocess.run(
        [sys.executable, '-c', CHILD, ','.join(modules), ';'.join(import_statements())],
        capture_output=True, text=True, timeout=TIMEOUT)
    assert out.returncode == 0, out.stdout + out.stderr
