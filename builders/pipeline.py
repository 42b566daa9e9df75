"""The extraction pipeline: a clip -> a 6DoF object trajectory in first-frame camera coordinates.

Stages (paper §3.1): rigidity/object name, segmentation, depth, 3D point tracking, camera motion
(registration), rotation and position (robust SVD fits refined against the first frame's object
cloud), curation. Each stage is a backend from a registry; :func:`extract` runs them and times each.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from egotraj_builders.backends.track import median_depth, sample_depth, sample_depth_robust
from egotraj_builders.clip import Clip
from egotraj_builders.config import PipelineConfig
from egotraj_builders.registry import CAMERA, DEPTH, RIGIDITY, SEGMENT, TRACK
from egotraj_builders.stages import curate
from egotraj_builders.stages.clouds import make_cloud
from egotraj_builders.stages.rotation import minimal_bbox, refine_against_first, robust_kabsch

from egotraj_data.geometry import (
    backproject_depth,
    backproject_pixels,
    matrix_to_quat,
    matrix_to_rotvec,
    transform_points,
)


@dataclass
class Extraction:
    """Pipeline output. Arrays are in first-frame camera coordinates (OpenCV axes), metres."""

    positions: np.ndarray | None = None  # (T, 3)
    rotvecs: np.ndarray | None = None  # (T, 3)
    quaternions: np.ndarray | None = None  # (T, 4) scalar-last
    camera_poses: np.ndarray | None = None  # (T, 4, 4) T_first_from_t
    init_bbox: np.ndarray | None = None  # (8, 3)
    points: np.ndarray | None = None  # (N, 6) first-frame object cloud xyz + rgb in [0, 1]
    mask: np.ndarray | None = None
    quality: dict = field(default_factory=dict)
    object_name: str | None = None
    is_rigid: bool | None = None
    seg_score: float = float("nan")
    dropped: curate.Drop | None = None
    timings: dict = field(default_factory=dict)  # seconds per stage
    calibration: object = None  # stages.support_plane.PlaneCalibration when depth_calibration is "plane"

    def to_json(self, frames: np.ndarray | None = None) -> dict:
        out = {k: None if getattr(self, k) is None else np.asarray(getattr(self, k)).tolist()
               for k in ("positions", "rotvecs", "quaternions", "camera_poses", "init_bbox")}
        T = 0 if self.positions is None else len(self.positions)
        out["frames"] = (np.arange(T) if frames is None else np.asarray(frames)).tolist()
        out["quality"] = {k: np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
                          for k, v in self.quality.items()}
        out.update(object_name=self.object_name, is_rigid=self.is_rigid, seg_score=self.seg_score,
                   dropped=None if self.dropped is None else {"stage": self.dropped.stage,
                                                              "reason": self.dropped.reason},
                   conventions={"frame": "first-frame camera, OpenCV axes (x right, y down, z forward)",
                                "units": "metres, radians", "quaternion": "xyzw (scalar-last)",
                                "camera_poses": "T_first_from_t"})
        return out


class _Timer:
    def __init__(self, timings: dict):
        self.timings = timings

    def __call__(self, name: str):
        timer = self

        class _Ctx:
            def __enter__(self):
                self.t0 = time.perf_counter()

            def __exit__(self, *exc):
                timer.timings[name] = timer.timings.get(name, 0.0) + time.perf_counter() - self.t0

        return _Ctx()


def _hull_masks(tracks, shape, dilate: int) -> np.ndarray:
    """Per-frame masks of the tracked object's convex hull, dilated (what registration must ignore)."""
    import cv2

    T = tracks.uv.shape[0]
    out = np.zeros((T, *shape), bool)
    k = np.ones((2 * dilate + 1,) * 2, np.uint8)
    for t in range(T):
        p = tracks.uv[t][tracks.visible[t]]
        if len(p) >= 3:
            m = np.zeros(shape, np.uint8)
            cv2.fillConvexPoly(m, cv2.convexHull(p.astype(np.float32)).astype(np.int32), 1)
            out[t] = cv2.dilate(m, k) > 0
    return out


