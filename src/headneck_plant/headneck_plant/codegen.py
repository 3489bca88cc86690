"""Generate C for CasADi functions, compile once with the system compiler, cache, load.

Everything here runs at set-up or start-up, never inside a control tick. The cache key is the
hash of the generated C source plus the compiler flags, so a changed model or flag rebuilds
and an unchanged one loads in milliseconds. The default trial's functions are compiled ahead
by ``precompile`` (headneck_bringup), which both scripts run; a node that still finds an entry
missing reports the compilation through :mod:`headneck_common.progress` (start, every
PROGRESS_PERIOD s while the compiler uses CPU, end).
"""

import fcntl
import hashlib
import os
from pathlib import Path
import platform
import shutil
import subprocess
import tempfile
import time
from typing import Callable, Dict, List, Optional, Sequence

import casadi as ca
import numpy as np

from headneck_common import progress

DEFAULT_CFLAGS = ('-O3', '-march=native', '-fPIC', '-shared')
"""-O3 -march=native: the flags of the fastest variant measured for the real-time iteration
on this 2-core machine (the whole step generated to C: 1.1 ms median per tick, against 2.4 ms
with the QP called from Python). -march=native ties a compiled library to the CPU type."""


class CodegenError(RuntimeError):
    """The C compiler is missing or failed; the message carries its output."""


def cache_dir() -> Path:
    """Compiled-function cache: $HEADNECK_CACHE, else $XDG_CACHE_HOME/headneck, else ~/.cache."""
    env = os.environ.get('HEADNECK_CACHE')
    if env:
        return Path(env)
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'headneck'


def _cpu_tag() -> str:
    """Machine type and CPU model (Linux /proc/cpuinfo; elsewhere the platform's words)."""
    model = platform.processor()
    try:
        with open('/proc/cpuinfo') as f:
            model = next((ln.split(':', 1)[1].strip() for ln in f
                          if ln.startswith('model name')), model)
    except OSError:
        pass  # no /proc (not Linux): platform.processor() stays the tag
    return f'{platform.machine()} {model}'


PROGRESS_PERIOD = 2.0
"""s, our choice: while the compiler runs, a progress line this often (if it used CPU)."""

C_BYTES_PER_S = 40_000.0
"""Compile speed of the generated C with the default flags on a 2-vCPU host (measured: the
MPC preparation's 2.1 MB in 54 s), for the duration announced before a compilation."""


def _tree_cpu_ticks(pid: int) -> int:
    """CPU ticks (user + system) of process ``pid`` and every descendant (Linux /proc; 0
    elsewhere): the compiler driver's work is in its children (cc1, as, ld)."""
    children: Dict[int, List[int]] = {}
    ticks: Dict[int, int] = {}
    try:
        entries = os.listdir('/proc')
    except OSError:
        return 0
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
        except OSError:
            continue    # the process ended meanwhile
        child = int(entry)
        children.setdefault(int(fields[1]), []).append(child)
        ticks[child] = int(fields[11]) + int(fields[12])
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        total += ticks.get(p, 0)
        todo.extend(children.get(p, ()))
    return total


def _run_compiler(cmd: List[str], name: str) -> subprocess.CompletedProcess:
    """Run the compiler; while it works, report progress every PROGRESS_PERIOD s, but only
    when its process tree used CPU since the last report (a hung compiler shows none)."""
    start = time.monotonic()
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True) as proc:
        seen = 0
        try:
            while True:
                try:
                    out, err = proc.communicate(timeout=PROGRESS_PERIOD)
                    break
                except subprocess.TimeoutExpired:
                    used = _tree_cpu_ticks(proc.pid)
                    if used > seen:
                        seen = used
                        progress.report('running',
                                        f'compiling {name}: {time.monotonic() - start:.0f} s')
        except BaseException:   # interrupted (a stop signal): no compiler left behind
            proc.kill()
            raise
        return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _entry_ok(lib: Path) -> bool:
    """A cache entry is whole: the library and its manifest (size and SHA-256 written after
    the library) agree. A missing manifest or one that disagrees (a truncated or foreign
    file) means: rebuild."""
    manifest = lib.with_name(lib.name + '.sha256')
    try:
        size, digest = manifest.read_text().split()
        return lib.stat().st_size == int(size) and _digest(lib) == digest
    except (OSError, ValueError):
        return False


