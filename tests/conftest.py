"""Fixtures of the workspace-level tests: ``launch_trial`` run in the background."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Dict, Iterator, List, Mapping, Sequence

import pytest

ROOT = Path(__file__).resolve().parents[1]
STACK = ROOT / 'config' / 'stack.yaml'
"""The shipped stack every trial test runs."""
LAUNCHER_MODULE = 'headneck_bringup.launcher'
STOP_TIMEOUT = 30.0
"""s a launcher gets to stop its nodes after SIGINT (its own shutdown escalates per node)."""


class Launch:
    """A running launcher in its own process group; a thread collects its stdout lines."""

    def __init__(self, cmd: Sequence[str], env: Mapping[str, str]) -> None:
        self.popen = subprocess.Popen(list(cmd), env=dict(env), stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True,
                                      start_new_session=True)
        self.lines: List[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.popen.stdout:
            self.lines.append(line.rstrip('\n'))

    @property
    def text(self) -> str:
        return '\n'.join(self.lines)

    def wait_line(self, needle: str, timeout: float) -> bool:
        """Whether a line containing ``needle`` appears within ``timeout`` s (False at once
        when the launcher ended without it)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(needle in line for line in list(self.lines)):
                return True
            if self.popen.poll() is not None:
                self._reader.join(2.0)
                return any(needle in line for line in self.lines)
            time.sleep(0.05)
        return False

    def wait(self, timeout: float) -> int:
        """The launcher's exit code; fails the test if it runs longer than ``timeout`` s
        (after stopping it with SIGINT, which stops its nodes)."""
        try:
            code = self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.popen.pid, signal.SIGINT)   # the launcher stops its nodes
            self.popen.wait(STOP_TIMEOUT)
            raise AssertionError(f'launcher did not end within {timeout} s:\n{self.text}')
        self._reader.join(5.0)
        return code

    def children(self, modules: Sequence[str]) -> Dict[str, int]:
        """Module -> pid of the launcher's live children started as ``-m <module>``."""
        out = {}
        for entry in Path('/proc').iterdir():
            if not entry.name.isdigit():
                continue
            try:
                if int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1]) != \
                        self.popen.pid:
                    continue
                cmd = (entry / 'cmdline').read_bytes().split(b'\0')
            except (OSError, ValueError, IndexError):
                continue    # the process went away meanwhile
            for module in modules:
                if module.encode() in cmd:
                    out[module] = int(entry.name)
        return out

    def stop(self) -> None:
        """End a launcher that still runs: SIGINT to its group, SIGKILL if it hangs."""
        if self.popen.poll() is not None:
            return
        os.killpg(self.popen.pid, signal.SIGINT)
        try:
            self.popen.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.popen.wait()


class TrialLauncher:
    """``launch_trial --stack config/stack.yaml --no-progress ...`` for a test: the command,
    and launchers started in the background (stopped at the end of the test if they still
    run)."""

    def __init__(self) -> None:
        self.started: List[Launch] = []

    @staticmethod
    def command(*args: str) -> List[str]:
        """The launcher's command line with ``args``. Its keep-up verdict (exit 3 after more
        deadline misses than the stack allows) is a timing outcome, off here
        (``--max-deadline-misses 1``; tests/test_keep_up.py checks it)."""
        return [sys.executable, '-m', LAUNCHER_MODULE, '--stack', str(STACK), '--no-progress',
                '--max-deadline-misses', '1', *args]

    def start(self, args: Sequence[str], env: Mapping[str, str]) -> Launch:
        """Start the launcher with ``args`` in ``env`` (e.g. ``ros_test_env()``)."""
        launch = Launch(self.command(*args), env)
        self.started.append(launch)
        return launch


@pytest.fixture
def trial_launcher() -> Iterator[TrialLauncher]:
    """Start whole trials (:class:`TrialLauncher`); none outlives the test."""
    launcher = TrialLauncher()
    try:
        yield launcher
    finally:
        for launch in launcher.started:
            launch.stop()
