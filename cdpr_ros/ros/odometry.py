"""The end effector's pose and twist as ``nav_msgs/Odometry`` (the ROS way to say orientation).

``header.frame_id`` is the robot's frame (the parent), ``child_frame_id`` the end effector;
the pose is the end effector's position and orientation in the parent frame, the twist is in
the child frame (the nav_msgs convention, REP 105): linear = R^T v, angular = the body-frame
angular velocity, with R the body-to-parent rotation. A point-mass plant has no orientation:
identity and zero angular velocity.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry

from cdpr_ros.ros.contract import ODOMETRY_CHILD_FRAME
from cdpr_ros.ros.conversions import ns_to_stamp, set_xyz

IDENTITY_WXYZ = np.array([1.0, 0.0, 0.0, 0.0])


def rotation_matrix(wxyz: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) of the quaternion ``wxyz`` (w first, as MuJoCo stores it; scaled to
    unit length)."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def body_twist(wxyz: np.ndarray, velocity: np.ndarray,
               angular_velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The twist in the body frame: (R^T v, R^T w) from the parent-frame linear ``velocity``
    and ``angular_velocity`` (m/s, rad/s)."""
    rot_t = rotation_matrix(wxyz).T
    return (rot_t @ np.asarray(velocity, dtype=np.float64),
            rot_t @ np.asarray(angular_velocity, dtype=np.float64))


def odometry(stamp_ns: int, frame_id: str, position: np.ndarray, velocity: np.ndarray,
             orientation: np.ndarray | None = None, angular_velocity: np.ndarray | None = None,
             position_std: float = 0.0, velocity_std: float = 0.0) -> Any:
    """One ``nav_msgs/Odometry`` at ``stamp_ns`` (ROS time, ns) in ``frame_id``: ``position``
    (m), ``velocity`` (m/s, parent frame), ``orientation`` (w x y z, body to parent; None:
    identity) and ``angular_velocity`` (rad/s, parent frame; None: zero). The covariances'
    diagonals say the measurement noise (``position_std`` m, ``velocity_std`` m/s) on x, y, z;
    the rest is exact in simulation (0)."""
    quat = IDENTITY_WXYZ if orientation is None else np.asarray(orientation, dtype=np.float64)
    omega = np.zeros(3) if angular_velocity is None else angular_velocity
    linear, angular = body_twist(quat, velocity, omega)
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(stamp_ns, Time)
    msg.header.frame_id = frame_id
    msg.child_frame_id = ODOMETRY_CHILD_FRAME
    pose = msg.pose.pose
    set_xyz(pose.position, position)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = (
        float(c) for c in quat)
    set_xyz(msg.twist.twist.linear, linear)
    set_xyz(msg.twist.twist.angular, angular)
    msg.pose.covariance = _diagonal(position_std)
    msg.twist.covariance = _diagonal(velocity_std)
    return msg


def _diagonal(std: float) -> np.ndarray:
    """A 6 x 6 row-major covariance with ``std**2`` on the linear (x, y, z) diagonal."""
    cov = np.zeros(36)
    cov[[0, 7, 14]] = std * std
    return cov


def world_twist(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(linear (3,), angular (3,)) velocity of an Odometry message in its parent frame (m/s,
    rad/s): the child-frame twist turned back by the pose's orientation (R v, R w)."""
    rot = rotation_matrix(pose_of(msg)[1])
    t = msg.twist.twist
    return (rot @ np.array([t.linear.x, t.linear.y, t.linear.z]),
            rot @ np.array([t.angular.x, t.angular.y, t.angular.z]))


def pose_of(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), orientation w x y z (4,)) of an Odometry message."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([q.w, q.x, q.y, q.z])
