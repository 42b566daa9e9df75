"""Rotation and position from tracked 3D points.

Rotation and position from tracked 3D points: robust SVD (Kabsch) fits, refinement against the
first frame's object cloud, and the minimal oriented bounding box.

Everything is in first-frame camera coordinates (OpenCV axes, metres). ``M(t)`` is the rigid motion
with ``p(t) = M(t) p(0)``; the trajectory's rotation is ``R_M(t)`` and its position ``M(t) c0`` for the
initial centroid ``c0``.
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.clouds import make_cloud

from egotraj_data.geometry import kabsch, se3


def robust_kabsch(src: np.ndarray, dst: np.ndarray, *, iters: int = 6, keep: float = 0.8,
                  min_points: int = 3, floor: float = 0.003) -> tuple[np.ndarray, np.ndarray]:
    """Rigid fit ``dst ≈ R src + t`` robust to outlier tracks by iterative trimming.

    Each round refits on the inliers: the ``keep`` fraction with the smallest residuals, further
    limited to residuals below ``max(3 x median, floor)`` metres.

    Returns:
        ``(T (4, 4), inliers (N,) bool)``.
    """
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    if len(src) < min_points:
        raise ValueError(f"robust_kabsch needs >= {min_points} points, got {len(src)}")
    inl = np.ones(len(src), bool)
    R, t, _ = kabsch(src, dst)
    for _ in range(iters):
        res = np.linalg.norm(src @ R.T + t - dst, axis=1)
        cut = min(np.quantile(res, keep), max(3 * np.median(res), floor))
        new = res <= cut
        if new.sum() < min_points:
            break
        R, t, _ = kabsch(src[new], dst[new])
        if np.array_equal(new, inl):
            break
        inl = new
    return se3(R, t), inl


def refine_against_first(source, target_pts: np.ndarray, target_rgb: np.ndarray, init: np.ndarray, *,
                         max_dist: float = 0.01, kernel_k: float = 0.005, iterations: int = 30,
                         colored: bool = True, lambda_geometric: float = 0.968) -> tuple[np.ndarray, float, float]:
    """Refine ``init`` (source -> target) with colored (or point-to-plane) ICP and a Tukey kernel.

    ``source`` is the first frame's object cloud (an Open3D cloud with colours and normals);
    the target is frame t's cloud near the predicted object. The robust kernel is essential: the
    default L2 colored ICP drifts at fine voxels (outliers at depth edges).

    Returns:
        ``(T (4, 4), fitness, inlier_rmse)``.
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    if len(target_pts) < 10:
        return init, 0.0, float("nan")
    target = make_cloud(target_pts, target_rgb, normal_radius=3 * max_dist)
    crit = reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=iterations)
    kernel = reg.TukeyLoss(k=kernel_k)
    try:
        if colored:
            est = reg.TransformationEstimationForColoredICP(lambda_geometric=lambda_geometric, kernel=kernel)
            res = reg.registration_colored_icp(source, target, max_dist, init, est, crit)
        else:
            est = reg.TransformationEstimationPointToPlane(kernel)
            res = reg.registration_icp(source, target, max_dist, init, est, crit)
    except RuntimeError:  # "No correspondences found": keep the initial estimate
        return init, 0.0, float("nan")
    return np.asarray(res.transformation), float(res.fitness), float(res.inlier_rmse)


def minimal_bbox(points: np.ndarray) -> np.ndarray:
    """(8, 3) corners of the minimal oriented bounding box of ``points`` (Open3D's minimal OBB)."""
    pc = make_cloud(points)
    if len(points) < 4:
        c = np.asarray(points, float).mean(0) if len(points) else np.zeros(3)
        return np.tile(c, (8, 1))
    try:
        obb = pc.get_minimal_oriented_bounding_box(robust=True)
    except RuntimeError:  # degenerate (coplanar) points
        obb = pc.get_axis_aligned_bounding_box().get_oriented_bounding_box()
    return np.asarray(obb.get_box_points())
