"""Ground-truth trajectories of the synthetic world, by the definitions in ``docs/ground_truth.md``.

For the object points visible in the first frame: ``position(t)`` is their centroid moved by the
object's true rigid motion, ``rotation(t)`` the object's rotation relative to t=0, both in the first
frame's camera coordinates (OpenCV axes, metres); ``camera_pose(t) = T_first_from_t``. (The official release
got both wrong for HOT3D: it kept absolute rotations and per-step camera frames.)
"""

from __future__ import annotations

import numpy as np

from egotraj_data.geometry import backproject_depth, matrix_to_quat, matrix_to_rotvec, se3_inverse

__all__ = ["clip_truth", "relative_motion", "trajectory", "visible_points"]


def visible_points(depth0: np.ndarray, instance0: np.ndarray, instance_id: int, K: np.ndarray) -> np.ndarray:
    """(N, 3) first-camera points of the object pixels with depth in the first frame."""
    pts, valid = backproject_depth(depth0, K)
    sel = valid & (instance0 == instance_id)
    return pts[sel]


def relative_motion(T_world_cam0: np.ndarray, T_world_obj: np.ndarray) -> np.ndarray:
    """(T, 4, 4) motions ``M(t) = T_c0_w T_w_o(t) T_w_o(0)⁻¹ T_w_c0`` with ``p_c0(t) = M(t) p_c0(0)``."""
    T_c0_o = se3_inverse(T_world_cam0) @ T_world_obj
    return T_c0_o @ se3_inverse(T_c0_o[0])


def trajectory(T_world_cam: np.ndarray, T_world_obj: np.ndarray, centroid0: np.ndarray) -> dict[str, np.ndarray]:
    """Ground-truth trajectory arrays from world poses.

    ``positions`` (T,3), ``rotvecs`` (T,3), ``quaternions`` (T,4, xyzw), ``camera_poses`` (T,4,4,
    T_first_from_t) from world poses of camera and object and the initial centroid (first-camera).
    """
    M = relative_motion(T_world_cam[0], T_world_obj)
    R = M[:, :3, :3]
    return {"positions": np.einsum("tij,j->ti", R, centroid0) + M[:, :3, 3], "rotvecs": matrix_to_rotvec(R),
            "quaternions": matrix_to_quat(R), "camera_poses": se3_inverse(T_world_cam[0]) @ T_world_cam}


def clip_truth(T_world_cam: np.ndarray, T_world_obj: np.ndarray, depth0: np.ndarray, instance0: np.ndarray,
               instance_id: int, K: np.ndarray, category: str | None) -> dict:
    """A clip's ground truth as lists: :func:`trajectory` from its first frame's visible points, and the axis.

    ``T_world_*`` (T, 4, 4) per clip step; ``depth0`` (metres) and ``instance0`` the clip's first frame in its
    pixels (``K``). Adds ``n_visible_points``, ``symmetric`` (``category`` is a surface of revolution) and
    ``symmetry_axis`` (the object's local z in first-frame camera coordinates).
    """
    from egotraj_builders.synthetic.heldout import SYMMETRIC

    pts = visible_points(depth0, instance0, instance_id, K)
    centroid = pts.mean(0) if len(pts) else np.full(3, np.nan)
    out = {k: v.tolist() for k, v in trajectory(T_world_cam, T_world_obj, centroid).items()}
    out.update(n_visible_points=len(pts), symmetric=category in SYMMETRIC,
               symmetry_axis=(T_world_cam[0, :3, :3].T @ T_world_obj[0, :3, 2]).tolist())
    return out
