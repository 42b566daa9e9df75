"""The support plane's metric distance from images and metric camera poses (the plane-induced warp).

Used by :func:`egotraj_builders.stages.support_plane.calibrate_to_plane` with ``scale="photometric"``: the
depth's own plane has the depth's scale error, but a plane static in first-frame coordinates, seen from
metric camera poses that translate, warps frame 0's table pixels onto frame t's by an amount that depends on
its true distance. Gauss-Newton on ``m = n / d`` recovers that distance. The grey-level helpers
(:func:`grey_levels`, :func:`blurred_greys`, :func:`sample_grey`) serve the other photometric fits too
(:mod:`~egotraj_builders.stages.twist`).
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.support_plane import _centroid, _huber_weights, plane_in_camera

from egotraj_data.geometry import backproject_depth, backproject_pixels


def blurred_frames(gray: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blurred grey frames (T, H, W) float32 and their x / y derivatives (intensity per pixel)."""
    import cv2

    g = np.stack([cv2.GaussianBlur(f, (0, 0), sigma).astype(np.float32) for f in gray])
    gx = np.stack([cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3) / 8 for f in g])
    gy = np.stack([cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3) / 8 for f in g])
    return g, gx, gy


def grey_levels(rgb: np.ndarray) -> np.ndarray:
    """(H, W) float32 grey levels of an RGB frame."""
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)


def grey_frame(rgb: np.ndarray, sigma: float = 1.0) -> np.ndarray:
    """(H, W) float32 grey levels of an RGB frame, Gaussian-blurred by ``sigma`` pixels."""
    import cv2

    return cv2.GaussianBlur(grey_levels(rgb), (0, 0), sigma)


def blurred_greys(rgb: np.ndarray, cache: dict, frames: set[int]) -> dict:
    """Frame index -> blurred grey frame and its x / y derivatives for ``frames`` of ``rgb``, reusing ``cache``'s."""
    return {k: cache[k] if k in cache else blurred_frames(grey_levels(rgb[k])[None], 1.0) for k in frames}


def sample_grey(grey: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear grey levels at pixels ``uv`` (N, 2); NaN outside the image."""
    import cv2

    H, W = grey.shape
    uv = np.asarray(uv, np.float32)
    n, cols = len(uv), 1024  # remap's maps are images: fewer than 32767 rows
    pad = np.full((-n % cols, 2), -1.0, np.float32)
    maps = np.concatenate([uv, pad]).reshape(-1, cols, 2)
    out = cv2.remap(grey, np.ascontiguousarray(maps[..., 0]), np.ascontiguousarray(maps[..., 1]), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan).ravel()[:n]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    return np.where(inside, out, np.nan)


def _table_pixels(depth0: np.ndarray, K: np.ndarray, plane: tuple[np.ndarray, float], moving0: np.ndarray,
                  band: float, edge_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixels usable for the photometric plane fit.

    ``(v, u)`` of the first frame's pixels on the plane (within ``band`` of it, relative), static, and at
    least ``edge_px`` away from anything that is not (an occluding contour's gradient does not move with it).
    """
    import cv2

    n, d = plane
    pts, valid = backproject_depth(np.nan_to_num(depth0, nan=0.0), K)
    with np.errstate(invalid="ignore"):
        on = valid & ~moving0 & (np.abs(np.nan_to_num(pts @ n - d, nan=np.inf)) < band * d)
    on = cv2.erode(on.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * edge_px + 1,) * 2))
    return np.nonzero(on)


