"""Trajectories from known poses (HOT3D ground truth, the synthetic world): first-frame camera
coordinates, rotation relative to t = 0 (the official release got both wrong: it kept absolute
rotations and per-step camera frames).
"""

from __future__ import annotations

import numpy as np

from egotraj_data.geometry import matrix_to_quat, matrix_to_rotvec, se3_inverse


def relative_motion(T_world_cam0: np.ndarray, T_world_obj: np.ndarray) -> np.ndarray:
    """(T, 4, 4) motions ``M(t) = T_c0_w T_w_o(t) T_w_o(0)⁻¹ T_w_c0`` with ``p_c0(t) = M(t) p_c0(0)``."""
    T_c0_o = se3_inverse(T_world_cam0) @ T_world_obj
    return T_c0_o @ se3_inverse(T_c0_o[0])


def trajectory_from_poses(T_world_cam: np.ndarray, T_world_obj: np.ndarray, centroid0: np.ndarray) -> dict:
    """``positions`` (T,3), ``rotvecs`` (T,3), ``quaternions`` (T,4, xyzw), ``camera_poses`` (T,4,4,
    T_first_from_t) from world poses of camera and object and the initial centroid (first-camera)."""
    M = relative_motion(T_world_cam[0], T_world_obj)
    R = M[:, :3, :3]
    return {"positions": np.einsum("tij,j->ti", R, centroid0) + M[:, :3, 3], "rotvecs": matrix_to_rotvec(R),
            "quaternions": matrix_to_quat(R), "camera_poses": se3_inverse(T_world_cam[0]) @ T_world_cam}
