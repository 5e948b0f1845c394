"""wipe_control's parameters come from its config dataclasses (tests/bringup/test_params.py checks
its YAML); ros2 param set applies from the next goal, and is refused with a reason on the
parameters read at start and on values of the wrong type."""

import pytest

from wipe_control.node import CONFIGS


def test_the_node_declares_them_and_applies_a_change_live():
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from wipe_control.node import ControlNode

    rclpy.init()
    node = ControlNode()
    try:
        assert node.get_parameter("safety.force_limit").value == 25.0
        assert node.config.safety.force_limit == 25.0
        ok = node.set_parameters([Parameter("safety.force_limit", Parameter.Type.DOUBLE, 20.0)])[0]
        assert ok.successful and node.config.safety.force_limit == 20.0
        assert node.config.admittance == CONFIGS[1].admittance  # the rest as it was
        ok = node.set_parameters([Parameter("slow_down_error", Parameter.Type.DOUBLE_ARRAY, [0.02, 0.08])])[0]
        assert ok.successful and node.config.slow_down_error == (0.02, 0.08)
        short = node.set_parameters([Parameter("slow_down_error", Parameter.Type.DOUBLE_ARRAY, [0.02])])[0]
        assert not short.successful and "slow_down_error" in short.reason
        static = node.set_parameters([Parameter("control_rate", Parameter.Type.DOUBLE, 100.0)])[0]
        assert not static.successful and "restart" in static.reason
        assert node.settings.control_rate == 50.0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
