"""What both controller nodes report about themselves: their status on /diagnostics once a
simulated second and, at shutdown, one log line with what they dropped or skipped (a mixin of
the node classes; the per-step work stays in the nodes)."""
from __future__ import annotations

from ulpes_common.node_runtime import publish_status


class ControllerStatus:
    """Mixed into a controller node that has ``counters`` (``answered_steps``,
    ``skipped_states``), ``undecodable`` (a ``wire.DropCounts``), ``_realtime``, ``_pub_diag``
    and sets :attr:`STATUS_NAME` and :attr:`LOG_NAME`."""

    STATUS_NAME = ""  #: the /diagnostics status name, e.g. ``ulpes_control: inner_loop``
    LOG_NAME = ""     #: how the shutdown line names the node, e.g. ``inner loop``

    def _publish_status(self, stamp: int) -> None:
        values = {**self.counters, **self.undecodable.diagnostic_values()}
        publish_status(self._pub_diag, self.STATUS_NAME, values, stamp,
                       "real-time" if self._realtime else "lock-step",
                       warn=self.undecodable.total > 0)

    def on_shutdown(self) -> None:
        if self.undecodable.total or self.counters.get("skipped_states"):
            self.get_logger().info(
                f"{self.LOG_NAME}: {self.counters['answered_steps']} steps answered"
                + (f", {self.counters['skipped_states']} older states skipped"
                   if self._realtime else "")
                + f"; undecodable payloads dropped: {self.undecodable.summary()}")
