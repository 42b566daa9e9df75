"""Ground-truth trajectories of the synthetic world, by the definitions in ``docs/ground_truth.md``.

For the object points visible in the first frame: ``position(t)`` is their centroid moved by the
object's true rigid motion, ``rotation(t)`` the object's rotation relative to t=0, both in the first
frame's camera coordinates (OpenCV axes, metres); ``camera_pose(t) = T_first_from_t``.
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.poses import relative_motion, trajectory_from_poses

from egotraj_data.geometry import backproject_depth

__all__ = ["relative_motion", "trajectory", "visible_points"]


def visible_points(depth0: np.ndarray, instance0: np.ndarray, instance_id: int, K: np.ndarray) -> np.ndarray:
    """(N, 3) first-camera points of the object pixels with depth in the first frame."""
    pts, valid = backproject_depth(depth0, K)
    sel = valid & (instance0 == instance_id)
    return pts[sel]


def trajectory(T_world_cam: np.ndarray, T_world_obj: np.ndarray, centroid0: np.ndarray) -> dict[str, np.ndarray]:
    """Ground truth for one clip (see :func:`egotraj_builders.stages.poses.trajectory_from_poses`)."""
    return trajectory_from_poses(T_world_cam, T_world_obj, centroid0)