def compile_functions(name: str, functions: Sequence[ca.Function],
                      cflags: Sequence[str] = DEFAULT_CFLAGS,
                      extra_args: Sequence[str] = (), compiler: Optional[str] = None,
                      directory: Optional[Path] = None,
                      patch: Optional[Callable[[str], str]] = None) -> Path:
    """Generate one C file holding ``functions``, compile it to a shared library, return its path.

    The library is cached under ``directory`` by the hash of the source, compiler, CPU type
    and flags. Two processes never compile the same entry at once (an exclusive file lock
    per entry; the second waits and then loads the first one's result); the library is
    written to a temporary name and renamed, then a manifest (size, SHA-256) is written, so a
    truncated or half-written entry is detected and rebuilt.

    Args:
        name: base name of the library.
        functions: CasADi functions (SX or MX) to put into it.
        cflags: compiler flags.
        extra_args: appended after the source (include dirs, libraries to link).
        compiler: C compiler; default $CC or ``cc``.
        directory: cache directory (default :func:`cache_dir`).
        patch: optional ``patch(source) -> source`` applied to the generated C before it is
            hashed and compiled (e.g. completing a solver's generated options).
    """
    compiler = compiler or os.environ.get('CC', 'cc')
    if shutil.which(compiler) is None:
        raise CodegenError(f'C compiler {compiler!r} not found (install gcc or set CC)')
    directory = Path(directory) if directory is not None else cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f'{name}.c', {'with_header': False, 'mex': False})
        for f in functions:
            gen.add(f)
        gen.generate(tmp + os.sep)
        source = Path(tmp, f'{name}.c').read_text()
    if patch is not None:
        source = patch(source)
    # -march=native code is only valid on this kind of CPU: the CPU model is in the key.
    parts = [source, compiler, _cpu_tag(), *cflags, *extra_args]
    stem = f'{name}_{hashlib.sha256(chr(0).join(parts).encode()).hexdigest()[:16]}'
    lib = directory / f'{stem}.so'
    if _entry_ok(lib):
        return lib
    with open(directory / f'{stem}.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)   # released when the file closes
        if _entry_ok(lib):
            return lib     # another process compiled it while this one waited
        _compile(source, compiler, cflags, extra_args, directory / stem, name)
    return lib


def _compile(source: str, compiler: str, cflags: Sequence[str], extra_args: Sequence[str],
             stem: Path, name: str) -> None:
    """Compile ``source`` to ``stem``.so (+ manifest; the source kept beside it)."""
    lib, src = stem.with_suffix('.so'), stem.with_suffix('.c')
    tmp_src = stem.with_suffix(f'.{os.getpid()}.c')   # per process: no half-written source
    tmp_src.write_text(source)
    tmp_lib = stem.with_suffix(f'.{os.getpid()}.tmp')
    cmd = [compiler, *cflags, str(tmp_src), '-o', str(tmp_lib), *extra_args]
    size_kb = len(source) / 1000
    progress.report('start', f'compiling {name} ({size_kb:.0f} kB of C, about '
                    f'{max(1.0, len(source) / C_BYTES_PER_S):.0f} s on a 2-vCPU host)')
    start = time.monotonic()
    try:
        proc = _run_compiler(cmd, name)
        if proc.returncode != 0:
            raise CodegenError(f'{" ".join(cmd)} failed:\n{proc.stderr[-4000:]}')
        os.replace(tmp_lib, lib)  # atomic: concurrent builders never load a half-written file
        lib.with_name(lib.name + '.sha256').write_text(
            f'{lib.stat().st_size} {_digest(lib)}\n')
        os.replace(tmp_src, src)  # kept beside the library for inspection
    finally:
        for leftover in (tmp_lib, tmp_src):
            if leftover.exists():
                leftover.unlink()
    progress.report('done', f'compiled {name} in {time.monotonic() - start:.0f} s')


def load_compiled(lib: Path, function_name: str) -> ca.Function:
    """Load ``function_name`` from a library made by :func:`compile_functions`."""
    return ca.external(function_name, str(lib))


def compiled(function: ca.Function, cflags: Sequence[str] = DEFAULT_CFLAGS) -> ca.Function:
    """Shortcut: compile one function (cached) and return the loaded external function."""
    return load_compiled(compile_functions(function.name(), [function], cflags),
                         function.name())


class BufferedCall:
    """A CasADi function evaluated through ``Function.buffer()`` into preallocated arrays:
    ``f(*args)`` copies the arguments in and returns the result arrays (reused: copy what
    must outlive the next call). Not thread-safe."""

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self.args = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.res = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._buf, self._eval = function.buffer()
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args: np.ndarray) -> List[np.ndarray]:
        for dst, src in zip(self.args, args):
            dst[:] = src
        self._eval()
        return self.res
