"""Depth calibration against the support plane: undo an estimated depth map's local scale error near the object.

A monocular depth estimate errs by a smooth scale field (a few per cent, varying over the image and
slowly over time). Near the manipulated object that field tilts the object's shape, and the tilt
changes as the object moves through the image, so per-step rotation fits inherit it. The surface the
object rests on (a table, a counter) is a plane that is static in the first frame's coordinates:

1. fit that plane once, in the first frame, around the object (RANSAC), then on the whole frame's
   points near it (least squares), so the fit spans far more of the image than the object and the
   field's local variation averages out;
2. for every frame t, move the plane into camera t with the camera poses, predict the plane's depth
   at the pixels around the object's current place, and fit the ratio predicted / estimated depth as
   an affine field ``a + b u' + c v'`` over the plane's pixels there (Huber IRLS);
3. multiply frame t's depth by that field.

Pure functions over arrays: depth (T, H, W) in metres (NaN or 0 = no measurement), K (3, 3), poses
``T_first_from_t`` (T, 4, 4), ``moving`` (T, H, W) bool: the object (and hand) hull per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egotraj_data.geometry import backproject_depth


@dataclass
class PlaneCalibration:
    """The support plane ``n·X = d`` in first-frame coordinates (metres), and per frame the affine field
    ``[a, b, c]`` (T, 3) over u' = u / W - 0.5, v' = v / H - 0.5, the pixels it used (T,), and whether it
    was applied (T,). ``plane`` is None when no support plane was found (nothing is changed)."""

    plane: tuple[np.ndarray, float] | None
    coeffs: np.ndarray
    n_pixels: np.ndarray
    applied: np.ndarray


def _affine_basis(u, v, size: tuple[int, int]) -> np.ndarray:
    """``[1, u', v']`` (..., 3) with u' = u / W - 0.5, v' = v / H - 0.5: the field is ``basis @ [a, b, c]``."""
    H, W = size
    u, v = np.asarray(u, float), np.asarray(v, float)
    return np.stack([np.ones_like(u), u / W - 0.5, v / H - 0.5], -1)


def fit_affine_ratio(uv: np.ndarray, ratio: np.ndarray, size: tuple[int, int], iters: int = 8,
                     huber: float = 1.5) -> np.ndarray:
    """Robust fit of ``ratio ≈ a + b u' + c v'`` (Huber IRLS, scale from the MAD); returns ``[a, b, c]``."""
    A = _affine_basis(uv[:, 0], uv[:, 1], size)
    w = np.ones(len(uv))
    coef = np.array([np.median(ratio), 0.0, 0.0])
    for _ in range(iters):
        sw = np.sqrt(w)
        coef = np.linalg.lstsq(A * sw[:, None], ratio * sw, rcond=None)[0]
        r = np.abs(ratio - A @ coef) / (huber * (1.4826 * np.median(np.abs(ratio - A @ coef)) + 1e-12))
        w = np.where(r <= 1, 1.0, 1.0 / np.maximum(r, 1e-12))
    return coef


def _ring(mask: np.ndarray, outer: int, inner: int) -> np.ndarray:
    import cv2

    m = mask.astype(np.uint8)
    k_out = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * outer + 1,) * 2)
    k_in = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * inner + 1,) * 2)
    return cv2.dilate(m, k_out).astype(bool) & ~cv2.dilate(m, k_in).astype(bool)


def _plane_lsq(points: np.ndarray) -> tuple[np.ndarray, float]:
    c = points.mean(0)
    n = np.linalg.svd(points - c, full_matrices=False)[2][-1]
    return n, float(n @ c)


def support_plane(depth0: np.ndarray, K: np.ndarray, moving0: np.ndarray, *, ring_px: int = 60,
                  inlier_m: float = 0.01, refine_m: float = 0.02, min_inliers: int = 500,
                  min_fraction: float = 0.1, seed: int = 0):
    """The plane under the object in the first frame: RANSAC on the ring around it, then least squares
    over every static point of the frame within ``refine_m`` of it (twice). None when not found, or when
    the plane holds less than ``min_fraction`` of the frame's static points (a pot's rim under a lid is
    no support plane to calibrate against)."""
    import open3d as o3d

    pts, valid = backproject_depth(np.nan_to_num(depth0, nan=0.0), K)
    static = valid & ~moving0
    ring = _ring(moving0, ring_px, 2) & static
    if ring.sum() < min_inliers:
        return None
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[ring]))
    o3d.utility.random.seed(seed)
    model, inl = pc.segment_plane(inlier_m, 3, 500)
    if len(inl) < min_inliers:
        return None
    n, d = np.asarray(model[:3], float), -float(model[3])
    allp = pts[static]
    for _ in range(2):
        near = np.abs(allp @ n - d) < refine_m
        if near.sum() < max(min_inliers, min_fraction * len(allp)):
            return None
        n, d = _plane_lsq(allp[near])
    return n, d


def calibrate_to_plane(depth: np.ndarray, K: np.ndarray, poses: np.ndarray, moving: np.ndarray, *,
                       ring_px: int = 20, gap_px: int = 4, band: float = 0.05, min_pixels: int = 300,
                       min_support: float = 0.5, max_correction: float = 0.1,
                       keep_first_scale: bool = True) -> tuple[np.ndarray, PlaneCalibration]:
    """Depth maps with each frame's local scale field near the object fitted to the support plane.

    ``keep_first_scale``: the fields are divided by frame 0's value at the object, so the first frame's
    scale at the object (which the plane cannot know: it is fitted to the same depth) is kept and every
    other frame is brought to it; only tilt and drift are removed.
    A frame keeps its depth (``applied`` False) when fewer than ``min_pixels`` plane pixels, or less than
    ``min_support`` of the ring's pixels, lie on the plane around the object (a lid on a pot, an object
    held in front of a wall), or when the field departs from 1 by more than ``max_correction`` there.
    """
    T, H, W = depth.shape
    coeffs = np.tile(np.array([1.0, 0.0, 0.0]), (T, 1))
    n_px, applied = np.zeros(T, int), np.zeros(T, bool)
    plane = support_plane(depth[0], K, moving[0], ring_px=max(ring_px, 40))
    out = depth.astype(np.float32).copy()
    if plane is None:
        return out, PlaneCalibration(None, coeffs, n_px, applied)
    n0, d0 = plane
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu)], -1)
    basis = _affine_basis(uu, vv, (H, W))  # (H, W, 3)
    for t in range(T):
        R, c = poses[t][:3, :3], poses[t][:3, 3]  # X_first = R X_t + c
        n_t, d_t = R.T @ n0, d0 - n0 @ c  # the plane in camera t
        with np.errstate(divide="ignore", invalid="ignore"):
            z_plane = d_t / (rays @ n_t)
            ratio = z_plane / depth[t]
        around = _ring(moving[t], ring_px, gap_px) & np.isfinite(ratio) & (z_plane > 0)
        ring = around & (np.abs(ratio - 1) < band)
        if ring.sum() < max(min_pixels, min_support * around.sum()):  # the object must stand on the plane
            continue
        uv = np.stack([uu[ring], vv[ring]], 1)
        coef = fit_affine_ratio(uv, ratio[ring], (H, W))
        n_px[t] = int(ring.sum())
        if not np.isfinite(coef).all() or np.abs(basis[moving[t]] @ coef - 1).max(initial=0.0) > max_correction:
            continue
        coeffs[t], applied[t] = coef, True
    if keep_first_scale and applied[0]:  # the plane fixes tilt and drift, not the absolute scale: keep frame 0's
        v0, u0 = np.nonzero(moving[0])
        coeffs[applied] /= _affine_basis(u0.mean(), v0.mean(), (H, W)) @ coeffs[0]
    for t in np.flatnonzero(applied):
        out[t] = (depth[t] * (basis @ coeffs[t])).astype(np.float32)
    return out, PlaneCalibration(plane, coeffs, n_px, applied)
