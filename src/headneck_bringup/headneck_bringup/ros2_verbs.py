"""``ros2`` for a workspace without ros2cli: the ``run``, ``topic``, ``bag`` and ``pkg`` verbs.

A full ROS 2 install has the ``ros2`` command; the pinned wheels of this workspace do not.
``scripts/env.sh`` puts ``scripts/shim/ros2`` (which runs this module's console script,
``ros2_verbs``) on PATH only when no ``ros2`` command exists, so a real ros2cli is never
shadowed and every command in the docs reads the same on both:

- ``ros2 run [--prefix CMD] PKG EXE [ARGS...]``: the executable ``EXE`` under
  ``<prefix>/lib/PKG`` of the first ament prefix holding package ``PKG``, with ros2run's
  messages: ``Package 'PKG' not found``, ``No executable found``, ``Multiple executables
  found:`` (exit 1). ``--prefix`` is split as a shell would (``--prefix 'nice -n 5'``).
- ``ros2 topic list|echo|hz|info ...``: the ``topic`` executable of headneck_bag, arguments
  passed on unchanged.
- ``ros2 bag info|play BAG ...``: the ``bag`` executable of headneck_bag; ros2bag's
  ``-r/--rate R`` and ``-l/--loop`` of ``play`` become ``--rate R`` and ``--loop``.
- ``ros2 bag record [-o DIR] [--use-sim-time] (-a | TOPIC... | --topics TOPIC...)
  [--ros-args ...]``: the ``recorder_node`` of headneck_bag with ``-p output:=DIR`` and
  ``-p topics:=[...]``. ``-a`` records the recorder's default topics (every topic of
  docs/interfaces.md), not every topic of the graph; without ``-o`` the bag is
  ``rosbag2_YYYY_MM_DD-HH_MM_SS`` in the current directory (local time), as ros2bag names it.
- ``ros2 pkg list``, ``ros2 pkg executables [PKG]``: ros2pkg's output (``PKG EXE`` lines).

The program found replaces this process (``os.execvp``): signals (Ctrl-C) and the exit code
are the program's own. Anything else exits 2 with one usage line on stderr.

Packages are found as ament_index finds them: ``share/ament_index/resource_index/packages/
PKG`` under each entry of ``AMENT_PREFIX_PATH`` (set by ``install/setup.bash``, which
``scripts/env.sh`` sources); executables are the files under ``<prefix>/lib/PKG`` that may be
executed (directories starting with ``.`` skipped), as ros2pkg lists them.
"""

from dataclasses import dataclass
import os
from pathlib import Path
import shlex
import sys
import time
from typing import List, Mapping, Optional, Sequence, Tuple

USAGE = ('usage: ros2 {run,topic,bag,pkg} ... (ros2cli is not installed: the workspace '
         'shim, docs/usage.md; a trial: ros2 run headneck_bringup launch_trial)')
"""The one line printed for an unknown verb or a bad command line."""
HELP = '''usage: ros2 <verb> ...

The ros2 verbs of this workspace (ros2cli is not installed; docs/usage.md):
  ros2 run [--prefix CMD] PKG EXE [ARGS...]   run an installed executable
  ros2 topic list|echo|hz|info ...            live topics (headneck_bag topic)
  ros2 bag info|play|record ...               bags (headneck_bag bag, recorder_node)
  ros2 pkg list | executables [PKG]           installed packages and executables
'''
"""``ros2 -h``."""
BAG_PACKAGE = 'headneck_bag'
"""The package of the ``topic``, ``bag`` and ``recorder_node`` executables."""
TOPIC_VERBS = ('list', 'echo', 'hz', 'info')
"""``ros2 topic`` verbs, all handled by headneck_bag's ``topic``."""
BAG_VERBS = ('info', 'play', 'record')
"""``ros2 bag`` verbs."""
PKG_VERBS = ('list', 'executables')
"""``ros2 pkg`` verbs."""
INDEX_DIR = Path('share', 'ament_index', 'resource_index', 'packages')
"""Where a prefix marks the packages it holds (one empty file per package)."""
PLAY_FLAGS = {'-r': '--rate', '-l': '--loop'}
"""ros2bag ``play`` short flags and the ``bag play`` flags they become."""


@dataclass(frozen=True)
class Result:
    """What one ``ros2`` command line does: replace this process by ``command`` (a program
    and its arguments), or, when ``command`` is empty, print ``out`` (stdout) and ``err``
    (stderr) and exit with ``code``."""

    command: Tuple[str, ...] = ()
    out: str = ''
    err: str = ''
    code: int = 0


