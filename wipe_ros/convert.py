"""Conversions between ROS messages and numpy arrays, one home for each."""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Quaternion
from sensor_msgs.msg import Image
from std_msgs.msg import Header


def mask_to_image(mask: np.ndarray, header: Header) -> Image:
    """A uint8 (H, W) dirt mask (255 = dirty) as a ``mono8`` Image, rows unpadded."""
    h, w = mask.shape
    data = np.ascontiguousarray(mask, np.uint8).tobytes()
    return Image(header=header, height=h, width=w, encoding="mono8", is_bigendian=0, step=w, data=data)


def mask_from_image(msg: Image, size: int | None = None) -> np.ndarray:
    """The uint8 (H, W) mask of a ``mono8`` Image (``size``: it must be size x size); a ValueError
    saying what is wrong otherwise."""
    if msg.encoding != "mono8":
        raise ValueError(f"mask encoding must be mono8, got {msg.encoding!r}")
    if size is not None and (msg.height, msg.width) != (size, size):
        raise ValueError(f"mask must be {size}x{size}, got {msg.height}x{msg.width}")
    if msg.step != msg.width:
        raise ValueError(f"mask step must be {msg.width} bytes per row (mono8, unpadded), got {msg.step}")
    if len(msg.data) != msg.height * msg.width:
        raise ValueError(f"mask data must hold {msg.height * msg.width} bytes, got {len(msg.data)}")
    return np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width)


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """The rotation by ``yaw`` (rad) about z as a geometry_msgs/Quaternion."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def yaw_from_quaternion(q: Quaternion) -> float:
    """The yaw (rad, about z) of a geometry_msgs/Quaternion."""
    return float(math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))
