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

The plane fitted to the depth has the depth's own scale error, so by default the fields are normalised
to frame 0's scale at the object (only tilt and drift are removed). When the camera poses are metric and
independent of the depth (given: Aria MPS, HOT3D headset poses), the plane's true distance is
observable: :func:`~egotraj_builders.stages.photometric_plane.photometric_plane` aligns the first frame's table pixels with every later frame
through the plane-induced warp (the poses' translation gives parallax) and solves for the plane's
``n / d``; the fields then bring every frame to metric depth near the object.

Pure functions over arrays: depth (T, H, W) in metres (NaN or 0 = no measurement), K (3, 3), poses
``T_first_from_t`` (T, 4, 4), ``moving`` (T, H, W) bool: the object (and hand) hull per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egotraj_data.geometry import backproject_depth, backproject_pixels


@dataclass
class PlaneCalibration:
    """The support-plane depth calibration of a clip.

    The support plane ``n·X = d`` in first-frame coordinates (metres), and per frame the affine field
    ``[a, b, c]`` (T, 3) over u' = u / W - 0.5, v' = v / H - 0.5, the pixels it used (T,), and whether it
    was applied (T,). ``plane`` is None when no support plane was found (nothing is changed).
    """

    plane: tuple[np.ndarray, float] | None
    coeffs: np.ndarray
    n_pixels: np.ndarray
    applied: np.ndarray
    scale: str = "first"  # whose scale the depth has after calibration: "first", "plane" or "photometric"
    photometric: dict | None = None  # photometric_plane's report (pixels, frames, relative sd, change, band)
    object_scale: dict | None = None  # object_scale's report (scale, rel_sd, pixels, frames, baseline, reason)


def _affine_basis(u, v, size: tuple[int, int]) -> np.ndarray:
    """``[1, u', v']`` (..., 3) with u' = u / W - 0.5, v' = v / H - 0.5: the field is ``basis @ [a, b, c]``."""
    H, W = size
    u, v = np.asarray(u, float), np.asarray(v, float)
    return np.stack([np.ones_like(u), u / W - 0.5, v / H - 0.5], -1)


def _huber_weights(res: np.ndarray, k: float = 1.5, eps: float = 1e-12) -> np.ndarray:
    """IRLS weights of the Huber loss: 1 within ``k`` robust sigmas (1.4826 MAD) of 0, ``k sigma / |r|`` beyond."""
    scale = k * (1.4826 * np.median(np.abs(res)) + eps)
    return np.minimum(1.0, scale / np.maximum(np.abs(res), 1e-12))


def _centroid(mask: np.ndarray) -> tuple[float, float] | None:
    """Mean pixel ``(u, v)`` of a boolean mask, None when it is empty."""
    v, u = np.nonzero(mask)
    return (float(u.mean()), float(v.mean())) if len(u) else None


def fit_affine_ratio(uv: np.ndarray, ratio: np.ndarray, size: tuple[int, int], iters: int = 8,
                     huber: float = 1.5) -> np.ndarray:
    """Robust fit of ``ratio ≈ a + b u' + c v'`` (Huber IRLS, scale from the MAD); returns ``[a, b, c]``."""
    A = _affine_basis(uv[:, 0], uv[:, 1], size)
    w = np.ones(len(uv))
    coef = np.array([np.median(ratio), 0.0, 0.0])
    for _ in range(iters):
        sw = np.sqrt(w)
        coef = np.linalg.lstsq(A * sw[:, None], ratio * sw, rcond=None)[0]
        w = _huber_weights(ratio - A @ coef, huber)
    return coef


def _ring(mask: np.ndarray, outer: int, inner: int) -> np.ndarray:
    import cv2

    m = mask.astype(np.uint8)
    k_out = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * outer + 1,) * 2)
    k_in = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * inner + 1,) * 2)
    return cv2.dilate(m, k_out).astype(bool) & ~cv2.dilate(m, k_in).astype(bool)


