"""Conversions between ROS messages and numpy arrays, one home for each."""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Quaternion
from sensor_msgs.msg import Image, PointCloud2, PointField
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


_FLOAT_DTYPES = {PointField.FLOAT32: np.float32, PointField.FLOAT64: np.float64}


def xyz_to_cloud(points: np.ndarray, header: Header) -> PointCloud2:
    """(N, 3) points (m) as an unorganised float32 PointCloud2 with fields x, y, z."""
    pts = np.ascontiguousarray(points, np.float32).reshape(-1, 3)
    fields = [PointField(name=a, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, a in enumerate("xyz")]
    n = len(pts)
    return PointCloud2(
        header=header,
        height=1,
        width=n,
        fields=fields,
        is_bigendian=False,
        point_step=12,
        row_step=12 * n,
        data=pts.tobytes(),
        is_dense=True,
    )


def cloud_to_xyz(msg: PointCloud2) -> np.ndarray:
    """The finite (x, y, z) of a PointCloud2 as (N, 3) float64, whatever its other fields; a
    ValueError saying what is wrong otherwise."""
    fields = {f.name: f for f in msg.fields}
    if not {"x", "y", "z"} <= set(fields) or any(fields[a].datatype not in _FLOAT_DTYPES for a in "xyz"):
        raise ValueError("PointCloud2 needs float32/float64 fields x, y, z")
    order = ">" if msg.is_bigendian else "<"
    formats = [np.dtype(_FLOAT_DTYPES[fields[a].datatype]).newbyteorder(order) for a in "xyz"]
    offsets = [fields[a].offset for a in "xyz"]
    dtype = np.dtype({"names": list("xyz"), "formats": formats, "offsets": offsets, "itemsize": msg.point_step})
    n_rows, n_cols = msg.height, msg.width
    if len(msg.data) < msg.row_step * n_rows or msg.row_step < msg.point_step * n_cols:
        raise ValueError(f"PointCloud2 of {n_cols}x{n_rows} points has only {len(msg.data)} bytes")
    raw = np.frombuffer(bytes(msg.data), np.uint8)[: msg.row_step * n_rows].reshape(n_rows, msg.row_step)
    pts = raw[:, : msg.point_step * n_cols].copy().view(dtype).reshape(-1)
    xyz = np.column_stack([pts[a].astype(np.float64) for a in "xyz"])
    return xyz[np.all(np.isfinite(xyz), axis=1)]
