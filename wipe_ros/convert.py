"""Conversions between ROS messages and numpy arrays, one home for each."""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Transform, TransformStamped, Vector3
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.serialization import serialize_message
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Image, PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker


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


def planar_pose(pose: Pose) -> np.ndarray:
    """(x [m], y [m], yaw [rad]) of a geometry_msgs/Pose, e.g. a base pose on /odom (NaN stays NaN)."""
    return np.array([pose.position.x, pose.position.y, yaw_from_quaternion(pose.orientation)], float)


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


def tf_message(edges, stamp: Time) -> TFMessage:
    """A TFMessage of ``edges`` (parent, child, t (3,), q (4,) x, y, z, w: the child frame in the
    parent's), all stamped ``stamp``."""
    return TFMessage(
        transforms=[
            TransformStamped(
                header=Header(stamp=stamp, frame_id=parent),
                child_frame_id=child,
                transform=Transform(
                    translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                    rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
                ),
            )
            for parent, child, t, q in edges
        ]
    )


def tf_edges(msg: TFMessage) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """The (parent, child, t (3,), q (4,)) of each transform of a TFMessage."""
    edges = []
    for ts in msg.transforms:
        t, q = ts.transform.translation, ts.transform.rotation
        edges.append((ts.header.frame_id, ts.child_frame_id, np.array([t.x, t.y, t.z]), np.array([q.x, q.y, q.z, q.w])))
    return edges


class TFPacker:
    """Serialized TFMessages (CDR bytes for ``Publisher.publish``) of fixed (parent, child) frames.

    Converting a 10-transform TFMessage from Python objects costs ~100 µs a publish; this writes the
    stamps and the 7 doubles of each transform into a serialized template instead (a few µs). The
    template is rclpy's own serialization of the message, and each field's offset is found in it from
    a unique sentinel value, so the bytes are those of the message :func:`tf_message` would give.
    """

    def __init__(self, frames: Sequence[tuple[str, str]]):
        n = len(frames)
        values = 1.0e6 + 0.125 * np.arange(7 * n).reshape(n, 7)  # sentinels: distinct, exact in binary
        secs = 0x5EC00000 + np.arange(n)
        edges = [(p, c, v[:3], v[3:]) for (p, c), v in zip(frames, values)]
        msg = tf_message(edges, Time())
        for ts, sec in zip(msg.transforms, secs):
            ts.header.stamp = Time(sec=int(sec), nanosec=int(sec) + 1)
        raw = serialize_message(msg)
        if raw[:2] != b"\x00\x01":  # CDR little-endian
            raise RuntimeError(f"unexpected CDR encapsulation {raw[:4].hex()}")

        def offset(pattern: bytes) -> int:
            if raw.count(pattern) != 1:
                raise RuntimeError("a TFMessage sentinel is not unique in its serialization")
            return raw.find(pattern)

        double_at = [offset(struct.pack("<d", v)) for v in values.ravel()]
        stamp_at = [offset(struct.pack("<iI", int(sec), int(sec) + 1)) for sec in secs]
        self.frames = tuple(frames)
        self._template = np.frombuffer(raw, np.uint8).copy()
        self._doubles = (np.array(double_at)[:, None] + np.arange(8)).ravel()
        self._stamps = (np.array(stamp_at)[:, None] + np.arange(8)).ravel()
        self._n = n

    def pack(self, stamp: Time, t: np.ndarray, q: np.ndarray) -> bytes:
        """The serialized TFMessage of the frames with translations ``t`` (n, 3) and rotations
        ``q`` (n, 4) (x, y, z, w), all stamped ``stamp``."""
        buf = self._template.copy()
        buf[self._doubles] = np.ascontiguousarray(np.concatenate([t, q], axis=1), "<f8").view(np.uint8).ravel()
        buf[self._stamps] = np.tile(np.frombuffer(struct.pack("<iI", stamp.sec, stamp.nanosec), np.uint8), self._n)
        return buf.tobytes()


def mask_to_grid(mask: np.ndarray, header: Header, table_size: tuple[float, float]) -> OccupancyGrid:
    """A mask (rows along the table's y, 255 dirty) as an OccupancyGrid on the table top (frame
    ``header.frame_id``, the table's; 100 = dirty, 0 = clean): the grid RViz and Foxglove draw."""
    rows, cols = mask.shape
    grid = OccupancyGrid(header=header)
    grid.info.map_load_time = header.stamp
    grid.info.resolution = float(table_size[0]) / cols
    grid.info.width, grid.info.height = cols, rows
    grid.info.origin.orientation.w = 1.0
    grid.data = np.where(mask > 0, 100, 0).astype(np.int8).ravel().tolist()
    return grid


def path_msg(positions: np.ndarray, rotations: np.ndarray, header: Header) -> Path:
    """A nav_msgs/Path of poses: ``positions`` (n, 3) m and ``rotations`` (n, 3, 3), in ``header``'s frame."""
    path = Path(header=header)
    quats = Rotation.from_matrix(np.asarray(rotations, float).reshape(-1, 3, 3)).as_quat()  # (x, y, z, w)
    for p, q in zip(np.asarray(positions, float), quats):
        pose = PoseStamped(header=header)
        pose.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        pose.pose.orientation = Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
        path.poses.append(pose)
    return path


def box_markers(
    header: Header, boxes, ns: str, color: ColorRGBA, shown: int = 0, label_ns: str = "", tint=None
) -> list[Marker]:
    """A translucent cube (namespace ``ns``, ``color`` or ``tint[box.id]``) and an id label
    (``label_ns``, default ``<ns>_ids``) per wipe_msgs/ObstacleBox; ids ``len(boxes)..shown-1``
    (boxes gone since the last call) are deleted."""
    label_ns, markers, tint = label_ns or f"{ns}_ids", [], tint or {}
    for i, box in enumerate(boxes):
        markers.append(
            Marker(header=header, ns=ns, id=i, type=Marker.CUBE, action=Marker.ADD, pose=box.pose, scale=box.size)
        )
        markers[-1].color = tint.get(box.id, color)
        label = Marker(header=header, ns=label_ns, id=i, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD)
        label.text, label.scale, label.color = box.id, Vector3(z=0.08), ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
        label.pose = Pose(
            position=Point(x=box.pose.position.x, y=box.pose.position.y, z=box.pose.position.z + box.size.z / 2 + 0.1)
        )
        label.pose.orientation.w = 1.0
        markers.append(label)
    for i in range(len(boxes), shown):
        markers += [Marker(header=header, ns=n, id=i, action=Marker.DELETE) for n in (ns, label_ns)]
    return markers
