"""The compiled-function cache: one entry per source and flags, compiled once even when two
processes ask at the same time, a truncated entry detected and rebuilt, progress reported
while the compiler works."""

from pathlib import Path
import subprocess
import sys
import textwrap

import casadi as ca
import numpy as np
import pytest

from headneck_common import progress
from headneck_plant.codegen import compile_functions, load_compiled

pytestmark = pytest.mark.process   # each test runs the C compiler as a child process


def _function() -> ca.Function:
    x = ca.SX.sym('x', 3)
    return ca.Function('cache_probe', [x], [ca.sin(x) * 2.0 + x ** 3])


@pytest.fixture
def events():
    seen = []

    def hook(event: str, text: str) -> None:
        seen.append((event, text))

    progress.add_hook(hook)
    yield seen
    progress.remove_hook(hook)


def _check(lib: Path) -> None:
    f = load_compiled(lib, 'cache_probe')
    np.testing.assert_allclose(np.asarray(f([0.1, 0.2, 0.3])).ravel(),
                               np.sin([0.1, 0.2, 0.3]) * 2 + np.array([0.1, 0.2, 0.3]) ** 3)


def test_compiled_once_then_loaded(tmp_path, events):
    lib = compile_functions('cache_probe', [_function()], directory=tmp_path)
    assert [e for e, _ in events] == ['start', 'done']
    assert 'compiling cache_probe' in events[0][1] and 'about' in events[0][1]
    assert lib.with_name(lib.name + '.sha256').is_file()
    events.clear()
    assert compile_functions('cache_probe', [_function()], directory=tmp_path) == lib
    assert events == []     # a whole entry is loaded, not compiled
    _check(lib)


def test_a_truncated_entry_is_rebuilt(tmp_path, events):
    lib = compile_functions('cache_probe', [_function()], directory=tmp_path)
    data = lib.read_bytes()
    lib.write_bytes(data[:len(data) // 2])      # a copy cut off (disk full, killed writer)
    events.clear()
    assert compile_functions('cache_probe', [_function()], directory=tmp_path) == lib
    assert [e for e, _ in events] == ['start', 'done']
    assert lib.read_bytes() == data
    _check(lib)


def test_two_processes_compile_one_entry_once(tmp_path):
    """Both ask for the same entry at once (a compiler slowed to 2 s widens the window):
    one compiles, the other waits on the entry's lock and loads its result."""
    cc = tmp_path / 'slow_cc'
    cc.write_text('#!/bin/sh\nsleep 2\nexec cc "$@"\n')
    cc.chmod(0o755)
    script = textwrap.dedent(f'''
        import casadi as ca
        from headneck_common import progress
        from headneck_plant.codegen import compile_functions, load_compiled
        progress.add_hook(lambda event, text: print(event, flush=True))
        x = ca.SX.sym('x', 3)
        f = ca.Function('cache_probe', [x], [ca.sin(x) * 2.0 + x ** 3])
        lib = compile_functions('cache_probe', [f], directory={str(tmp_path)!r},
                                compiler={str(cc)!r})
        print('lib', lib, float(load_compiled(lib, 'cache_probe')([1, 1, 1])[0]))
    ''')
    procs = [subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    starts = sum(out.split().count('start') for out in outs)
    assert starts == 1, outs
    libs = {line.split()[1] for out in outs for line in out.splitlines()
            if line.startswith('lib ')}
    assert len(libs) == 1
    assert not list(tmp_path.glob('*.tmp')) and not list(tmp_path.glob('*.[0-9]*.c'))


def test_progress_while_the_compiler_works(tmp_path, events):
    """A compiler that works 5 s (a busy child) reports 'running' every PROGRESS_PERIOD s."""
    cc = tmp_path / 'busy_cc'
    cc.write_text('#!/bin/sh\ntimeout 5 sh -c "while :; do :; done"\nexec cc "$@"\n')
    cc.chmod(0o755)
    compile_functions('cache_probe', [_function()], directory=tmp_path, compiler=str(cc))
    kinds = [e for e, _ in events]
    assert kinds[0] == 'start' and kinds[-1] == 'done'
    assert kinds.count('running') >= 1, events
