"""Start-up progress of long set-up work (ROS-free): who wants to hear about it, and telling them.

Code that may take long before a node can run (compiling generated C:
:mod:`headneck_plant.codegen`) calls :func:`report`; a node registers a hook
(:class:`headneck_common.startup.StartupStatus`) that logs the lines and publishes them on the
latched start-up topic, so the launcher sees the node is busy and not stuck.
"""

from typing import Callable, List

Hook = Callable[[str, str], None]
"""``hook(event, text)``: event ``start``, ``running`` (a periodic sign of work) or ``done``;
text one line (what is being done, how long it has taken or will take)."""

_hooks: List[Hook] = []


def add_hook(hook: Hook) -> None:
    """Call ``hook`` on every report; adding a hook twice adds it once."""
    if hook not in _hooks:
        _hooks.append(hook)


def remove_hook(hook: Hook) -> None:
    """Stop calling ``hook`` (no error if it was not added)."""
    if hook in _hooks:
        _hooks.remove(hook)


def report(event: str, text: str) -> None:
    """Tell every hook (in the order added)."""
    for hook in list(_hooks):
        hook(event, text)
