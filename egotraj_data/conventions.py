"""The conventions every EgoTraj array follows: frames, units, quaternion order, camera model.

There is one canonical convention; readers convert at their boundary (HOT3D CSVs are w-first,
Aria MPS files are x,y,z,w) and say so where they do.
"""

from __future__ import annotations

from enum import Enum


class QuaternionOrder(str, Enum):
    """Component order of a unit quaternion."""

    XYZW = "xyzw"
    """Scalar-last, as ``scipy.spatial.transform.Rotation.as_quat``. The schema's order."""
    WXYZ = "wxyz"
    """Scalar-first, as HOT3D's CSVs and JSON (``q_wo_w`` first, ``quaternion_wxyz``). Converted on read."""


class Frame(str, Enum):
    """Coordinate frames named in the schema."""

    FIRST_CAMERA = "first_camera"
    """The camera of the trajectory's first frame, OpenCV axes (x right, y down, z forward), metres."""
    CAMERA = "camera"
    """The camera of the frame at hand, OpenCV axes, metres."""
    IMAGE = "image"
    """Pixel coordinates: u to the right, v down, origin at the centre of the top-left pixel."""
    OBJECT_INITIAL = "object_initial"
    """Rotation relative to the object's pose at t=0, expressed in first-camera axes (identity at t=0)."""
    NONE = "none"
    """No frame (identifiers, text, scalars)."""


class CameraModel(str, Enum):
    """Camera models the schema can describe."""

    PINHOLE = "pinhole"
    """Undistorted pinhole: u = fx x/z + cx, v = fy y/z + cy."""


class RotationRepr(str, Enum):
    """How a rotation is written as three numbers for tokenisation."""

    RPY = "rpy"
    """Roll, pitch, yaw about the fixed x, y, z axes (extrinsic ``'xyz'`` in scipy), radians. The paper's."""
    ROTVEC = "rotvec"
    """Rotation vector (axis times angle, radians). The official release's."""


DEPTH_SCALE_MM = 1000.0
"""Depth PNGs store millimetres as uint16: metres = value / 1000; value 0 means no measurement."""

FPS = 20
"""Trajectory sampling rate of the dataset (frames per second), as the paper."""
