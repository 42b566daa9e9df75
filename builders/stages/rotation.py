"""Rotation and position from tracked 3D points.

Rotation and position from tracked 3D points: robust SVD (Kabsch) fits, refinement against the
first frame's object cloud, the minimal oriented bounding box, and the per-step fits from 2D tracks
(PnP, and 2D tracks with a weak depth term).

Everything is in first-frame camera coordinates (OpenCV axes, metres). ``M(t)`` is the rigid motion
with ``p(t) = M(t) p(0)``; the trajectory's rotation is ``R_M(t)`` and its position ``M(t) c0`` for the
initial centroid ``c0``.
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.clouds import make_cloud
from egotraj_builders.stages.track import sample_depth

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


def pnp_step(X0: np.ndarray, uv: np.ndarray, sel: np.ndarray, K: np.ndarray, pose_t: np.ndarray,
             init: np.ndarray) -> np.ndarray:
    """M(t) from first-frame 3D points and their 2D tracks at t (PnP, RANSAC then LM), given T_first_from_t.

    Frame t's depth is not used, so its (correlated) error cannot tilt the estimate.
    """
    import cv2

    if sel.sum() < 6:
        return init
    G0 = np.linalg.inv(pose_t) @ init  # object (first-frame coordinates) -> camera t
    rvec, _ = cv2.Rodrigues(G0[:3, :3])
    tvec = G0[:3, 3].reshape(3, 1)
    obj = np.ascontiguousarray(X0[sel], dtype=np.float64)
    img = np.ascontiguousarray(uv[sel], dtype=np.float64)
    ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, K, None, rvec.copy(), tvec.copy(), useExtrinsicGuess=True,
                                            iterationsCount=100, reprojectionError=2.0, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok or inl is None or len(inl) < 6:
        return init
    inl = inl.ravel()
    rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], K, None, rvec, tvec)
    G = np.eye(4)
    G[:3, :3] = cv2.Rodrigues(rvec)[0]
    G[:3, 3] = tvec.ravel()
    return pose_t @ G


def joint_step(X0, uv, depth_t, sel, K, pose_t, init, rel_sigma: float, px_sigma: float = 0.5) -> np.ndarray:
    """M(t) minimising reprojection error of the 2D tracks plus a weak depth term (robust, LM).

    Residuals per point: (projection - track) / ``px_sigma`` in pixels, and (z - depth_t) /
    (``rel_sigma`` z): the image fixes rotation and lateral motion precisely, depth only what the
    image cannot see (motion along the ray), so correlated depth error tilts the estimate far less.
    """
    from scipy.optimize import least_squares

    from egotraj_data.geometry import convert_rotation, se3

    if sel.sum() < 6:
        return init
    X = X0[sel]
    obs = uv[sel].astype(np.float64)
    z_obs = sample_depth(depth_t, obs)
    G0 = np.linalg.inv(pose_t) @ init

    def pose(x):
        return se3(convert_rotation(x[:3], "rotvec", "matrix") @ G0[:3, :3], G0[:3, 3] + x[3:])

    def resid(x):
        G = pose(x)
        q = X @ G[:3, :3].T + G[:3, 3]
        z = np.maximum(q[:, 2], 1e-3)
        r2 = np.stack([K[0, 0] * q[:, 0] / z + K[0, 2] - obs[:, 0], K[1, 1] * q[:, 1] / z + K[1, 2] - obs[:, 1]], 1)
        rz = np.where(np.isfinite(z_obs), (z - np.nan_to_num(z_obs)) / (rel_sigma * z), 0.0)
        return np.concatenate([(r2 / px_sigma).ravel(), rz])

    sol = least_squares(resid, np.zeros(6), loss="soft_l1", f_scale=2.0, max_nfev=50)
    return pose_t @ pose(sol.x)


def step_start(xyz: np.ndarray, ok: np.ndarray, tracks, previous: np.ndarray, t: int, K: np.ndarray,
               pose_t: np.ndarray, depth_t: np.ndarray, how: str = "kabsch", rel_sigma: float = 0.02) -> np.ndarray:
    """Step t's start: the tracks' 3D increment t-1 -> t applied to the ``previous`` motion, then PnP / joint.

    ``xyz`` (T, N, 3) tracked points in first-frame coordinates (metres), ``ok`` (T, N) where they have depth,
    ``tracks`` the 2D tracks (``uv``, ``visible``); ``how``: ``kabsch`` (the increment only), ``pnp`` or
    ``joint`` (:func:`pnp_step`, :func:`joint_step` from that start, ``rel_sigma`` the relative depth error).
    """
    both = ok[t] & ok[t - 1]
    init = robust_kabsch(xyz[t - 1, both], xyz[t, both])[0] @ previous if both.sum() >= 3 else previous
    sel = ok[0] & tracks.visible[t]
    if how == "pnp":
        init = pnp_step(xyz[0], tracks.uv[t], sel, K, pose_t, init)
    elif how == "joint":
        init = joint_step(xyz[0], tracks.uv[t], depth_t, sel, K, pose_t, init, rel_sigma)
    return init
