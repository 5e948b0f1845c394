"""wipe_trajopt.validate: each bad field of a /trajopt/plan request is refused with its name and the reason."""

from __future__ import annotations

import re

import numpy as np
import pytest
from geometry_msgs.msg import Pose, Quaternion, Vector3
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from wipe_msgs.msg import ObstacleArray, ObstacleBox, WipeAction
from wipe_trajopt import validate
from wipe_trajopt.kinematics import JOINT_NAMES

TABLE_POSE, TABLE_SIZE = (0.6, -0.5, 0.75, 0.0), (1.0, 1.0)
LOWER, UPPER = np.r_[-np.inf, -np.inf, -np.inf, [-2.0] * 7], np.r_[np.inf, np.inf, np.inf, [2.0] * 7]
STATE = np.r_[0.0, 0.0, 0.0, [0.1] * 7]
INF, NAN = float("inf"), float("nan")


def chair(size=(0.42, 0.42, 0.91), q=(0.0, 0.0, 0.0, 1.0), xyz=(1.1, -0.85, 0.455), id="chair_0") -> ObstacleBox:
    pose = Pose(orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
    pose.position.x, pose.position.y, pose.position.z = xyz
    return ObstacleBox(id=id, pose=pose, size=Vector3(x=size[0], y=size[1], z=size[2]))


def joint_state(names=JOINT_NAMES, position=STATE, **fields) -> JointState:
    return JointState(name=list(names), position=[float(v) for v in position], **fields)


def test_good_inputs_are_accepted_as_given():
    assert validate.wipe_msg(WipeAction(x=0.5, y=0.12, theta=np.pi / 2, length=0.3), TABLE_SIZE) == pytest.approx(
        (0.5, 0.12, np.pi / 2, 0.3)
    )
    shuffled = joint_state(names=JOINT_NAMES[::-1], position=STATE[::-1], velocity=[0.0] * 10)
    assert validate.joint_state(shuffled) == pytest.approx(STATE)
    extra = joint_state(names=(*JOINT_NAMES, "wheel"), position=(*STATE, NAN))  # others are ignored
    assert validate.joint_state(extra) == pytest.approx(STATE)
    assert validate.start_state(STATE, LOWER, UPPER, TABLE_POSE) == pytest.approx(STATE)
    # An arm joint a little past its limit (a loaded stop) is planned from the limit.
    over = STATE.copy()
    over[4] = 2.03
    assert validate.start_state(over, LOWER, UPPER, TABLE_POSE)[4] == 2.0
    assert validate.age("/joint_states", 10.0, 10.2, 0.5) == pytest.approx(0.2)


def test_a_box_is_checked_before_its_margin_and_its_quaternion_need_not_be_normalized():
    yaw = 0.7
    msg = ObstacleArray(
        header=Header(frame_id="world"),
        boxes=[
            chair(q=(0.0, 0.0, 3.0 * np.sin(yaw / 2), 3.0 * np.cos(yaw / 2))),  # norm 3
            chair(id="table", size=(1.0, 1.0, 0.75)),  # the known table_pose stands for it
        ],
    )
    ((c, size, got_yaw),) = validate.obstacle_array(msg, margin=0.05)
    assert c == pytest.approx((1.1, -0.85, 0.455)) and got_yaw == pytest.approx(yaw)
    huge = chair(q=(0.0, 0.0, 1e300 * np.sin(yaw / 2), 1e300 * np.cos(yaw / 2)))  # its squares overflow
    assert validate.obstacle_box(huge, "obstacles.boxes[0]")[2] == pytest.approx(yaw)
    assert size == pytest.approx((0.52, 0.52, 0.91))
    assert validate.box((1.0, 1.0, 0.4), (0.4, 0.4, 0.9), 0.0, "obstacles[0]")[1] == pytest.approx((0.4, 0.4, 0.9))


@pytest.mark.parametrize(
    "wipe, words",
    [
        (WipeAction(x=NAN, y=0.5, theta=0.0, length=0.2), "wipe must be finite"),
        (WipeAction(x=0.5, y=0.5, theta=INF, length=0.2), "wipe must be finite"),
        (WipeAction(x=0.5, y=0.5, theta=0.0, length=0.0), "wipe.length must be positive"),
        (WipeAction(x=0.5, y=0.5, theta=0.0, length=-0.1), "wipe.length must be positive"),
        (WipeAction(x=0.9, y=0.5, theta=0.0, length=0.5), "wipe end (1.400, 0.500) is off the"),
        (WipeAction(x=-0.2, y=0.5, theta=0.0, length=0.1), "wipe start (-0.200, 0.500) is off the"),
    ],
)
def test_a_bad_wipe_is_refused(wipe, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        validate.wipe_msg(wipe, TABLE_SIZE)


@pytest.mark.parametrize(
    "msg, words",
    [
        (JointState(position=[0.0] * 10), "start_state has 0 names but 10 positions"),
        (joint_state(position=STATE[:9]), "start_state has 10 names but 9 positions"),
        (joint_state(velocity=[0.0] * 3), "start_state.velocity has 3 entries for 10 names"),
        (joint_state(effort=[0.0] * 11), "start_state.effort has 11 entries for 10 names"),
        (joint_state(names=("", *JOINT_NAMES[1:])), "start_state.name is empty at [0]"),
        (joint_state(names=(*JOINT_NAMES[:9], "base_x")), "start_state.name names ['base_x'] more than once"),
        (joint_state(names=(*JOINT_NAMES[:9], "elbow")), "start_state lacks joints ['arm_joint_7']"),
        (joint_state(position=(NAN, *STATE[1:])), "start_state.position must be finite"),
        (joint_state(position=(*STATE[:9], INF)), "start_state.position must be finite"),
    ],
)
def test_a_bad_joint_state_is_refused(msg, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        validate.joint_state(msg)


@pytest.mark.parametrize(
    "state, words",
    [
        (STATE[:9], "start_state must be 10 numbers"),
        (np.r_[1e6, STATE[1:]], "start_state's base is 1e+06 m from the table, beyond workspace_radius 10.0 m"),
        (np.r_[0.6, -12.0, STATE[2:]], "beyond workspace_radius"),
        (np.r_[STATE[:4], 2.5, STATE[5:]], "start_state is more than 0.05 rad outside the URDF limits: arm_joint_2"),
        (np.r_[STATE[:9], -2.1], "outside the URDF limits: arm_joint_7 -2.100 not in [-2.000, 2.000]"),
        (np.r_[STATE[:2], NAN, STATE[3:]], "start_state must be finite"),
    ],
)
def test_a_start_state_outside_the_workspace_or_the_joint_limits_is_refused(state, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        validate.start_state(state, LOWER, UPPER, TABLE_POSE)


@pytest.mark.parametrize(
    "box, words",
    [
        (chair(xyz=(NAN, 0.0, 0.4)), "obstacles.boxes[0].pose.position must be finite"),
        (chair(q=(0.0, 0.0, INF, 1.0)), "obstacles.boxes[0].pose.orientation must be finite"),
        (chair(q=(0.0, 0.0, NAN, 1.0)), "obstacles.boxes[0].pose.orientation must be finite"),
        (chair(q=(0.0, 0.0, 0.0, 0.0)), "obstacles.boxes[0].pose.orientation is not a rotation"),
        (chair(size=(0.4, -0.1, 0.9)), "obstacles.boxes[0].size is non-positive on an axis (before any margin)"),
        (chair(size=(0.4, 0.0, 0.9)), "obstacles.boxes[0].size is non-positive"),  # 0 + 2 x 5 cm would pass
        (chair(size=(0.4, 0.4, INF)), "obstacles.boxes[0].size must be finite"),
    ],
)
def test_a_bad_obstacle_box_is_refused_before_the_margin(box, words):
    msg = ObstacleArray(boxes=[chair(id="chair_1"), box])
    msg.boxes.reverse()
    with pytest.raises(ValueError, match=re.escape(words)):
        validate.obstacle_array(msg, margin=0.05)


def test_obstacles_in_another_frame_are_refused():
    with pytest.raises(ValueError, match=re.escape("obstacles.header.frame_id must be one of")):
        validate.obstacle_array(ObstacleArray(header=Header(frame_id="base_link"), boxes=[chair()]))


@pytest.mark.parametrize(
    "box, words",
    [
        (((1.0, 1.0), (0.4, 0.4, 0.9), 0.0), "obstacles[0] must have a finite 3-D centre and size"),
        (((1.0, 1.0, 0.4), (0.4, -0.4, 0.9), 0.0), "obstacles[0] has a non-positive size"),
        (((1.0, 1.0, 0.4), (0.4, 0.4, 0.9), NAN), "obstacles[0] yaw must be finite"),
        (((1.0, 1.0, 0.4), (0.4, 0.4, INF), 0.0), "obstacles[0] size must be finite"),
        (((1.0, 1.0, 0.4), "big", 0.0), "obstacles[0] is not (centre_xyz, size_xyz, yaw)"),
    ],
)
def test_a_bad_obstacle_tuple_is_refused(box, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        validate.box(*box, "obstacles[0]")


@pytest.mark.parametrize(
    "stamp, now, words",
    [
        (0.0, 100.0, "/joint_states is unstamped"),
        (90.0, 100.0, "/joint_states is stale: 10.00 s old (at most 0.5 s)"),
        (110.0, 100.0, "/joint_states is stamped 10.00 s ahead of the clock"),
    ],
)
def test_stale_or_unstamped_data_is_refused_with_its_name_and_age(stamp, now, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        validate.age("/joint_states", stamp, now, 0.5)