def usage_error(detail: str = '') -> Result:
    """Exit 2 with the usage line (and ``detail`` before it, if any)."""
    return Result(err=(f'ros2: {detail}\n' if detail else '') + USAGE + '\n', code=2)


def failure(message: str) -> Result:
    """Exit 1 with ``message`` on stderr (how ros2cli ends a verb that returned a string)."""
    return Result(err=message + '\n', code=1)


# ---------------------------------------------------------------------------------------------
# The ament index, as ament_index_python and ros2pkg read it
# ---------------------------------------------------------------------------------------------

def ament_prefixes(environ: Mapping[str, str]) -> List[Path]:
    """The entries of ``AMENT_PREFIX_PATH`` in order (empty ones skipped)."""
    return [Path(p) for p in environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def package_prefix(package: str, prefixes: Sequence[Path]) -> Optional[Path]:
    """The first prefix that holds ``package`` (None: not installed)."""
    if not package or '/' in package:
        return None
    for prefix in prefixes:
        if (prefix / INDEX_DIR / package).is_file():
            return prefix
    return None


def packages(prefixes: Sequence[Path]) -> List[str]:
    """Every package of every prefix, sorted, each once."""
    names = set()
    for prefix in prefixes:
        index = prefix / INDEX_DIR
        if index.is_dir():
            names.update(p.name for p in index.iterdir() if p.is_file())
    return sorted(names)


def executables(package: str, prefixes: Sequence[Path]) -> Optional[List[Path]]:
    """The executable files under ``<prefix>/lib/<package>`` (sorted by directory, then
    name; directories starting with '.' skipped); None if the package is not installed."""
    prefix = package_prefix(package, prefixes)
    if prefix is None:
        return None
    found: List[Path] = []
    for dirpath, dirnames, filenames in os.walk(prefix / 'lib' / package):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith('.'))
        for name in sorted(filenames):
            path = Path(dirpath, name)
            if os.access(path, os.X_OK):
                found.append(path)
    return found


def find_executable(package: str, name: str, prefixes: Sequence[Path]) -> Result:
    """``Result(command=(path,))`` for executable ``name`` of ``package``, or ros2run's error:
    ``Package '<package>' not found``, ``No executable found``, ``Multiple executables
    found:`` with the paths (exit 1)."""
    paths = executables(package, prefixes)
    if paths is None:
        return failure(f"Package '{package}' not found")
    matches = [p for p in paths if p.name == name]
    if not matches:
        return failure('No executable found')
    if len(matches) > 1:
        return failure('Multiple executables found:'
                       + ''.join(f'\n- {p}' for p in matches))
    return Result(command=(str(matches[0]),))


# ---------------------------------------------------------------------------------------------
# The verbs
# ---------------------------------------------------------------------------------------------

def run_verb(args: Sequence[str], prefixes: Sequence[Path]) -> Result:
    """``ros2 run [--prefix CMD] PKG EXE [ARGS...]``; everything after EXE goes to it."""
    args = list(args)
    prefix: List[str] = []
    while args and args[0].startswith('-'):
        flag = args.pop(0)
        if flag in ('-h', '--help'):
            return Result(out='usage: ros2 run [-h] [--prefix PREFIX] package_name '
                          'executable_name ...\n')
        if flag == '--prefix' and args:
            prefix = shlex.split(args.pop(0))
        elif flag.startswith('--prefix='):
            prefix = shlex.split(flag.split('=', 1)[1])
        else:
            return usage_error(f'run: unknown option {flag}')
    if len(args) < 2:
        return usage_error('run: needs a package and an executable name')
    found = find_executable(args[0], args[1], prefixes)
    if not found.command:
        return found
    return Result(command=(*prefix, *found.command, *args[2:]))


def topic_verb(args: Sequence[str], prefixes: Sequence[Path]) -> Result:
    """``ros2 topic list|echo|hz|info ...``: headneck_bag's ``topic`` with the same
    arguments."""
    if not args or args[0] not in TOPIC_VERBS:
        return usage_error(f'topic: expected one of {"|".join(TOPIC_VERBS)}')
    return _bag_package_tool('topic', list(args), prefixes)


def bag_verb(args: Sequence[str], prefixes: Sequence[Path],
             now: Optional[time.struct_time] = None) -> Result:
    """``ros2 bag info|play|record ...``. ``now``: the local time naming a bag recorded
    without ``-o`` (default: the current time)."""
    if not args or args[0] not in BAG_VERBS:
        return usage_error(f'bag: expected one of {"|".join(BAG_VERBS)}')
    verb, rest = args[0], list(args[1:])
    if verb == 'record':
        return record_command(rest, prefixes, now)
    if verb == 'play':
        rest = [PLAY_FLAGS.get(a, a) for a in rest]
    return _bag_package_tool('bag', [verb, *rest], prefixes)