def _object_cloud(clip: Clip, depth0: np.ndarray, mask: np.ndarray):
    pts, valid = backproject_depth(depth0, clip.K)
    sel = valid & mask
    return pts[sel], clip.rgb[0][sel].astype(np.float64) / 255.0


def _lift(tracks, depth, K, poses, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, 3) tracked points in first-frame coordinates and (T, N) validity (depth: k x k median)."""
    T, N = tracks.visible.shape
    xyz = np.full((T, N, 3), np.nan)
    for t in range(T):
        if tracks.xyz is not None:
            cam = tracks.xyz[t]
        else:
            uv = np.nan_to_num(tracks.uv[t])
            z = sample_depth_robust(depth[t], uv, k) if k > 1 else sample_depth(depth[t], uv)
            cam = backproject_pixels(uv, z, K)
        xyz[t] = transform_points(poses[t], cam)
    ok = tracks.visible & np.isfinite(xyz).all(-1)
    return xyz, ok


def _pnp(X0: np.ndarray, uv: np.ndarray, sel: np.ndarray, K: np.ndarray, pose_t: np.ndarray,
         init: np.ndarray) -> np.ndarray:
    """M(t) from first-frame 3D points and their 2D tracks at t (PnP, RANSAC then LM), given T_first_from_t.

    Frame t's depth is not used, so its (correlated) error cannot tilt the estimate.
    """
    import cv2

    if sel.sum() < 6:
        return init
    T_ct_c0 = np.linalg.inv(pose_t)
    G0 = T_ct_c0 @ init  # object (first-frame coordinates) -> camera t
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


def _joint_fit(X0, uv, depth_t, sel, K, pose_t, init, rel_sigma: float, px_sigma: float = 0.5) -> np.ndarray:
    """M(t) minimising reprojection error of the 2D tracks plus a weak depth term (robust, LM).

    Residuals per point: (projection - track) / ``px_sigma`` in pixels, and (z - depth_t) /
    (``rel_sigma`` z): the image fixes rotation and lateral motion precisely, depth only what the
    image cannot see (motion along the ray), so correlated depth error tilts the estimate far less.
    """
    from scipy.optimize import least_squares

    from egotraj_data.geometry import convert_rotation, se3

    if sel.sum() < 6:
        return init
    T_ct_c0 = np.linalg.inv(pose_t)
    X = X0[sel]
    obs = uv[sel].astype(np.float64)
    z_obs = sample_depth(depth_t, obs)
    G0 = T_ct_c0 @ init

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


def fit_motion(xyz: np.ndarray, ok: np.ndarray, source, clip: Clip, depth: np.ndarray, poses: np.ndarray,
               cfg: PipelineConfig, exclude: np.ndarray | None = None, clip_uv: np.ndarray | None = None,
               vis2d: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """Rigid motions M(t) (T, 4, 4) from the tracks, each refined against the first-frame object cloud.

    Quality per step: ``refine_fitness`` / ``refine_rmse`` of the colored-ICP refinement (0 / NaN where
    none ran) and ``refined`` (1 where the refinement was accepted and sets M(t); step 0 is the identity).
    """
    T = len(xyz)
    M = np.tile(np.eye(4), (T, 1, 1))
    fit_q, rmse_q, refined = np.zeros(T), np.full(T, np.nan), np.zeros(T)
    fit_q[0], rmse_q[0], refined[0] = 1.0, 0.0, 1.0
    src_pts = np.asarray(source.points)
    H, W = depth.shape[1:]
    for t in range(1, T):
        both = ok[t] & ok[t - 1]
        if both.sum() >= 3:  # increment t-1 -> t from the tracks, applied to the refined previous motion
            D, _ = robust_kabsch(xyz[t - 1, both], xyz[t, both])
            init = D @ M[t - 1]
        else:
            init = M[t - 1]
        if cfg.motion_init == "pnp" and clip_uv is not None:
            init = _pnp(xyz[0], clip_uv[t], ok[0] & vis2d[t], clip.K, poses[t], init)
        elif cfg.motion_init == "joint" and clip_uv is not None:
            init = _joint_fit(xyz[0], clip_uv[t], depth[t], ok[0] & vis2d[t], clip.K, poses[t], init,
                              cfg.depth_rel_sigma)
        if not cfg.refine and cfg.motion_init in ("pnp", "joint"):
            M[t] = init
            continue
        if not cfg.refine:
            keep = ok[0] & ok[t]
            M[t] = robust_kabsch(xyz[0, keep], xyz[t, keep])[0] if keep.sum() >= 3 else init
            continue
        pred = transform_points(init, src_pts)
        cam = transform_points(np.linalg.inv(poses[t]), pred)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = clip.K[0, 0] * cam[:, 0] / cam[:, 2] + clip.K[0, 2]
            v = clip.K[1, 1] * cam[:, 1] / cam[:, 2] + clip.K[1, 2]
        good = np.isfinite(u) & np.isfinite(v)
        if good.sum() < 3:
            M[t] = init
            continue
        m = 15
        x1, x2 = int(max(0, u[good].min() - m)), int(min(W, u[good].max() + m + 1))
        y1, y2 = int(max(0, v[good].min() - m)), int(min(H, v[good].max() + m + 1))
        win = np.zeros((H, W), bool)
        win[y1:y2, x1:x2] = True
        if exclude is not None:
            win &= ~exclude[t]
        crop = depth[t, y1:y2, x1:x2]
        if cfg.depth_window > 1:
            crop = median_depth(crop, cfg.depth_window)
        full = np.full(depth.shape[1:], np.nan, dtype=np.float32)
        full[y1:y2, x1:x2] = crop
        pts, valid = backproject_depth(np.where(win, full, np.nan), clip.K)
        tgt = transform_points(poses[t], pts[valid])
        rgb = clip.rgb[t][valid].astype(np.float64) / 255.0
        near = _near(tgt, pred, 2.0 * cfg.refine_max_dist)
        M[t], fit_q[t], rmse_q[t] = refine_against_first(source, tgt[near], rgb[near], init,
                                                         max_dist=cfg.refine_max_dist,
                                                         lambda_geometric=cfg.refine_lambda)
        if fit_q[t] < 0.3 or not rmse_q[t] <= cfg.refine_max_rmse:  # trust only a tight fit
            M[t] = init
        else:
            refined[t] = 1.0
    return M, {"refine_fitness": fit_q, "refine_rmse": rmse_q, "refined": refined}


def _near(points: np.ndarray, ref: np.ndarray, radius: float) -> np.ndarray:
    from scipy.spatial import cKDTree

    if not len(points):
        return np.zeros(0, bool)
    d, _ = cKDTree(ref).query(points, k=1, distance_upper_bound=radius)
    return np.isfinite(d)


def extract(clip: Clip, cfg: PipelineConfig, *, object_name: str | None = None, progress=None) -> Extraction:
    """Run every stage on ``clip``; a curation drop is reported in ``Extraction.dropped``, not raised."""
    res = Extraction()
    timer = _Timer(res.timings)
    with timer("rigidity"):
        rig = RIGIDITY.create(cfg.rigidity.backend, cfg.rigidity.params)
        text = clip.meta.get("action", "")
        res.object_name, res.is_rigid = rig.classify(text, object_name or clip.meta.get("object"))
    if res.is_rigid is False:
        res.dropped = curate.Drop("rigidity", f"'{res.object_name}' is not rigid")
        return res
    with timer("segment"):
        seg = SEGMENT.create(cfg.segment.backend, cfg.segment.params).segment(clip, res.object_name)
    res.mask, res.seg_score = seg.mask, seg.score
    with timer("depth"):
        depth = DEPTH.create(cfg.depth.backend, cfg.depth.params).estimate(clip)
    with timer("track"):
        tracker = TRACK.create(cfg.track.backend, cfg.track.params)
        kw = {"root": clip.root} if cfg.track.backend == "external" else {}
        tracks = tracker.track(clip.rgb, seg.mask, depth, **kw)
        if tracks.xyz is not None:  # 3D tracks from outside: their pixels by projection
            from egotraj_data.geometry import project

            tracks.uv = project(tracks.xyz, clip.K).astype(np.float32)
            tracks.visible &= np.isfinite(tracks.uv).all(-1)
    with timer("camera"):
        dynamic = _hull_masks(tracks, seg.mask.shape, cfg.dynamic_dilate_px)
        dynamic[0] |= seg.mask
        if seg.dynamic is not None:
            dynamic |= seg.dynamic
        cam = CAMERA.create(cfg.camera.backend, cfg.camera.params)
        work = Clip(clip.rgb, clip.K, depth, clip.mask, clip.meta, clip.camera_poses, clip.frames, clip.root)
        poses, reg_fit, reg_rmse = cam.estimate(work, dynamic, progress)
    if cfg.depth_calibration == "plane":
        from egotraj_builders.stages.support_plane import calibrate_to_plane

        with timer("calibrate"):
            # poses from outside (Aria MPS, HOT3D) are metric and independent of the depth: the plane's
            # true distance is then measurable from the images (photometric_plane)
            depth, res.calibration = calibrate_to_plane(depth, clip.K, poses, dynamic, images=clip.rgb,
                                                        metric_poses=cfg.camera.backend == "given",
                                                        **cfg.calibration_params)
    with timer("rotation"):
        pts0, rgb0 = _object_cloud(clip, depth[0], seg.mask)
        xyz, ok = _lift(tracks, depth, clip.K, poses, cfg.depth_window)
        n0 = int(ok[0].sum())
        if len(pts0) < 4 or n0 < 3:
            res.dropped = curate.Drop("track", f"only {n0} tracked points with depth")
            return res
        source = make_cloud(pts0, rgb0, voxel=cfg.refine_voxel, normal_radius=3 * cfg.refine_max_dist)
        M, qual = fit_motion(xyz, ok, source, clip, depth, poses, cfg, seg.dynamic, tracks.uv, tracks.visible)
        c0 = pts0.mean(0)
        res.positions = transform_points(M, c0[None])[:, 0]
        res.rotvecs = matrix_to_rotvec(M[:, :3, :3])
        res.quaternions = matrix_to_quat(M[:, :3, :3])
        res.camera_poses = poses
        res.init_bbox = minimal_bbox(pts0)
        res.points = _sample_cloud(pts0, rgb0, cfg.n_cloud_points)
    kept = (ok & ok[0]).sum(1) / max(1, n0)  # of the first frame's tracked points with depth
    res.quality = {"reg_fitness": reg_fit, "reg_rmse": reg_rmse, "track_kept": kept, **qual}
    if res.calibration is not None:  # per step: 1 where the support-plane calibration rescaled the depth
        res.quality["depth_calibrated"] = res.calibration.applied.astype(np.float32)
        res.quality["depth_scale"] = res.calibration.scale  # "first", "plane", "photometric" or "none"
        if res.calibration.photometric is not None:  # the metric plane fit: pixels, frames, rel_sd, change
            res.quality["photometric_plane"] = res.calibration.photometric
    support = np.where(qual["refined"] > 0, qual["refine_fitness"], 0.0)  # what pins each step to frame 0
    res.dropped = curate.check(is_rigid=res.is_rigid, seg_score=res.seg_score, mask=seg.mask, track_kept=kept,
                               n_points=n0, reg_fitness=reg_fit, cfg=cfg, refine_fitness=support)
    return res


def _sample_cloud(pts: np.ndarray, rgb: np.ndarray, n: int) -> np.ndarray:
    """Exactly ``n`` points (xyz + rgb, float32): a deterministic subsample, or repeats if fewer."""
    idx = np.linspace(0, len(pts) - 1, n).round().astype(int) if len(pts) else np.zeros(0, int)
    return np.concatenate([pts[idx], rgb[idx]], axis=1).astype(np.float32)
