"""The object's own metric depth scale, from the lead-in: frames before the action, the object at rest.

The support-plane calibration (``support_plane.py``) measures the depth's scale error on the table around
the object and carries it to the object. A monocular estimator's error is not the same on the object as on
the table around it (a finer error field, a term that grows with depth, an object on a riser), and that
difference is the first-frame centroid's error, before any motion: no motion estimate can remove it.

Before the action starts the object is static while the head moves, so with metric camera poses (given:
Aria MPS, HOT3D's headset) its distance is observable as parallax, the way the table's is in
``photometric_plane``: the first action frame's object pixels, back-projected with the depth scaled by
``s``, are carried into each lead-in frame by the poses, and Gauss-Newton on ``s`` minimises the robust
photometric difference. ``s`` multiplies the depth on the object and, falling off with the distance from
it, around it (:func:`correction_field`): the error was measured there, and the object soon moves elsewhere.

Pure function over arrays; units: metres, pixels, first-action-frame camera coordinates (OpenCV axes).
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.clouds import inner_pixels
from egotraj_builders.stages.photometric_plane import blurred_frames, photometric_normal_equations

from egotraj_data.geometry import backproject_pixels, project, transform_points


def object_scale(images: np.ndarray, K: np.ndarray, poses: np.ndarray, depth0: np.ndarray, mask0: np.ndarray, *,
                 blurs: tuple[float, ...] = (2.0, 1.0), iters: int = 8, erode_px: int = 2, max_pixels: int = 8000,
                 min_pixels: int = 100, min_frames: int = 3, min_baseline: float = 0.005, max_change: float = 0.3,
                 max_rel_sd: float = 0.004, max_offset_change: float | None = 0.015,
                 split_halves: bool = True, depth_roughness: float = 0.0,
                 self_occlusion: bool = True, prior_sd: float | None = 0.004) -> tuple[float | None, dict]:
    """The factor ``s`` that makes the object's first-frame depth metric, from frames where it is at rest.

    Frame 0 of ``images`` is the first frame of the action (where ``depth0`` and ``mask0`` are); frames 1..
    are the lead-in, taken while the object did not move. A pixel ``x`` of the object becomes the point
    ``s · depth0(x) · r(x)`` (``r`` its ray, z = 1); the poses carry it into each lead-in frame and the fit
    compares the grey level there with frame 0's (a gain and bias per frame, Huber weights), coarse to fine
    over ``blurs`` (Gaussian sigmas, px). The measurements are the ``max_pixels`` most textured pixels
    ``erode_px`` inside the mask. A hand that covers the object in a lead-in frame is an outlier that the
    Huber weights bound; so is an object that already moves a little.

    Only the camera's translation makes ``s`` observable. The fit is refused, returning ``(None, report)``:
    with fewer than ``min_frames`` lead-in frames, a largest camera translation below ``min_baseline``
    (metres), fewer than ``min_pixels`` usable pixels, ``|s - 1| > max_change``, a relative standard
    error above ``max_rel_sd``, or an ``s`` that moves by more than ``max_offset_change`` (relative) when
    frame 0's pixels may also shift as a whole.

    That last test is for video. Frame 0 is the reference of every comparison, so whatever displaces its
    content against the lead-in's (a codec's motion compensation, an object that had begun to move) biases
    ``s`` alike in every frame, as ``1 / baseline``; a 2D shift of frame 0, fitted with ``s``, takes that
    pattern up. Where the two fits disagree, ``s`` was reading a displacement, not the depth. On the
    synthetic Ego-Exo4D MP4s (tuning takes, exact depth) the fits accepted before erred by 1.3 % on average
    and up to 6.3 %; of those the test keeps, 0.6 %.

    The fit's standard error (from its residuals) takes every pixel's error as independent; what the warp
    does not model (an image codec's blocks fixed to the pixel grid, a silhouette with the background moving
    behind it, a hand over one side) errs alike over a region and leaves it far too small. With
    ``split_halves`` the object's pixels are also split at their median column, then row, each half fitted
    alone, and ``|s_a - s_b| / (s_a + s_b)`` (the standard error of two independent halves' mean) taken at the
    larger split; the fit is refused where it is above ``max_rel_sd``. On nine clip sets at exact depth
    (the tuning list and the held-out family; JPEG frames), where ``s`` should be 1, the 11 fits more than
    0.8 % off (low-contrast bowls, a bottle behind a hand) claimed 0.02-0.26 %, and their halves gave
    0.26-2.7 % (10 of them above 0.4 %); of the 163 within 0.3 %, 11 were above 0.4 % (median 0.07 %).

    Under a depth error the halves also disagree where the error itself differs over the object, and the
    whole object's factor is then still the right one for its centroid. So the halves may disagree by as much
    as the same depth bends the table beside the object (``depth_roughness``), where that is more: refused at
    ``max_rel_sd`` alone, tuning seeds 62 and 78 at 2 % went from first-frame errors of 0.21 and 0.07 cm to
    1.27 and 0.70. Where no support plane calibrated the depth, its error on the object is unknown and at
    least the estimator's own, so a fit known to a few tenths of a percent is kept (``depth_roughness`` inf):
    refused, three such clips at 2 % went from 0.06-0.28 cm to 0.28-1.02.

    With ``self_occlusion`` the pixels where the object hides part of itself in a lead-in frame are left out
    of that frame (:func:`self_hidden`, with a margin of three times ``depth_roughness``, at least 5 %): a
    bowl's near rim covers part of its inside as the head moves.

    Weighed (``prior_sd``, the default since stop 44, where the depth's roughness is known): the standard error,
    the halves' test and frame 0's shift no longer refuse the fit, they are its error (in quadrature,
    ``measured_sd``), and the result is the fit weighed against the support plane's calibration (``s = 1``),
    whose error at the object is ``prior_sd`` (the plane's own, 0.37 % RMS on the tuning takes' MP4s at 2 %) and
    the depth's roughness in quadrature: their precision-weighted mean, under a Huber prior so that a sure fit far
    from 1 is kept nearly whole (:func:`_weighed`). On video few fits passed all three tests (7 of 22 tuning runs
    at 2 %), so the object's error relative to the table stayed whole in the rest; a refused fit still knows
    something. Against the true scale at the object, RMS over the raw tuning takes (22 runs at exact depth, 22 at
    2 %): exact 0.29 % -> 0.28 %, 2 % 0.62 % -> 0.51 % (the calibration alone: 0.31 %, 0.75 %); a floor of 0.3-0.5 %
    and the roughness times 1-1.5 give 0.50-0.52 %. Where no support plane calibrated the depth, or its roughness
    is unknown, the tests refuse as before.

    Args:
        images: (T, H, W, 3) uint8 RGB (or (T, H, W) grey): the first action frame, then the lead-in frames.
        K: (3, 3) pinhole intrinsics.
        poses: (T, 4, 4) ``T_first_from_t`` (frame 0 = the first action frame), metres, metric.
        depth0: (H, W) depth of frame 0, metres (NaN = none), as calibrated so far.
        mask0: (H, W) bool, the object in frame 0.
        blurs: Gaussian sigmas (px), coarse to fine.
        iters: Gauss-Newton steps per blur level.
        erode_px: how far inside the mask's contour a measured pixel lies.
        max_pixels: the most textured pixels kept as measurements.
        min_pixels: fewest usable pixels.
        min_frames: fewest lead-in frames.
        min_baseline: least camera translation (metres) over the lead-in.
        max_change: largest accepted ``|s - 1|``: a bound on a monocular estimate's scale error at the object,
            not a prior on it. It was 0.06 until stop 27, which refused the right answer wherever the error
            was larger (tuning seed 78 at 3.5 %: ``s`` 0.909, the truth 0.906; a first-frame centroid 5.9 cm
            off), and so wherever it mattered most.
        max_rel_sd: largest accepted relative standard error of ``s`` (unweighed).
        max_offset_change: largest accepted relative change of ``s`` when frame 0 may also shift (None: not
            tested; weighed, the change is an error term).
        split_halves: also take the standard error from the object's halves (above); an object whose halves
            cannot be fitted (fewer than ``min_pixels // 2`` pixels, or 100 in view) is not split.
        self_occlusion: leave out, in each lead-in frame, the pixels where the object hides part of itself
            (:func:`self_hidden`).
        depth_roughness: how far the depth bends the table beside the object
            (:func:`~egotraj_builders.stages.support_plane.plane_roughness`; 0: a table read exactly; inf or
            NaN: unknown, as where no support plane calibrated the depth). The halves' standard error is refused
            above the larger of it and ``max_rel_sd`` (unweighed).
        prior_sd: the support plane's calibration error at the object (relative) that the fit is weighed against,
            beside ``depth_roughness`` (above); None: the tests refuse, as until stop 44.

    Returns:
        ``(s or None, report)``; the report has ``scale`` (the fitted ``s``, also when refused), ``rel_sd``
        (the fit's own), ``split_sd`` (from the halves, NaN when not split), ``pixels``, ``frames``,
        ``baseline_m``, ``offset_scale`` (``s`` with frame 0's shift, NaN when not tested), ``reason`` (why it
        was refused, "" when accepted) and, where weighed, ``weight`` (the fit's share of ``s - 1``),
        ``measured_sd`` and ``calibration_sd`` (``prior_sd`` and the roughness in quadrature; NaN otherwise).
    """
    import cv2

    T = len(images)
    base = float(np.linalg.norm(poses[1:, :3, 3], axis=1).max(initial=0.0))
    report = {"scale": float("nan"), "rel_sd": float("nan"), "split_sd": float("nan"), "pixels": 0, "frames": T - 1,
              "baseline_m": base, "offset_scale": float("nan"), "reason": "", "weight": float("nan"),
              "measured_sd": float("nan"), "calibration_sd": float("nan")}

    def refuse(reason: str):
        report["reason"] = reason
        return None, report

    if T - 1 < min_frames:
        return refuse(f"{T - 1} lead-in frame(s), fewer than {min_frames}")
    if base < min_baseline:
        return refuse(f"the camera moves {100 * base:.2f} cm in the lead-in, less than {100 * min_baseline:.2f}")
    vv, uu = inner_pixels(depth0, mask0, erode_px)
    if len(uu) < min_pixels:
        return refuse(f"{len(uu)} object pixels with depth, fewer than {min_pixels}")
    gray = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) if f.ndim == 3 else f for f in images])
    inv = np.linalg.inv(poses)  # camera t from first
    noisy = 3 * depth_roughness if np.isfinite(depth_roughness) else 0.0  # 3 robust sigmas of the depth's noise
    hidden = self_hidden(depth0, (vv, uu), K, inv, gray.shape[1:], margin=max(0.05, noisy)) if self_occlusion else None
    pyramid = [tuple(dict(enumerate(a)) for a in blurred_frames(gray, sigma)) for sigma in blurs]  # blurred once for all fits
    fit = _fit_scale(pyramid, K, inv, depth0, (vv, uu), iters, max_pixels, min_pixels, hidden=hidden)
    if fit is None:
        return refuse(f"fewer than {min_pixels} usable pixel measurements")
    s, rel_sd, n_px = fit
    report.update(scale=s, rel_sd=rel_sd, pixels=n_px)
    if abs(s - 1) > max_change:
        return refuse(f"scale {s:.4f} departs from 1 by more than {max_change}")
    weigh = prior_sd is not None and np.isfinite(depth_roughness)  # the tests become error terms
    if not rel_sd <= max_rel_sd and not weigh:  # NaN: no error known
        return refuse(f"relative standard error {rel_sd:.4f} above {max_rel_sd}")
    if max_offset_change is not None:
        moved = _fit_scale(pyramid, K, inv, depth0, (vv, uu), iters, max_pixels, min_pixels, offset=True,
                           hidden=hidden)
        report["offset_scale"] = float("nan") if moved is None else moved[0]
        if not abs(report["offset_scale"] / s - 1) <= (np.inf if weigh else max_offset_change):
            why = "that fit failed" if moved is None else f"more than {max_offset_change} apart"
            return refuse(f"scale {s:.4f} becomes {report['offset_scale']:.4f} when frame 0 may shift ({why})")
    if split_halves:
        report["split_sd"] = _split_sd(pyramid, K, inv, depth0, (vv, uu), (iters, max_pixels), min_pixels // 2,
                                       hidden)
        limit = max(max_rel_sd, depth_roughness) if np.isfinite(depth_roughness) else np.inf  # NaN: unknown
        if report["split_sd"] > limit and not weigh:  # NaN: too small to split, not tested
            return refuse(f"the object's halves disagree: relative standard error {report['split_sd']:.4f} above "
                          f"{limit:.4f} (the fit's own {rel_sd:.4f})")
    out = _weighed(s, report, prior_sd, depth_roughness) if weigh else s
    return (out, report) if np.isfinite(out) else refuse(f"scale {s:.4f} or its error is not finite")


def _weighed(s: float, report: dict, prior_sd: float, depth_roughness: float, huber: float = 1.5) -> float:
    """The fit ``s`` weighed against the support plane's calibration (``s = 1``); fills ``report``.

    The fit's error is its own standard error, the halves' disagreement and the change when frame 0 may shift,
    in quadrature (``measured_sd``; a test not run counts 0); the calibration's is ``prior_sd`` and the depth's
    roughness in quadrature (``calibration_sd``). The result is the most likely scale under a Huber prior
    of that width (``huber``): within it the weighted mean ``1 + w (s - 1)``, ``w`` (``weight``) the calibration's
    variance over the sum of both; beyond it a shift towards 1 of at most ``huber`` times the fit's variance over
    the prior's width, so that a sure fit far from 1 (an object the estimator mis-scales more than its table) is
    kept nearly whole.
    """
    off = report["offset_scale"] / s - 1 if np.isfinite(report["offset_scale"]) else 0.0
    split = report["split_sd"] if np.isfinite(report["split_sd"]) else 0.0
    measured = float(np.sqrt(report["rel_sd"] ** 2 + split**2 + off**2))
    prior = float(np.hypot(prior_sd, depth_roughness))
    w = prior**2 / (prior**2 + measured**2)
    d = s - 1
    if abs(w * d) > huber * prior:  # the prior's tail: a bounded pull
        w = 1 - huber * measured**2 / (prior * abs(d))
    report.update(measured_sd=measured, calibration_sd=prior, weight=w)
    return float(1 + w * d)


def _fit_scale(pyramid, K, inv, depth0, pix, iters: int, max_pixels: int, min_pixels: int, *, offset: bool = False,
               hidden: np.ndarray | None = None):
    """Gauss-Newton on ``s`` (and, with ``offset``, frame 0's 2D shift in pixels): ``(s, rel. sd, pixels)`` or None.

    ``pyramid``: per blur level, coarse to fine, the blurred frames and their x / y derivatives
    (:func:`~egotraj_builders.stages.photometric_plane.blurred_frames`) as ``(g, gx, gy)`` dicts by frame;
    ``inv``: ``T_t_from_first`` per frame; ``pix``: ``(v, u)`` of the measured pixels of frame 0; ``hidden``:
    (T, H, W) bool, pixels of each frame left out (:func:`self_hidden`).
    """
    vv, uu = pix
    d = depth0[vv, uu].astype(float)
    rays = backproject_pixels(np.stack([uu, vv], 1).astype(float), np.ones(len(uu)), K)  # (N, 3), z = 1
    k = 3 if offset else 1
    theta, frames = np.array([1.0, 0.0, 0.0]), list(range(1, len(inv)))
    A, wrss, used, n_px = np.zeros((k, k)), 0.0, 0, 0
    for g, gx, gy in pyramid:
        keep = np.argsort(-np.hypot(gx[0][vv, uu], gy[0][vv, uu]), kind="stable")[:max_pixels]
        dk, rk, I0, n_px = d[keep], rays[keep], g[0][vv[keep], uu[keep]], len(keep)
        for _ in range(iters):
            r = rk + np.array([theta[1] / K[0, 0], theta[2] / K[1, 1], 0.0])  # frame 0's pixels, shifted
            J = np.zeros((len(dk), 3, 3))
            J[:, :, 0] = dk[:, None] * r
            J[:, 0, 1], J[:, 1, 2] = theta[0] * dk / K[0, 0], theta[0] * dk / K[1, 1]
            A, b, wrss, used = photometric_normal_equations(theta[0] * J[:, :, 0], J[:, :, :k], I0, frames,
                                                            (g, gx, gy), inv, K, moving=hidden)
            if used < min_pixels or A[0, 0] <= 0:
                return None
            delta = -np.linalg.lstsq(A, b, rcond=None)[0]
            delta[0] = np.clip(delta[0], -0.02, 0.02)  # at most 2 % a step: no leap where the cost is flat
            theta[:k] += np.r_[delta[:1], np.clip(delta[1:], -0.5, 0.5)]  # and half a pixel
            if np.abs(delta).max() < 1e-6:
                break
    with np.errstate(all="ignore"):
        var = np.linalg.pinv(A)[0, 0] * wrss / max(used - k, 1)
    return float(theta[0]), float(np.sqrt(max(var, 0.0)) / theta[0]), n_px


def self_hidden(depth0: np.ndarray, pix, K: np.ndarray, inv: np.ndarray, shape: tuple[int, int], *,
                margin: float = 0.05) -> np.ndarray:
    """(T, H, W) bool: the pixels of each frame where the object's first-frame surface hides part of itself.

    ``pix`` ``(v, u)``: the object's pixels in frame 0, with ``depth0`` (metres); ``inv``: ``T_t_from_first``
    per frame. Carried into frame t, a point is hidden where another of them lands within a pixel of it more
    than ``margin`` (relative; the margin of the photometric fits' occluder test) nearer: a bowl's near rim over
    its inside as the head moves. Its pixel is marked, so what lands there (the hidden point and the rim's point
    hiding it) is left out of that frame. Frame 0 hides nothing.

    Where the depth is noisy, the points it reads far are the ones found behind their neighbours, and leaving
    them out biases the factor high: :func:`object_scale` widens ``margin`` to three times the depth's
    roughness. On six clips of the tenth held-out set at 5 % depth error the factor came out 0.4-0.6 % higher
    than without the test at a margin of 5 %, and 0.05-0.22 % higher at 7.5 % (three times their roughness).
    Not comparing points that were neighbours in frame 0 removed more of that bias, but also most of the
    test's use: the rim slides over the inside just behind it, a pixel or two away in frame 0.
    """
    import cv2

    vv, uu = pix
    X0 = backproject_pixels(np.stack([uu, vv], 1).astype(float), depth0[vv, uu].astype(float), K)
    out = np.zeros((len(inv), *shape), bool)
    for t in range(1, len(inv)):
        X = transform_points(inv[t], X0)
        uv = np.rint(project(X, K))  # NaN behind the camera
        with np.errstate(invalid="ignore"):
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < shape[0])
        u, v, zt = uv[inside, 0].astype(int), uv[inside, 1].astype(int), X[inside, 2].astype(np.float32)
        near = np.full(shape, np.inf, np.float32)
        np.minimum.at(near, (v, u), zt)
        near = cv2.erode(near, np.ones((3, 3), np.uint8))  # the nearest point within a pixel
        behind = zt > (1 + margin) * near[v, u]
        out[t][v[behind], u[behind]] = True
    return out


def _split_sd(pyramid, K, inv, depth0, pix, fit_args: tuple, min_pixels: int, hidden: np.ndarray | None) -> float:
    """``s``'s relative standard error from the halves of the object's pixels (``pix``: ``(v, u)``), at the worse split.

    The pixels split at their median column, then row; ``|s_a - s_b| / (s_a + s_b)`` per split. A split with a
    half that cannot be fitted with ``min_pixels`` is left out (a frame's fit needs 100 pixels in view: an
    object of fewer than about 200 is not split), NaN when both are. ``pyramid``, ``fit_args`` (``(iters,
    max_pixels)``) and ``hidden`` as in :func:`_fit_scale`.
    """
    vv, uu = pix
    spreads = []
    for coord in (uu, vv):
        first = coord < np.median(coord)
        if min(first.sum(), (~first).sum()) < min_pixels:
            continue
        fits = [_fit_scale(pyramid, K, inv, depth0, (vv[h], uu[h]), *fit_args, min_pixels, hidden=hidden)
                for h in (first, ~first)]
        if all(f is not None for f in fits):
            spreads.append(abs(fits[0][0] - fits[1][0]) / (fits[0][0] + fits[1][0]))
    return float(max(spreads, default=float("nan")))


def correction_field(mask: np.ndarray, s: float, spread: float | None = 1.0) -> np.ndarray:
    """(H, W) float32 depth factor of an object scale ``s`` measured on ``mask`` (H, W) bool, first action frame.

    ``s`` on the object, falling to 1 with a pixel's distance ``d`` to it as ``exp(-d² / 2σ²)``, ``σ`` =
    ``spread`` times the object's radius (px, from its area): the estimator's error on the object is known where
    it was measured, and an object that moves away reaches depth errors of which nothing is known. ``spread``
    None: ``s`` everywhere (the error moves with the object).
    """
    import cv2

    if spread is None:
        return np.full(mask.shape, s, np.float32)
    dist = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5)  # px to the object, 0 on it
    sigma = spread * np.sqrt(mask.sum() / np.pi)
    return (1 + (s - 1) * np.exp(-0.5 * (dist / sigma) ** 2)).astype(np.float32)
