"""wipe_ros.convert: the dirt mask as a mono8 Image and back, and what a bad mask is refused for."""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import Header

from wipe_ros.convert import (
    cloud_to_xyz,
    mask_from_image,
    mask_to_image,
    xyz_to_cloud,
    yaw_from_quaternion,
    yaw_to_quaternion,
)


def test_a_mask_survives_the_round_trip_with_its_header():
    mask = np.zeros((64, 64), np.uint8)
    mask[10:20, 30:40] = 255
    msg = mask_to_image(mask, Header(frame_id="table"))
    assert (msg.encoding, msg.step, msg.header.frame_id) == ("mono8", 64, "table")
    assert np.array_equal(mask_from_image(msg, 64), mask)


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(encoding="rgb8"), "mono8"),
        (dict(step=65), "step"),
        (dict(step=0), "step"),
        (dict(data=bytes(10)), "4096 bytes"),
        (dict(height=32, width=32, step=32, data=bytes(1024)), "64x64"),
    ],
)
def test_a_bad_mask_is_refused_with_the_reason(change, words):
    msg = mask_to_image(np.zeros((64, 64), np.uint8), Header())
    for name, value in change.items():
        setattr(msg, name, value)
    with pytest.raises(ValueError, match=words):
        mask_from_image(msg, 64)


@pytest.mark.parametrize("yaw", [-3.0, -1.2, 0.0, 0.4, 2.9])
def test_a_yaw_survives_the_quaternion(yaw):
    q = yaw_to_quaternion(yaw)
    assert np.hypot(np.hypot(q.x, q.y), np.hypot(q.z, q.w)) == pytest.approx(1.0)
    assert yaw_from_quaternion(q) == pytest.approx(yaw)


def test_a_cloud_survives_the_round_trip_without_its_non_finite_points():
    points = np.array([[1.0, 2.0, 3.0], [np.nan, 0.0, 0.0], [-0.5, 0.25, 0.0]])
    msg = xyz_to_cloud(points, Header(frame_id="lidar_link"))
    assert (msg.width, msg.point_step, msg.header.frame_id) == (3, 12, "lidar_link")
    assert np.array_equal(cloud_to_xyz(msg), points[[0, 2]])


def test_a_cloud_without_xyz_or_with_too_few_bytes_is_refused():
    msg = xyz_to_cloud(np.zeros((4, 3)), Header())
    msg.data = msg.data[:20]
    with pytest.raises(ValueError, match="only 20 bytes"):
        cloud_to_xyz(msg)
    msg.fields = msg.fields[:2]
    with pytest.raises(ValueError, match="fields x, y, z"):
        cloud_to_xyz(msg)