def photometric_normal_equations(X0, dX0, I0, frames, grads, inv, K, moving=None, depth=None):
    """One Gauss-Newton step's ``(A, b, weighted RSS, pixels used)`` of a photometric fit of static points.

    ``X0`` (N, 3): the points in first-frame coordinates (metres) at the current parameters, ``dX0``
    (N, 3, k) their derivatives by the k parameters, ``I0`` (N,) their reference intensities; ``grads``: the
    blurred frames and their x / y derivatives by frame; ``inv``: ``T_t_from_first`` per frame. Each frame in
    ``frames`` carries the points in, compares their intensity there (a gain and bias per frame for exposure,
    Huber weights) and adds to the normal equations. A point is skipped in a frame where it leaves the image,
    falls on ``moving[t]`` or lies more than 5 % behind ``depth[t]`` (an occluder), when those are given.
    """
    import cv2

    g, gx, gy = grads
    H, W = g[frames[0]].shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    k = dX0.shape[2]
    A, b, wrss, used = np.zeros((k, k)), np.zeros(k), 0.0, 0
    for t in frames:
        R, tt = inv[t][:3, :3], inv[t][:3, 3]
        Xt = X0 @ R.T + tt
        z = Xt[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = fx * Xt[:, 0] / z + cx, fy * Xt[:, 1] / z + cy
            ok = (z > 0) & (u > 1) & (u < W - 2) & (v > 1) & (v < H - 2)
        ui = np.clip(np.rint(np.nan_to_num(u)), 0, W - 1).astype(int)
        vi = np.clip(np.rint(np.nan_to_num(v)), 0, H - 1).astype(int)
        with np.errstate(invalid="ignore"):
            if moving is not None:
                ok &= ~moving[t][vi, ui]
            if depth is not None:
                ok &= ~(depth[t][vi, ui] < 0.95 * z)
        if ok.sum() < 100:
            continue
        mu, mv = u[ok].astype(np.float32)[:, None], v[ok].astype(np.float32)[:, None]
        It, Gx, Gy = (cv2.remap(img, mu, mv, cv2.INTER_LINEAR)[:, 0] for img in (g[t], gx[t], gy[t]))
        gain, bias = np.linalg.lstsq(np.c_[It, np.ones(len(It))], I0[ok], rcond=None)[0]
        res = gain * It + bias - I0[ok]
        w = _huber_weights(res, 1.5, eps=1e-6)
        zt, X = z[ok], Xt[ok]
        dIdX = gain * np.stack([Gx * fx / zt, Gy * fy / zt, -(Gx * fx * X[:, 0] + Gy * fy * X[:, 1]) / zt**2], 1)
        J = np.einsum("ni,nik->nk", dIdX @ R, dX0[ok])
        A += (J * w[:, None]).T @ J
        b += (J * w[:, None]).T @ res
        wrss, used = wrss + float((w * res**2).sum()), used + len(res)
    return A, b, wrss, used


def _plane_points(m, r):
    """The points ``X = r / (m·r)`` of rays ``r`` on the plane ``m·X = 1`` and ``dX / dm = -X X^T``."""
    X0 = r / (r @ m)[:, None]
    return X0, -X0[:, :, None] * X0[:, None, :]


def photometric_plane(images: np.ndarray, K: np.ndarray, poses: np.ndarray, plane: tuple[np.ndarray, float],
                      depth: np.ndarray, moving: np.ndarray, *, frame_step: int = 2, max_pixels: int = 20000,
                      blurs: tuple[float, ...] = (2.0, 1.0), iters: int = 10, band: float = 0.02,
                      edge_px: int = 6, min_pixels: int = 2000, max_change: float = 0.1,
                      max_rel_sd: float = 0.005, max_disagreement: float | None = 0.015,
                      noise_band: float | None = 3.0, depth_roughness: float = 0.0, both_references: bool = True,
                      ) -> tuple[tuple[np.ndarray, float] | None, dict]:
    """The support plane in metric units, from the images and metric camera poses.

    A first-frame pixel ``x`` on the plane ``m·X = 1`` (``m = n / d``) is the point ``X = r / (m·r)``
    on its ray ``r``; the poses carry it into frame t. Gauss-Newton on ``m`` minimises the robust
    (Huber) photometric difference between frame 0 and every ``frame_step``-th frame (a gain and bias
    per frame for exposure), coarse to fine over ``blurs`` (Gaussian sigmas, px). The depth's own plane
    is the start; its table pixels (within ``band`` of it, ``edge_px`` away from anything else so no
    occluding contour is mistaken for texture, not ``moving``) are the measurements, the most textured
    ``max_pixels`` of them; a pixel is skipped in frame t where it falls on ``moving[t]`` or the depth
    there is more than 5 % in front of the plane (an occluder).

    A depth map with much per-pixel noise scatters the table's own pixels off its plane, and the erosion by
    ``edge_px`` then leaves almost none. Where ``band`` leaves fewer than ``min_pixels`` in frame 0 or in the
    last compared frame (the reverse fit's reference), the band widens to ``noise_band`` times the depth's
    roughness beside the object (``depth_roughness``,
    :func:`~egotraj_builders.stages.support_plane.plane_roughness`; 3: three robust sigmas), if that is wider.
    The measurements are still the table's texture, carried by the plane's warp; a pixel off the table is a
    Huber outlier. Raw held-out takes at 2 % depth error (stop 39's diagnosis set) had the plane refused in
    17 of the 19 runs with a plane, 15 for want of pixels; with the fallback in 2. It is only a fallback:
    a band widened wherever the depth is rough changed tuning runs that had pixels enough, mostly for the
    worse (a spoon from 9.6° to 58° off), and the tuning sets never lacked them.

    Only the poses' translation makes the distance observable (``d`` scales the parallax), so the fit
    is rejected, returning ``(None, report)``, when fewer than ``min_pixels`` pixels are usable, when the
    plane's distance at the object moves by more than ``max_change``, or when its relative standard
    error exceeds ``max_rel_sd`` (a camera that only rotates).

    Video: the same fit with the last compared frame as the reference must agree within
    ``max_disagreement`` (relative plane depth at the object; None: not checked). A video codec moves
    content by fractions of a pixel from frame to frame (motion compensation, skipped blocks); the fit
    reads that as parallax, with a standard error that knows nothing of it. On the synthetic Ego-Exo4D
    MP4s at exact depth it put the plane up to 9 % off with a relative standard error of 0.2 %; the
    uncompressed frames of the same take gave 0.5 %. An error of the reference frame's shifts all of
    its comparisons alike, so two references tell it: on the 24 tuning takes they agreed within 1.4 %
    (exact depth and 2 %); on four diagnosis clips they disagreed by 2.6-18 %, where the plane was 0.3-8.7 % off.
    Within that limit the two references still err largely independently (their errors correlate 0.2-0.25 on
    the tuning takes), so the plane returned is their mean (``both_references``; in ``m``, the inverse depth
    along every ray). The plane's error at the object against the true table, RMS (worst) over the tuning
    takes' runs: exact depth 0.35 % (0.97 %) from frame 0 alone -> 0.30 % (0.61 %); 2 % depth error 0.39 %
    (1.03 %) -> 0.37 % (0.83 %). Three and five references spread over the frames gave 0.28 % and 0.29 % at
    exact depth, 0.35 % and 0.39 % at 2 %, for one and three more fits: a common error of about 0.3 % is left.

    Assumptions: a textured, roughly Lambertian support surface (a gain and bias per frame absorb
    exposure changes), rectified pinhole frames (``K``), global shutter. A texture-less or glossy table
    gives too few usable pixels or an unobservable fit, and the caller keeps the depth's own scale.

    Args:
        images: (T, H, W, 3) uint8 RGB (or (T, H, W) grey).
        K: (3, 3) intrinsics.
        poses: (T, 4, 4) ``T_first_from_t``, metres.
        plane: ``(n, d)`` with ``n·X = d`` in first-frame coordinates (from :func:`support_plane`).
        depth: (T, H, W) metres, NaN = none.
        moving: (T, H, W) bool, the object's hull per frame.
        frame_step: compare frame 0 with every ``frame_step``-th frame.
        max_pixels: the most textured pixels kept as measurements.
        blurs: Gaussian sigmas (px), coarse to fine.
        iters: Gauss-Newton steps per blur level.
        band: relative distance to the plane within which a pixel is on it.
        edge_px: distance (px) a measurement keeps from anything off the plane.
        min_pixels: fewest usable pixels for a fit.
        max_change: largest accepted relative change of the plane's distance at the object.
        max_rel_sd: largest accepted relative standard error of ``d``.
        max_disagreement: largest accepted relative difference of the two references' plane depth at the object.
        both_references: return the mean of the two references' planes (False: frame 0's alone, as before stop 43).
        noise_band: the widened band in units of ``depth_roughness`` (None: ``band`` alone).
        depth_roughness: how far the depth bends the table beside the object (relative; 0: exactly flat; NaN:
            unknown, ``band`` alone).

    Returns:
        ``((n, d) or None, report)``; the report has ``pixels``, ``frames``, ``rel_sd``, ``change``,
        ``disagreement`` (NaN when not checked), ``band`` (the one used) and ``references`` (how many planes the
        result averages).
    """
    n, d = np.asarray(plane[0], float), float(plane[1])
    if d < 0:
        n, d = -n, -d
    T = len(depth)
    report = {"pixels": 0, "frames": 0, "rel_sd": float("nan"), "change": float("nan"), "disagreement": float("nan"),
              "band": float(band), "references": 0}
    if T < 2:
        return None, report
    frames = list(range(frame_step, T, frame_step)) or [T - 1]
    if noise_band is not None and np.isfinite(depth_roughness) and noise_band * depth_roughness > band:
        band = _band(depth, K, poses, (n, d), moving, (0, frames[-1]), (band, noise_band * depth_roughness),
                     edge_px, min_pixels)
    report["band"] = float(band)
    opts = dict(max_pixels=max_pixels, blurs=blurs, iters=iters, band=band, edge_px=edge_px, min_pixels=min_pixels)
    fit = _fit_plane(images, K, poses, (n, d), depth, moving, [0, *frames], **opts)
    if fit is None:
        return None, report
    m, A, wrss, used, n_px = fit
    (n_new, d_new), rel_sd, change = _fit_uncertainty(m, A, wrss, used, (n, d), moving[0], K)
    report.update(pixels=n_px, frames=len(frames), rel_sd=float(rel_sd), change=float(change), references=1)
    if not (np.isfinite(change) and abs(change) <= max_change and report["rel_sd"] <= max_rel_sd):
        return None, report
    if max_disagreement is None and not both_references:
        return (n_new, float(d_new)), report
    m_rev = _reverse_fit(images, K, poses, (n, d), depth, moving, [0, *frames], opts)
    ray = _object_ray(moving[0], K)
    z_fwd = _depth_on_ray(ray, m)
    report["disagreement"] = float("inf") if m_rev is None else abs(_depth_on_ray(ray, m_rev) - z_fwd) / z_fwd
    if max_disagreement is not None and not report["disagreement"] <= max_disagreement:
        return None, report
    if both_references and m_rev is not None:
        m = 0.5 * (m + m_rev)
        n_new, d_new = m / np.linalg.norm(m), 1.0 / np.linalg.norm(m)
        report.update(change=_depth_on_ray(ray, m) / _depth_on_ray(ray, n / d) - 1, references=2)
    return (n_new, float(d_new)), report


def _band(depth, K, poses, plane, moving, refs, bands: tuple[float, float], edge_px: int, min_pixels: int) -> float:
    """The narrow band of ``bands`` ``(narrow, wide)``, or the wide one where the narrow falls short.

    Short: it leaves a frame of ``refs`` fewer than ``min_pixels`` table pixels (:func:`_table_pixels`);
    ``plane`` is in first-frame coordinates.
    """
    for t in refs:
        vv, _ = _table_pixels(depth[t], K, plane_in_camera(plane, poses[t]), moving[t], bands[0], edge_px)
        if len(vv) < min_pixels:
            return bands[1]
    return bands[0]


def _fit_plane(images, K, poses, plane, depth, moving, used_frames: list[int], *, max_pixels, blurs, iters, band,
               edge_px, min_pixels):
    """``(m, A, weighted RSS, pixels used, measurements)`` of the fit with ``used_frames[0]`` as the reference.

    ``poses`` are ``T_ref_from_t`` and ``plane`` is in the reference's coordinates; None when too few pixels.
    """
    import cv2

    ref = used_frames[0]
    n, d = plane
    vv, uu = _table_pixels(depth[ref], K, (n, d), moving[ref], band, edge_px)
    if len(uu) < min_pixels or len(used_frames) < 2:
        return None
    rays_all = backproject_pixels(np.stack([uu, vv], 1).astype(float), np.ones(len(uu)), K)  # z = 1
    inv = np.linalg.inv(poses)  # camera t from the reference
    gray = np.stack([cv2.cvtColor(images[t], cv2.COLOR_RGB2GRAY) if images[t].ndim == 3 else images[t]
                     for t in used_frames])  # only these are converted, blurred and kept (3 float maps a frame)
    m, A, wrss, used, r = n / d, np.zeros((3, 3)), 0.0, 0, rays_all[:0]
    for sigma in blurs:
        g, gx, gy = (dict(zip(used_frames, a)) for a in blurred_frames(gray, sigma))
        keep = np.argsort(-np.hypot(gx[ref][vv, uu], gy[ref][vv, uu]), kind="stable")[:max_pixels]
        r, I0 = rays_all[keep], g[ref][vv[keep], uu[keep]]
        m, A, wrss, used = _gauss_newton(m, r, I0, used_frames[1:], (g, gx, gy), inv, K, moving, depth, iters,
                                         min_pixels)
        if m is None:
            return None
    return m, A, wrss, used, len(r)


def _reverse_fit(images, K, poses, start, depth, moving, used_frames: list[int], opts: dict) -> np.ndarray | None:
    """``m`` (first-frame coordinates, ``m·X = 1``) of the fit with the last used frame as the reference.

    ``start``: the ``(n, d)`` plane the fit starts from, in first-frame coordinates; None when the fit fails.
    """
    last = used_frames[-1]
    T_first_last = poses[last]
    R, t = T_first_last[:3, :3], T_first_last[:3, 3]
    rev = [last, *used_frames[-2::-1]]
    fit = _fit_plane(images, K, np.linalg.inv(T_first_last) @ poses, plane_in_camera(start, T_first_last), depth,
                     moving, rev, **opts)
    if fit is None:
        return None
    m_rev = R @ fit[0]  # m·X_last = 1  ->  (R m)·X_first = 1 + (R m)·t
    return m_rev / (1 + m_rev @ t)


def _depth_on_ray(ray: np.ndarray, m: np.ndarray) -> float:
    """Depth (metres, z) where the plane ``m·X = 1`` (``m = n / d``, same coordinates) meets ``ray`` (z = 1)."""
    return float(1.0 / (ray @ m))


def _object_ray(moving0: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The ray (z = 1, first-frame camera) through the object's mean pixel, or the image centre without one."""
    H, W = moving0.shape
    return backproject_pixels(np.array(_centroid(moving0) or (W / 2, H / 2)), 1.0, K)


def _gauss_newton(m, r, I0, frames, grads, inv, K, moving, depth, iters: int, min_pixels: int):
    """Damped Gauss-Newton on the plane's inverse-distance normal.

    Up to ``iters`` damped Gauss-Newton steps on ``m = n / d`` (at most 5 % a step: no leap where ``A`` is
    flat); ``(m, A, weighted RSS, pixels)``, with ``m`` None when fewer than ``min_pixels`` pixels are usable.
    """
    A, wrss, used = np.zeros((3, 3)), 0.0, 0
    for _ in range(iters):
        A, b, wrss, used = photometric_normal_equations(*_plane_points(m, r), I0, frames, grads, inv, K, moving,
                                                        depth)
        if used < min_pixels:
            return None, A, wrss, used
        delta = -np.linalg.lstsq(A, b, rcond=None)[0]
        step = np.linalg.norm(delta) / np.linalg.norm(m)
        m = m + delta * min(1.0, 0.05 / max(step, 1e-12))
        if np.abs(delta).max() < 1e-7 * np.linalg.norm(m):
            break
    return m, A, wrss, used


def _fit_uncertainty(m, A, wrss: float, used: int, start: tuple[np.ndarray, float], moving0, K):
    """The fitted plane and how well it is determined.

    The fitted plane ``(n, d)``, the relative standard error of ``d`` (inf when ``A`` is singular: no
    parallax makes the distance unobservable), and the relative change of the plane's depth at the object.
    """
    n, d = start
    d_new = 1.0 / np.linalg.norm(m)
    n_new = m * d_new
    grad = -m / np.linalg.norm(m) ** 3  # d d / d m
    ray = _object_ray(moving0, K)
    with np.errstate(all="ignore"):
        ok = np.isfinite(A).all() and np.linalg.cond(A) < 1e12
        var = float(grad @ np.linalg.inv(A) @ grad) * wrss / max(used - 3, 1) if ok else np.inf
        rel_sd = np.sqrt(var) / d_new if np.isfinite(var) and var >= 0 else np.inf
        change = _depth_on_ray(ray, m) / _depth_on_ray(ray, n / d) - 1
    return (n_new, d_new), rel_sd, change
