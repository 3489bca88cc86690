"""A node's start-up status on the latched start-up topic (STARTUP_TOPIC).

A node that may build for long at start-up (the plant, the MPC and the sickness node compile
generated C when the set-up did not compile their configuration) makes a
:class:`StartupStatus` first: it publishes ``preparing`` and then every progress report of
:mod:`headneck_common.progress` (each also a log line, except the periodic ``running`` ones)
until :meth:`StartupStatus.ready`. The launcher reads them as signs of progress: its start-up
deadline counts from the last one, and a timeout names the node and what it was doing.
"""

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from headneck_common import progress
from headneck_common.conventions import STARTUP_TOPIC
from headneck_common.node import START_QOS

READY = 'ready'
PREPARING = 'preparing'
EVENT_KEY = 'event'
"""Key of the one value of a status: the progress event (start, running, done)."""


class StartupStatus:
    """Publish ``node``'s start-up status (see the module docstring)."""

    def __init__(self, node) -> None:
        self.node = node
        self._pub = node.create_publisher(DiagnosticStatus, STARTUP_TOPIC, START_QOS)
        progress.add_hook(self._on_progress)
        self._send('start', f'{PREPARING}: building')

    def _send(self, event: str, message: str) -> None:
        self._pub.publish(DiagnosticStatus(
            level=DiagnosticStatus.OK, name=self.node.get_name(), message=message,
            hardware_id=self.node.get_fully_qualified_name(),
            values=[KeyValue(key=EVENT_KEY, value=event)]))

    def _on_progress(self, event: str, text: str) -> None:
        if event != 'running':
            self.node.get_logger().info(text)
        self._send(event, f'{PREPARING}: {text}')

    def ready(self) -> None:
        """Built: ``ready`` (latched) and no further progress reports."""
        progress.remove_hook(self._on_progress)
        self._send('done', READY)