def plane_roughness(depth0: np.ndarray, K: np.ndarray, plane: tuple[np.ndarray, float], mask0: np.ndarray, *,
                    inner_px: int = 4, outer_px: int = 60, max_rel: float = 0.15, min_pixels: int = 200,
                    iters: int = 10) -> float:
    """How far a depth map bends a flat table near the object: a measure of its error's level there.

    The pixels ``inner_px`` to ``outer_px`` around the object ``mask0`` that lie within ``max_rel`` (relative)
    of the support plane ``(n, d)`` (first-frame coordinates, metres) get a least-squares plane of their own;
    the result is the robust spread (1.4826 times the median absolute deviation) of their relative distance
    to it. A flat table read by exact depth gives 0; the smooth scale field of a monocular estimate bends it,
    and bends the object beside it the same way. NaN with fewer than ``min_pixels`` such pixels.

    The plane is refitted on the points within 3 robust sigmas, until they stay the same (at most ``iters``
    times): clutter on the table is no part of its bend. The first points are those within 3 robust sigmas
    of ``plane`` itself, about their median distance from it (so a metric plane and the depth's own give the
    same figure), not all of them: a least-squares plane through the clutter too is tilted, and then what
    lies within 3 of its sigmas is a mix that never comes clean. On diagnosis takes read with exact depth,
    where the figure should be about 0, a jar under a lid and boxes beside a bowl at a table's edge gave
    3.0 % and 5.7 %, and the object's own scale fit (:mod:`object_scale`), weighed against that, put the
    first frame 2.1 and 2.3 cm off; from the plane's points, 0.02 % and 0.03 %, and 0.06 and 0.13 cm.
    """
    n, d = np.asarray(plane[0], float), float(plane[1])
    pts, valid = backproject_depth(np.nan_to_num(depth0, nan=0.0), K)
    with np.errstate(invalid="ignore", divide="ignore"):
        near = valid & _ring(mask0, outer_px, inner_px) & (np.abs((pts @ n - d) / d) < max_rel)
    if near.sum() < min_pixels:
        return float("nan")
    P = pts[near]
    r = (P @ n - d) / abs(d)
    r = r - np.median(r)
    inl = np.abs(r) <= 3 * 1.4826 * np.median(np.abs(r))
    for _ in range(max(iters, 1)):
        n, d = _plane_lsq(P[inl])
        r = (P @ n - d) / abs(d)
        sigma = 1.4826 * np.median(np.abs(r[inl]))
        new = np.abs(r) <= 3 * sigma  # <=: a spread of 0 (a table read exactly) keeps its points
        if (new == inl).all():
            break
        inl = new
    return float(sigma)


def _plane_lsq(points: np.ndarray) -> tuple[np.ndarray, float]:
    c = points.mean(0)
    n = np.linalg.svd(points - c, full_matrices=False)[2][-1]
    return n, float(n @ c)


def support_plane(depth0: np.ndarray, K: np.ndarray, moving0: np.ndarray, *, object0: np.ndarray | None = None,
                  ring_px: int = 60, inlier_m: float = 0.01, refine_m: float = 0.02, min_inliers: int = 500,
                  min_fraction: float = 0.1, max_gap: float = 0.25, tries: int = 3, seed: int = 0):
    """Find the support plane under the object.

    The plane under the object in the first frame: RANSAC on the ring around it, then least squares
    over every static point of the frame within ``refine_m`` of it (twice). None when not found, or when
    the plane holds less than ``min_fraction`` of the frame's static points (a pot's rim under a lid is
    no support plane to calibrate against). The plane must be one the object can rest on: the object
    (the points of the mask ``object0``, two pixels in from its edge; ``moving0``'s where it is None) not
    behind it, and its nearest points within ``max_gap`` metres of it. Else the ring's next largest plane
    is tried, up to ``tries`` planes: behind an object on a riser the ring also holds the room's wall, and
    that can outnumber the table (3 of 40 diagnosis clips; the wall was 1.9-2.9 m from the object).
    """
    import open3d as o3d

    pts, valid = backproject_depth(np.nan_to_num(depth0, nan=0.0), K)
    static = valid & ~moving0
    ring = _ring(moving0, ring_px, 2) & static
    if ring.sum() < min_inliers:
        return None
    candidates, obj = pts[ring], pts[valid & (moving0 if object0 is None else _eroded(object0, 2))]
    allp = pts[static]
    o3d.utility.random.seed(seed)
    for _ in range(tries):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(candidates))
        model, inl = pc.segment_plane(inlier_m, 3, 500)
        if len(inl) < min_inliers:
            return None
        n, d = np.asarray(model[:3], float), -float(model[3])
        for _ in range(2):
            near = np.abs(allp @ n - d) < refine_m
            if near.sum() < max(min_inliers, min_fraction * len(allp)):
                return None
            n, d = _plane_lsq(allp[near])
        if _can_hold(obj, n, d, max_gap, refine_m):
            return n, d
        candidates = np.delete(candidates, inl, axis=0)
    return None


