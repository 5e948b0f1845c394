"""/diagnostics for a node: its :class:`wipe_ros.health.Health` as a diagnostic_msgs/DiagnosticArray
at 1 Hz of wall time (a steady timer: it reports even when /clock stops), one status whose name
and hardware_id are the node's name, stamped with the node's clock (sim time on sim time).

    self.health = diagnostics.publish(self)       # in the node's __init__
    self.health.watch("/odom", max_age=2.0)       # then the inputs, and heard/error/timing as they happen
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from std_msgs.msg import Header

from wipe_ros.health import Health, Report

TOPIC = "/diagnostics"


def status(name: str, report: Report) -> DiagnosticStatus:
    """One DiagnosticStatus of a health report; ``name`` is also its hardware_id."""
    return DiagnosticStatus(
        level=bytes([report.level]),
        name=name,
        message=report.message,
        hardware_id=name,
        values=[KeyValue(key=k, value=v) for k, v in report.values],
    )


def publish(node, health: Health | None = None, period: float = 1.0) -> Health:
    """Publish ``health`` (a new one by default) of ``node`` on /diagnostics every ``period`` wall
    seconds; returns it. A report that fails is logged (throttled) and the node keeps running."""
    health = health if health is not None else Health()
    publisher = node.create_publisher(DiagnosticArray, TOPIC, 10)

    def on_timer() -> None:
        try:
            msg = DiagnosticArray(
                header=Header(stamp=node.get_clock().now().to_msg()), status=[status(node.get_name(), health.report())]
            )
        except Exception as err:  # bookkeeping must never take the node down
            node.get_logger().warning(f"/diagnostics report failed: {err!r}", throttle_duration_sec=10.0)
            return
        publisher.publish(msg)

    node.create_timer(period, on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
    return health