def record_command(args: Sequence[str], prefixes: Sequence[Path],
                   now: Optional[time.struct_time] = None) -> Result:
    """``ros2 bag record`` as a recorder_node command line (see the module docstring)."""
    args = list(args)
    ros_args: List[str] = []
    if '--ros-args' in args:
        cut = args.index('--ros-args')
        args, ros_args = args[:cut], args[cut + 1:]
    output = ''
    topics: List[str] = []
    record_all = False
    sim_time = False
    while args:
        a = args.pop(0)
        if a in ('-o', '--output'):
            if not args:
                return usage_error(f'bag record: {a} needs a directory')
            output = args.pop(0)
        elif a.startswith('--output='):
            output = a.split('=', 1)[1]
        elif a in ('-a', '--all'):
            record_all = True
        elif a == '--use-sim-time':
            sim_time = True
        elif a == '--topics':
            while args and not args[0].startswith('-'):
                topics.append(args.pop(0))
        elif a.startswith('-'):
            return usage_error(f'bag record: unknown option {a} (recorder parameters go '
                               'after --ros-args: -p name:=value)')
        else:
            topics.append(a)
    if record_all == bool(topics):
        return usage_error('bag record: give topics or -a (not both)')
    if not output:
        output = time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S', now or time.localtime())
    found = find_executable(BAG_PACKAGE, 'recorder_node', prefixes)
    if not found.command:
        return found
    params = ['-p', f'output:={output}']
    if topics:
        absolute = [t if t.startswith('/') else '/' + t for t in topics]
        params += ['-p', 'topics:=[' + ', '.join(f"'{t}'" for t in absolute) + ']']
    if sim_time:
        params += ['-p', 'use_sim_time:=true']
    return Result(command=(*found.command, '--ros-args', *params, *ros_args))


def pkg_verb(args: Sequence[str], prefixes: Sequence[Path]) -> Result:
    """``ros2 pkg list`` and ``ros2 pkg executables [--full-path] [PKG]``."""
    if not args or args[0] not in PKG_VERBS:
        return usage_error(f'pkg: expected one of {"|".join(PKG_VERBS)}')
    if args[0] == 'list':
        if len(args) > 1:
            return usage_error('pkg list: takes no arguments')
        return Result(out=''.join(f'{name}\n' for name in packages(prefixes)))
    rest = list(args[1:])
    full = '--full-path' in rest
    rest = [a for a in rest if a != '--full-path']
    if len(rest) > 1 or any(a.startswith('-') for a in rest):
        return usage_error('pkg executables: [--full-path] [package_name]')
    lines: List[str] = []
    for name in rest or packages(prefixes):
        paths = executables(name, prefixes)
        if paths is None:
            return failure('Package not found')
        lines += [str(p) if full else f'{name} {p.name}' for p in paths]
    return Result(out=''.join(f'{line}\n' for line in lines))


def _bag_package_tool(exe: str, args: List[str], prefixes: Sequence[Path]) -> Result:
    found = find_executable(BAG_PACKAGE, exe, prefixes)
    if not found.command:
        return found
    return Result(command=(*found.command, *args))


VERBS = {'run': run_verb, 'topic': topic_verb, 'bag': bag_verb, 'pkg': pkg_verb}
"""Verb -> handler(args, prefixes)."""


def resolve(argv: Sequence[str], prefixes: Sequence[Path]) -> Result:
    """What ``ros2 <argv>`` does over the ament ``prefixes`` (pure: nothing is run)."""
    if not argv:
        return usage_error()
    if argv[0] in ('-h', '--help'):
        return Result(out=HELP)
    handler = VERBS.get(argv[0])
    if handler is None:
        return usage_error(f"unknown verb '{argv[0]}'")
    return handler(list(argv[1:]), prefixes)


def main(argv: Optional[Sequence[str]] = None) -> None:
    """Entry point ``ros2_verbs`` (``ros2`` through scripts/shim/ros2)."""
    result = resolve(sys.argv[1:] if argv is None else list(argv),
                     ament_prefixes(os.environ))
    if result.command:
        sys.stdout.flush()
        try:
            os.execvp(result.command[0], list(result.command))
        except OSError as exc:
            print(f'ros2: cannot run {result.command[0]}: {exc.strerror}', file=sys.stderr)
            sys.exit(1)
    sys.stdout.write(result.out)
    sys.stderr.write(result.err)
    sys.exit(result.code)


if __name__ == '__main__':
    main()
