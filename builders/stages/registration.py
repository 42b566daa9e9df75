"""Camera motion from RGB-D point-cloud registration (Open3D): normals, FPFH, RANSAC, colored ICP.

Clouds are built per frame in that frame's camera coordinates (OpenCV axes, metres) from the pixels
that are not dynamic (the manipulated object and hands move; the scene does not). Registering frame
t (source) onto frame k (target) gives ``T_k_from_t``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from egotraj_builders.stages.clouds import make_cloud

from egotraj_data.geometry import backproject_depth


@dataclass(frozen=True)
class RegistrationParams:
    """Parameters of one registration preset (metres, iterations)."""

    strategy: str = "keyframe"  # "keyframe": onto the first frame (or a later keyframe); "chain": t-1 -> t
    icp_voxels: tuple[float, ...] = (0.04, 0.02)  # coarse to fine colored-ICP voxel sizes
    icp_dist_factor: float = 1.5  # correspondence distance = factor x voxel (>= 1.5: see offline notes)
    icp_iterations: int = 30
    icp_relative: float = 1e-6
    kernel_k: float = 0.05  # Tukey loss scale; None-like 0 disables the robust kernel (L2)
    global_voxel: float = 0.05
    fpfh_radius: float = 0.25
    ransac_distance: float = 0.075
    ransac_iterations: int = 100_000
    ransac_confidence: float = 0.999
    always_global: bool = False  # run FPFH + RANSAC for every pair (paper / release), else as fallback
    min_fitness: float = 0.3  # below this, re-register globally / start a new keyframe
    depth_trunc: float = 1.2  # egocentric manipulation is near-field; far walls add scale error, not structure


PRESETS = {
    # what the paper states (appendix): RANSAC 0.03 (1e5 iterations, 0.999), colored ICP 0.008 (100 it., 1e-6)
    "paper": RegistrationParams(strategy="chain", icp_voxels=(0.01,), icp_dist_factor=0.8, icp_iterations=100,
                                global_voxel=0.01, fpfh_radius=0.05, ransac_distance=0.03, always_global=True,
                                kernel_k=0.0, depth_trunc=2.5),
    # what the official code ran: voxel 0.1, FPFH radius 0.5, RANSAC 0.15, colored ICP 0.04 x 30
    "release": RegistrationParams(strategy="chain", icp_voxels=(0.1,), icp_dist_factor=0.4, icp_iterations=30,
                                  global_voxel=0.1, fpfh_radius=0.5, ransac_distance=0.15, always_global=True,
                                  kernel_k=0.0, depth_trunc=2.5),
    # ours: every frame onto the first while overlap allows, robust multi-scale colored ICP
    "egotraj": RegistrationParams(),
}


def scene_cloud(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, dynamic: np.ndarray | None,
                voxel: float, trunc: float):
    """Coloured cloud of the static pixels of one frame, voxel-downsampled, with normals."""
    pts, valid = backproject_depth(depth, K)
    valid &= pts[..., 2] < trunc
    if dynamic is not None:
        valid &= ~dynamic
    return make_cloud(pts[valid], rgb[valid].astype(np.float64) / 255.0, voxel=voxel, normal_radius=2.5 * voxel)


MIN_POINTS = 30  # a cloud with fewer points (no depth there, everything masked) cannot be registered


def global_registration(src, tgt, p: RegistrationParams) -> np.ndarray | None:
    """FPFH features + RANSAC feature matching: a coarse ``T_tgt_from_src``; None if a cloud is too sparse."""
    import open3d as o3d

    if min(len(src.points), len(tgt.points)) < MIN_POINTS:
        return None

    reg = o3d.pipelines.registration
    feats = []
    o3d.utility.random.seed(0)  # RANSAC: reproducible builds
    for pc in (src, tgt):
        down = make_cloud(np.asarray(pc.points), np.asarray(pc.colors), voxel=p.global_voxel,
                          normal_radius=2 * p.global_voxel)
        f = reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=p.fpfh_radius, max_nn=100))
        feats.append((down, f))
    (s, fs), (t, ft) = feats
    res = reg.registration_ransac_based_on_feature_matching(
        s, t, fs, ft, True, p.ransac_distance, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(p.ransac_distance)],
        reg.RANSACConvergenceCriteria(p.ransac_iterations, p.ransac_confidence))
    return np.asarray(res.transformation)


def colored_icp(src_levels, tgt_levels, init: np.ndarray, p: RegistrationParams) -> tuple[np.ndarray, float, float]:
    """Multi-scale colored ICP over the preset's voxel levels; returns ``(T, fitness, inlier_rmse)``."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    T, fit, rmse = init, 0.0, float("nan")
    if init is None:
        return np.eye(4), 0.0, float("nan")
    for (s, t), voxel in zip(zip(src_levels, tgt_levels), p.icp_voxels):
        if min(len(s.points), len(t.points)) < MIN_POINTS or not (s.has_normals() and t.has_normals()):
            return T, 0.0, float("nan")
        dist = p.icp_dist_factor * voxel
        kernel = reg.TukeyLoss(k=p.kernel_k) if p.kernel_k > 0 else reg.L2Loss()
        crit = reg.ICPConvergenceCriteria(p.icp_relative, p.icp_relative, p.icp_iterations)
        try:
            res = reg.registration_colored_icp(
                s, t, dist, T, reg.TransformationEstimationForColoredICP(lambda_geometric=0.968, kernel=kernel), crit)
        except RuntimeError:  # "No correspondences found": keep the previous estimate, report fitness 0
            return T, 0.0, float("nan")
        T, fit, rmse = np.asarray(res.transformation), float(res.fitness), float(res.inlier_rmse)
    return T, fit, rmse


def register_sequence(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, dynamic: np.ndarray | None,
                      p: RegistrationParams, progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera poses ``T_first_from_t`` (T, 4, 4) with per-step fitness and inlier RMSE (1, 0 at t=0)."""
    n = len(rgb)
    levels = [[scene_cloud(rgb[t], depth[t], K, None if dynamic is None else dynamic[t], v, p.depth_trunc)
               for v in p.icp_voxels] for t in range(n)]
    poses = np.tile(np.eye(4), (n, 1, 1))
    fitness, rmse = np.ones(n), np.zeros(n)
    key = 0
    for t in range(1, n):
        if p.strategy == "chain":
            key = t - 1
        init = np.linalg.inv(poses[key]) @ poses[t - 1]  # T_key_from_(t-1): the last estimate
        if p.always_global:
            init = global_registration(levels[t][-1], levels[key][-1], p)
        T, fit, err = colored_icp(levels[t], levels[key], init, p)
        if fit < p.min_fitness and p.strategy == "keyframe" and key != t - 1:
            key = t - 1  # overlap with the keyframe is gone: the previous frame becomes the keyframe
            T, fit, err = colored_icp(levels[t], levels[key], np.eye(4), p)
        if fit < p.min_fitness and not p.always_global:
            T2, fit2, err2 = colored_icp(levels[t], levels[key], global_registration(levels[t][-1], levels[key][-1], p), p)
            if fit2 > fit:
                T, fit, err = T2, fit2, err2
        poses[t] = poses[key] @ T
        fitness[t], rmse[t] = fit, err
        if progress:
            progress(1)
    return poses, fitness, rmse