def _eroded(mask: np.ndarray, px: int) -> np.ndarray:
    import cv2

    return cv2.erode(mask.astype(np.uint8), np.ones((2 * px + 1,) * 2, np.uint8)).astype(bool)


def _can_hold(obj: np.ndarray, n: np.ndarray, d: float, max_gap: float, tol: float) -> bool:
    """Whether the object's points ``obj`` (N, 3) can rest on the plane ``n·X = d`` (metres).

    They must not lie behind it as the camera (the origin) sees it, beyond ``tol``, and their nearest
    (5th percentile) must lie within ``max_gap`` of it.
    """
    if not len(obj):
        return True
    h = (obj @ n - d) * (1.0 if d < 0 else -1.0)  # > 0 on the camera's side
    return bool(np.median(h) >= -tol and np.percentile(np.abs(h), 5) <= max_gap)


def plane_in_camera(plane: tuple[np.ndarray, float], pose: np.ndarray) -> tuple[np.ndarray, float]:
    """The plane ``n·X = d`` of first-frame coordinates (metres) in camera t's, ``pose`` = ``T_first_from_t``."""
    n, d = plane
    R, c = pose[:3, :3], pose[:3, 3]  # X_first = R X_t + c
    return R.T @ n, d - n @ c


def _frame_field(depth_t, pose_t, plane, moving_t, grid, ring_px: int, gap_px: int, band: float,
                 min_pixels: int, min_support: float) -> tuple[np.ndarray | None, int]:
    """Frame t's affine field ``[a, b, c]`` of plane depth / estimated depth on the ring around the object.

    Returns the field and the ring pixels it used; ``(None, 0)`` when the object does not stand on the plane
    there. ``grid``: pixel coordinates ``(u, v)`` (H, W) and their rays (H, W, 3) with z = 1.
    """
    uu, vv, rays = grid
    H, W = depth_t.shape
    n_t, d_t = plane_in_camera(plane, pose_t)
    with np.errstate(divide="ignore", invalid="ignore"):
        z_plane = d_t / (rays @ n_t)
        ratio = z_plane / depth_t
    around = _ring(moving_t, ring_px, gap_px) & np.isfinite(ratio) & (z_plane > 0)
    ring = around & (np.abs(ratio - 1) < band)
    if ring.sum() < max(min_pixels, min_support * around.sum()):  # the object must stand on the plane
        return None, 0
    uv = np.stack([uu[ring], vv[ring]], 1)
    return fit_affine_ratio(uv, ratio[ring], (H, W)), int(ring.sum())


