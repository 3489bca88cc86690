"""The launcher's start-up deadline, counted from the last sign of progress (ROS-free).

Signs of progress: a node's start-up status (``/headneck/startup``: ``preparing: ...``
repeated while it compiles, then ``ready``; :mod:`headneck_common.startup`) and one more
topic matched. A start-up that shows progress is never cut off; one that shows none for
``timeout`` seconds fails, and the failure names each node still preparing, what it was doing
and how long ago it last showed progress. Times are monotonic seconds passed in (tests use a
fake clock).
"""

from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Tuple

from headneck_common.startup import READY


@dataclass
class StartupWatch:
    """See the module docstring.

    Attributes:
        timeout: s without any sign of progress before the start-up fails.
        started: monotonic s when the nodes were started.
    """

    timeout: float
    started: float
    last_progress: float = field(init=False)
    status: Dict[str, Tuple[float, str]] = field(default_factory=dict)
    """node name -> (monotonic s of its last status, its text)."""
    _problems: Optional[int] = None

    def __post_init__(self) -> None:
        self.last_progress = self.started

    def node_status(self, node_name: str, text: str, now: float) -> None:
        """A start-up status message of ``node_name``: progress."""
        self.status[node_name] = (now, text)
        self.last_progress = max(self.last_progress, now)

    def problems(self, count: int, now: float) -> None:
        """The number of unmatched topics now: fewer than before is progress."""
        if self._problems is not None and count < self._problems:
            self.last_progress = max(self.last_progress, now)
        self._problems = count if self._problems is None else min(count, self._problems)

    def expired(self, now: float) -> bool:
        """No sign of progress for ``timeout`` s."""
        return now - self.last_progress > self.timeout

    def preparing(self, names: Mapping[str, str], now: float) -> List[str]:
        """One line per node still preparing: ``key (node NAME): preparing: ... (for N s; last
        progress M s ago)``; ``names``: node name -> stack key."""
        out = []
        for name, (when, text) in sorted(self.status.items()):
            if text != READY:
                out.append(f'{names.get(name, name)} (node {name}) {text} (starting for '
                           f'{now - self.started:.0f} s; its last progress {now - when:.0f} s '
                           'ago)')
        return out

    def failure(self, problem: str, names: Mapping[str, str], now: float) -> str:
        """The start-up failure line: no progress for ``timeout`` s, who was doing what, and
        the first unmatched topic (``problem``)."""
        busy = self.preparing(names, now)
        head = f'start-up timeout (no progress for {self.timeout:g} s'
        if busy:
            return f'{head}): {"; ".join(busy)}; {problem}'
        return f'{head}): {problem}'