def calibrate_to_plane(depth: np.ndarray, K: np.ndarray, poses: np.ndarray, moving: np.ndarray, *,
                       images: np.ndarray | None = None, metric_poses: bool = False, scale: str = "auto",
                       ring_px: int = 20, gap_px: int = 4, band: float = 0.05, min_pixels: int = 300,
                       min_support: float = 0.5, max_correction: float = 0.1, plane_ring_px: int = 40,
                       photometric: dict | None = None,
                       object0: np.ndarray | None = None) -> tuple[np.ndarray, PlaneCalibration]:
    """Depth maps with each frame's local scale field near the object fitted to the support plane.

    ``scale`` says which scale the result has:

    - ``"first"``: the fields are divided by frame 0's value at the object, so the first frame's scale
      at the object (which a plane fitted to the same depth cannot know) is kept and every other
      frame is brought to it; only tilt and drift are removed;
    - ``"plane"``: the plane's own scale (the depth's scale averaged over the table);
    - ``"photometric"``: the plane's metric distance measured by ``photometric_plane.photometric_plane`` from
      ``images`` and the poses, which must then be metric and independent of the depth; where that fit
      is rejected, ``"first"``; frames the calibration skips take the nearest calibrated frame's
      correction at its object, so the scale does not jump;
    - ``"auto"``: ``"photometric"`` when ``metric_poses`` and ``images`` are given, else ``"first"``.

    A frame keeps its depth (``applied`` False) when fewer than ``min_pixels`` plane pixels, or less than
    ``min_support`` of the ring's pixels, lie on the plane around the object (a lid on a pot, an object
    held in front of a wall), or when the field departs from 1 by more than ``max_correction`` there.
    The plane itself is fitted on a wider ring, ``plane_ring_px`` around the first frame's object
    (:func:`support_plane`, which checks that the object, the mask ``object0`` where given, can rest on it),
    the fields on ``ring_px`` around each frame's. ``photometric``: keyword arguments of
    ``photometric_plane.photometric_plane``.
    """
    if scale not in ("auto", "first", "plane", "photometric"):
        raise ValueError(f"scale must be 'auto', 'first', 'plane' or 'photometric', got {scale!r}")
    if scale == "auto":
        scale = "photometric" if metric_poses and images is not None else "first"
    if scale == "photometric" and images is None:
        raise ValueError("scale 'photometric' needs the clip's images")
    T, H, W = depth.shape
    coeffs = np.tile(np.array([1.0, 0.0, 0.0]), (T, 1))
    n_px, applied = np.zeros(T, int), np.zeros(T, bool)
    plane = support_plane(depth[0], K, moving[0], object0=object0, ring_px=plane_ring_px)
    out = depth.astype(np.float32).copy()
    if plane is None:
        return out, PlaneCalibration(None, coeffs, n_px, applied, "none")
    report = None
    if scale == "photometric":
        from egotraj_builders.stages.photometric_plane import photometric_plane

        rough = plane_roughness(depth[0], K, plane, moving[0] if object0 is None else object0)
        metric, report = photometric_plane(images, K, poses, plane, depth, moving,
                                           **{"depth_roughness": rough, **(photometric or {})})
        plane, scale = (metric, "photometric") if metric is not None else (plane, "first")
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    basis = _affine_basis(uu, vv, (H, W))  # (H, W, 3)
    rays = backproject_pixels(np.stack([uu, vv], -1), np.ones_like(uu), K)  # (H, W, 3), z = 1
    for t in range(T):
        coef, n_px[t] = _frame_field(depth[t], poses[t], plane, moving[t], (uu, vv, rays), ring_px, gap_px, band,
                                     min_pixels, min_support)
        if coef is None or not np.isfinite(coef).all():
            continue
        if np.abs(basis[moving[t]] @ coef - 1).max(initial=0.0) > max_correction:
            continue
        coeffs[t], applied[t] = coef, True

    _apply_fields(out, depth, coeffs, applied, basis, moving, scale)
    return out, PlaneCalibration(plane, coeffs, n_px, applied, scale, report)


def _apply_fields(out, depth, coeffs, applied, basis, moving, scale: str) -> None:
    """Apply the per-frame depth fields.

    Rescale ``out`` (in place) by each calibrated frame's field; normalise to frame 0's scale at the object
    (``first``), or give skipped frames the nearest calibrated frame's scale (``photometric``).
    """
    H, W = depth.shape[1:]

    def at_object(t: int) -> float:
        c = _centroid(moving[t])
        return float(_affine_basis(*c, (H, W)) @ coeffs[t]) if c else float(coeffs[t, 0])

    if scale == "first" and applied[0]:  # the plane fixes tilt and drift, not the absolute scale: keep frame 0's
        coeffs[applied] /= at_object(0)
    for t in np.flatnonzero(applied):
        out[t] = (depth[t] * (basis @ coeffs[t])).astype(np.float32)
    if scale == "photometric" and applied.any():  # skipped frames: the nearest calibrated frame's scale
        done = np.flatnonzero(applied)
        for t in np.flatnonzero(~applied):
            src = int(done[np.argmin(np.abs(done - t))])
            coeffs[t] = [at_object(src), 0.0, 0.0]
            out[t] = (depth[t] * coeffs[t, 0]).astype(np.float32)
