"""The turn of a symmetric object about its axis, which its shape cannot show (this project's addition).

For a surface of revolution (:mod:`~egotraj_builders.stages.symmetry`), a refinement against the first
frame's cloud fixes everything but the turn about the axis; these functions take that turn from the images:
:func:`twist_by_reprojection` from the 2D tracks, :func:`twist_by_photometry` from the pixels themselves
(no tracks, so no tracker drift along a stripe), :func:`keep_twist` from the tracks' 3D increments.
:func:`pose_by_photometry` then fits the whole pose to the pixels of the revolved surface (Gauss-Newton), so
that a refinement that noisy depth pulled off is corrected by what the images show.

Frames: first-frame camera coordinates (OpenCV axes, metres); poses ``T_first_from_t``; pixels.
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.photometric_plane import sample_grey
from egotraj_builders.stages.symmetry import perpendicular_basis

from egotraj_data import geometry
from egotraj_data.geometry import transform_points


def reprojection_px(M: np.ndarray, X0: np.ndarray, uv: np.ndarray, sel: np.ndarray, K: np.ndarray,
                    pose_t: np.ndarray) -> float:
    """Median distance (pixels) between the tracks and the first-frame points moved by ``M``.

    ``X0`` (N, 3) first-frame points, ``uv`` (N, 2) their tracks at t, seen from ``pose_t``
    (``T_first_from_t``), over ``sel``; NaN when fewer than 3 points are selected.
    """
    if sel.sum() < 3:
        return float("nan")
    return float(np.nanmedian(_track_errors(np.linalg.inv(pose_t) @ M, X0[sel], uv[sel], K)))


def _track_errors(G: np.ndarray, X: np.ndarray, uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N,) pixel distances between ``uv`` and the points ``X`` moved into the camera by ``G`` and projected."""
    return np.linalg.norm(geometry.project(transform_points(G, X), K) - uv, axis=1)


def turn(M: np.ndarray, symmetry, phi) -> np.ndarray:
    """``M`` (4, 4) followed by a turn of ``phi`` radians about the symmetry axis where ``M`` puts it.

    ``phi`` a number, or (G,) angles for (G, 4, 4).
    """
    from scipy.spatial.transform import Rotation

    a = M[:3, :3] @ symmetry.axis
    p = M[:3, :3] @ symmetry.point + M[:3, 3]
    return geometry.rotation_about(Rotation.from_rotvec(np.multiply.outer(phi, a)).as_matrix(), p) @ M


def keep_twist(refined: np.ndarray, init: np.ndarray, symmetry) -> np.ndarray:
    """The refinement's correction of ``init`` without its turn about the object's symmetry axis.

    ``refined = D init``; D's rotation is split into a twist about the axis at t (``R_init a0``, through
    ``init`` applied to ``symmetry.point``) and a swing, and only the swing is applied, about that point, with
    D's displacement of it. For a sphere (``quality == "spherical"``) only D's displacement of the centre.
    """
    from scipy.spatial.transform import Rotation

    D = refined @ np.linalg.inv(init)
    p = init[:3, :3] @ symmetry.point + init[:3, 3]
    target = D[:3, :3] @ p + D[:3, 3]
    S = np.eye(3)
    if symmetry.quality == "axis_symmetric":
        a = init[:3, :3] @ symmetry.axis
        q = Rotation.from_matrix(D[:3, :3]).as_quat()  # x, y, z, w
        twist = Rotation.from_rotvec(2 * np.arctan2(q[:3] @ a, q[3]) * a)
        S = (Rotation.from_matrix(D[:3, :3]) * twist.inv()).as_matrix()
    return geometry.se3(S, target - S @ p) @ init


def twist_by_reprojection(M: np.ndarray, X0: np.ndarray, uv: np.ndarray, sel: np.ndarray, K: np.ndarray,
                          pose_t: np.ndarray, symmetry, *, max_deg: float = 90.0, huber_px: float = 2.0,
                          min_points: int = 8) -> np.ndarray:
    """``M`` turned about the object's symmetry axis by the angle that best explains the 2D tracks at t.

    The axis at t is ``M`` applied to ``symmetry.axis`` through ``symmetry.point`` (first-frame coordinates).
    The angle minimises the Huber cost (``huber_px``) of the reprojection error of the first-frame points
    ``X0[sel]`` against their tracks ``uv[sel]``: a grid of 1 degree over +/- ``max_deg``, then a bounded
    refinement. Frame t's depth is not used. ``M`` is turned only when ``min_points`` tracks or more are
    there and the turn lowers both the cost by 30 % and the median error by half a pixel.
    """
    from scipy.optimize import minimize_scalar

    if sel.sum() < min_points:
        return M
    X, obs = X0[sel], uv[sel]
    to_cam = np.linalg.inv(pose_t)

    def errors(phi):
        return np.nan_to_num(_track_errors(to_cam @ turn(M, symmetry, phi), X, obs, K), nan=1e3)

    def cost(phi):
        e = errors(phi)
        return float(np.sum(np.where(e < huber_px, 0.5 * e ** 2, huber_px * (e - 0.5 * huber_px))))

    grid = np.radians(np.arange(-max_deg, max_deg + 0.5, 1.0))
    best = grid[int(np.argmin([cost(g) for g in grid]))]
    best = minimize_scalar(cost, bounds=(best - np.radians(1), best + np.radians(1)), method="bounded").x
    c0, c1 = cost(0.0), cost(best)
    if c1 < 0.7 * c0 and np.median(errors(best)) < np.median(errors(0.0)) - 0.5:
        return turn(M, symmetry, best)
    return M


def revolved_surface(points: np.ndarray, symmetry, *, bin_m: float = 0.004, step_deg: float = 3.0,
                     min_bin: int = 5, min_bins: int = 5, max_misfit: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """The whole surface of revolution that the first frame's visible side of ``points`` (N, 3) belongs to.

    The profile (median radius about ``symmetry``'s axis per ``bin_m`` of height, metres) turned through 360
    degrees in steps of ``step_deg``: ``(points (M, 3), outward unit normals (M, 3))``, first-frame camera
    coordinates. The back, which the first frame does not show, is where a turned object's texture comes from.
    Empty (M = 0) where the points are no such side: fewer than ``min_bins`` heights with ``min_bin`` points
    each (a flat lid), or a median misfit of the radius above ``max_misfit`` of the profile's radius.
    """
    a, p = symmetry.axis / np.linalg.norm(symmetry.axis), symmetry.point
    d = np.asarray(points, float) - p
    h = d @ a
    r = np.linalg.norm(d - h[:, None] * a, axis=1)
    k = np.floor((h - h.min()) / bin_m).astype(int)
    counts = np.bincount(k)
    rows = [(np.median(h[k == b]), np.median(r[k == b])) for b in np.flatnonzero(counts >= min_bin)]
    if len(rows) < max(2, min_bins):
        return np.zeros((0, 3)), np.zeros((0, 3))
    hb, rb = np.array(rows).T
    if np.median(np.abs(r - np.interp(h, hb, rb))) > max_misfit * np.median(rb):
        return np.zeros((0, 3)), np.zeros((0, 3))
    slope = np.gradient(rb, hb)
    u, v = perpendicular_basis(a)
    phi = np.radians(np.arange(0.0, 360.0, step_deg))
    ring = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v  # (A, 3) radial directions
    X = p + hb[None, :, None] * a + rb[None, :, None] * ring[:, None, :]
    n = ring[:, None, :] - slope[None, :, None] * a
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return X.reshape(-1, 3), n.reshape(-1, 3)


def facing(Y: np.ndarray, normals: np.ndarray, pose: np.ndarray, min_cos: float) -> np.ndarray:
    """Where points ``Y`` (..., 3) with unit ``normals`` face the camera at ``pose`` by more than ``min_cos``."""
    view = pose[:3, 3] - Y
    return (normals * view).sum(-1) > min_cos * np.sqrt((view * view).sum(-1))


def _seen(T: np.ndarray, X: np.ndarray, n: np.ndarray, pose: np.ndarray, grey: np.ndarray, K: np.ndarray,
          min_cos: float, depth: np.ndarray | None = None, occlusion: float = 0.03) -> np.ndarray:
    """Grey levels (NaN where unseen) of the surface points ``X`` (normals ``n``) moved by ``T``, seen from ``pose``.

    ``T`` (..., 4, 4) gives (..., N). A point is seen where its normal faces the camera by more than ``min_cos``
    (not at a grazing angle) and, given the frame's ``depth`` (metres), where that depth does not put
    something in front of it by more than ``occlusion`` (relative): a hand turning the object.
    """
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Y = X @ Rt + T[..., None, :3, 3]  # matmul, not einsum: this runs for every angle of the search
    front = facing(Y, n @ Rt, pose, min_cos)
    to_cam = np.linalg.inv(pose)
    cam = Y @ to_cam[:3, :3].T + to_cam[:3, 3]
    uv = geometry.project(cam, K)
    g = sample_grey(grey, uv.reshape(-1, 2)).reshape(uv.shape[:-1])
    g[~front] = np.nan
    if depth is not None:
        u, v, _ = geometry.pixel_index(uv, depth.shape)
        with np.errstate(invalid="ignore"):
            g[depth[v, u] < cam[..., 2] * (1 - occlusion)] = np.nan  # NaN depth (a hole) hides nothing
    return g


def occlusion_margin(roughness: float | None, floor: float = 0.005, sigmas: float = 3.0,
                     unknown: float = 0.03) -> float:
    """How far (relative) a frame's depth must lie in front of a surface point for the pixel fits to take it as hidden.

    ``sigmas`` times the depth's ``roughness`` beside the object
    (:func:`~egotraj_builders.stages.support_plane.plane_roughness`), at least ``floor``; ``unknown`` where the
    roughness is not known (None, NaN: no support plane). Under it, depth noise would hide the object's own
    surface; above it, a hand on the object passes for the object: fingers lie 1-2 cm in front of the surface
    they hold, and 3 % of half a metre is 1.5 cm. The fixed 3 % before stop 50 let a hand's pixels into a plain
    mug's turn where the depth was exact (diagnosis clip 1583: 7.52° -> 1.94°; with a floor of 1.5 %, 12.58°). The
    floor, 0.5 %, was chosen at exact depth on the tuning clip list: 0.59°, 0.52°, 0.49° for 1.5 %, 1 %, 0.5 %
    (two bowls gain most; the tuning raw takes give 0.41° for 1 % and 0.5 %). :func:`pose_by_photometry`'s
    frame t keeps 5 %: this margin there too took the tuning spoons and knives at 2 % from 2.24° (4 of 12 kept)
    to 3.54° (7 of 12), and the tuning raw takes from 1.09° to 1.68°.
    """
    if roughness is None or not np.isfinite(roughness):
        return unknown
    return max(floor, sigmas * float(roughness))


def _ncc_costs(ref: np.ndarray, grey: np.ndarray, min_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``grey`` (G, N): 1 - its zero-mean NCC with ``ref`` (N,) over the finite entries, and their count.

    The cost is 2 (worse than any correlation) where fewer than ``min_points`` entries are finite.
    """
    w = np.isfinite(grey)
    cnt = w.sum(1)
    g = np.where(w, grey, 0.0)
    r = np.where(w, ref, 0.0)
    c = np.maximum(cnt, 1)
    A = np.where(w, r - (r.sum(1) / c)[:, None], 0.0)
    B = np.where(w, g - (g.sum(1) / c)[:, None], 0.0)
    ncc = (A * B).sum(1) / np.maximum(np.sqrt((A * A).sum(1) * (B * B).sum(1)), 1e-12)
    return np.where(cnt >= min_points, 1.0 - ncc, 2.0), cnt


def twist_by_photometry(M: np.ndarray, M_prev: np.ndarray, surface: tuple[np.ndarray, np.ndarray],
                        grey: tuple[np.ndarray, np.ndarray], K: np.ndarray, poses: tuple[np.ndarray, np.ndarray],
                        symmetry, depth: tuple[np.ndarray, np.ndarray] | None = None, occlusion: float = 0.03, *,
                        max_deg: float = 45.0, min_cos: float = 0.3, min_points: int = 50,
                        min_gain: float = 0.3) -> np.ndarray:
    """``M`` turned about the object's symmetry axis by the angle at which frame t looks most like frame t-1.

    ``surface``: the object's whole surface of revolution and its normals (:func:`revolved_surface`);
    ``M_prev`` the motion kept at t-1; ``grey``, ``poses`` (``T_first_from_t``) and ``depth`` (metres,
    optional): frames t-1 and t (:func:`~egotraj_builders.stages.photometric_plane.grey_frame`). The surface is
    moved by ``M_prev`` and read in frame t-1, then moved by ``M`` turned by each angle and read in frame t, where
    it is seen (:func:`_seen`: facing the camera by ``min_cos``, and not behind what the depth shows by more than
    ``occlusion``);
    the cost is 1 - the zero-mean normalised cross-correlation of the points seen in both (a change of
    overall brightness does not count). Frame to frame, the texture is the same texture under nearly the
    same light, whichever side of the object is in view; the 2D pixels are compared, not tracks, so nothing
    slides along a stripe. A grid of 1 degree over +/- ``max_deg`` (evaluated at once), then a bounded
    refinement; ``M`` is turned only where ``min_points`` or more points are seen both times and the cost
    falls by ``min_gain`` (relative).
    """
    from scipy.optimize import minimize_scalar

    X, n = surface
    d0, d1 = depth if depth is not None else (None, None)
    ref = _seen(M_prev, X, n, poses[0], grey[0], K, min_cos, d0, occlusion)
    keep = np.isfinite(ref)
    if keep.sum() < min_points:
        return M
    X, n, ref = X[keep], n[keep], ref[keep]

    def costs(phis):
        seen = _seen(turn(M, symmetry, np.asarray(phis, float)), X, n, poses[1], grey[1], K, min_cos, d1, occlusion)
        return _ncc_costs(ref, seen, min_points)

    grid = np.radians(np.arange(-max_deg, max_deg + 0.5, 1.0))
    best = grid[int(np.argmin(costs(grid)[0]))]
    best = minimize_scalar(lambda f: costs([f])[0][0], bounds=(best - np.radians(1), best + np.radians(1)),
                           method="bounded").x
    (c0, c1), (n0, n1) = costs([0.0, best])
    if min(n0, n1) >= min_points and c1 < (1.0 - min_gain) * c0:
        return turn(M, symmetry, best)
    return M


def pose_by_photometry(starts: list[np.ndarray], refs: list[tuple], surface: tuple[np.ndarray, np.ndarray],
                       frame: tuple, K: np.ndarray, pose: np.ndarray, depth: np.ndarray | None = None,
                       occlusion: float = 0.03, *, min_cos: float = 0.3, iters: int = 8, min_points: int = 50,
                       max_deg: float = 10.0, max_m: float = 0.02, range_from: np.ndarray | None = None,
                       about: np.ndarray | None = None, unbounded: bool = False):
    """The motion at t, polished in all six degrees of freedom so that frame t shows the surface as the references do.

    ``starts``: candidate motions (4, 4); the one whose pixels match best is polished (the refinement against
    the first frame's cloud, which a noisy depth pulls off, or the previous motion carried on by the tracks).

    ``surface``: the object's revolved surface and normals (:func:`revolved_surface`, first-frame
    coordinates); ``refs``: ``(M_ref, grey_ref, pose_ref, depth_ref or None)`` per reference frame (the
    motion kept there, its blurred grey frame, ``T_first_from_ref``); ``frame``: frame t's blurred grey
    frame and its x / y derivatives (:func:`~egotraj_builders.stages.photometric_plane.blurred_frames`,
    the same blur as the references'), ``pose`` its ``T_first_from_t`` and ``depth`` its depth (metres,
    for occluders: what lies 5 % in front of a point hides it there). The surface points each reference shows
    (:func:`_seen`: ``occlusion``, :func:`occlusion_margin`) and that still face camera t keep the reference's
    grey level; Gauss-Newton on a small motion ``(v, w)`` applied after ``M`` (a translation ``v``, a rotation
    ``w`` about the points' centre, first-frame coordinates) minimises the robust photometric difference, a
    gain and bias per reference
    (:func:`~egotraj_builders.stages.photometric_plane.photometric_normal_equations`). Frame t's depth only
    marks occluders: the pose comes from the pixels. ``M`` is returned unchanged where fewer than
    ``min_points`` points are usable, where the correction exceeds ``max_deg`` degrees or ``max_m``
    metres, or where it does not lower the cost (the best start is returned then).

    ``about``: a point (first-frame coordinates, a sphere's centre) that stays where the best start puts it: the
    fit is a rotation about it, three degrees of freedom (``range_from`` is then ignored: the point fixes the range).

    ``unbounded``: return ``(motion, fit)``, ``fit`` the same without the ``max_deg`` / ``max_m`` bound (how far
    the pixels would move the start, where they ask for more than the bound allows), None where fewer than
    ``min_points`` points are usable at every start (the pixels show nothing of the pose).
    """
    from scipy.spatial.transform import Rotation

    tried = [(S, photometric_problem(S, refs, surface, frame, K, pose, depth, min_cos, occlusion, min_points))
             for S in starts]
    best, (problem, cost0, c, (A, b, used)) = min(tried, key=lambda sp: sp[1][1])
    if problem is None or not np.isfinite(cost0):
        return (best, None) if unbounded else best
    D, cost = np.eye(4), cost0
    J = np.eye(6)  # the step (v, w) as a function of the free parameters
    if about is not None:  # a turn w about the pivot moves Y by w x (Y - c) + w x (c - pivot): v = -[c - pivot]_x w
        pivot = transform_points(best, about[None])[0]
        J = np.vstack([-np.cross(c - pivot, np.eye(3)).T, np.eye(3)])  # column j: -(c - pivot) x e_j
    for _ in range(iters):
        if used < min_points:
            break
        A_, b_ = J.T @ A @ J, J.T @ b
        step = J @ -np.linalg.solve(A_ + 1e-6 * np.trace(A_) * np.eye(len(b_)), b_)
        R = Rotation.from_rotvec(step[3:]).as_matrix()
        D = geometry.se3(R, (pivot - R @ pivot) if about is not None else (c + step[:3] - R @ c)) @ D
        A, b, cost, used = problem(D)
        if np.linalg.norm(step[3:]) < 1e-4 and np.linalg.norm(step[:3]) < 1e-5:  # converged: 0.006 deg, 0.01 mm
            break
    angle = np.degrees(Rotation.from_matrix(D[:3, :3]).magnitude())
    moved = np.linalg.norm(D[:3, :3] @ c + D[:3, 3] - c)
    fit = best if used < min_points or not cost < cost0 else D @ best
    if fit is not best and range_from is not None and about is None:  # the distance from camera t as ``range_from``
        centre = surface[0].mean(0)  # has it; the bearing fitted
        p, q = transform_points(fit, centre[None])[0], transform_points(range_from, centre[None])[0]
        ray = (p - pose[:3, 3]) / np.linalg.norm(p - pose[:3, 3])
        fit[:3, 3] += ray * float(ray @ (q - p))
    out = best if angle > max_deg or moved > max_m else fit
    return (out, fit) if unbounded else out


def photometric_problem(M, refs, surface, frame, K, pose, depth, min_cos, occlusion, min_points):
    """:func:`pose_by_photometry`'s problem about ``M``.

    ``(normal equations as a function of the correction D, or None; the cost at M; the points' centre; the
    normal equations at M)``.
    """
    from egotraj_builders.stages.photometric_plane import photometric_normal_equations

    X, n = surface
    Y0 = transform_points(M, X)
    front = facing(Y0, n @ M[:3, :3].T, pose, min_cos)
    sets = []
    for M_ref, grey_ref, pose_ref, depth_ref in refs:
        I0 = _seen(M_ref, X, n, pose_ref, grey_ref, K, min_cos, depth_ref, occlusion)
        keep = np.isfinite(I0) & front
        if keep.sum() >= min_points:
            sets.append((keep, I0[keep]))
    if not sets:
        return None, np.inf, None, (None, None, 0)
    c = Y0[front].mean(0)
    grads = tuple({1: a} for a in frame)
    inv, dep = {1: np.linalg.inv(pose)}, None if depth is None else {1: depth}

    def normal_equations(D: np.ndarray):
        A, b, wrss, used = np.zeros((6, 6)), np.zeros(6), 0.0, 0
        for keep, I0 in sets:
            Y = transform_points(D, Y0[keep])
            dY = np.concatenate([np.broadcast_to(np.eye(3), (len(Y), 3, 3)),
                                 -np.cross((Y - c)[:, :, None], np.eye(3)[None], axis=1)], axis=2)
            a_, b_, w_, u_ = photometric_normal_equations(Y, dY, I0, [1], grads, inv, K, depth=dep)
            A, b, wrss, used = A + a_, b + b_, wrss + w_, used + u_
        return A, b, wrss / max(used, 1), used

    A, b, cost0, used = normal_equations(np.eye(4))
    return normal_equations, (cost0 if used >= min_points else np.inf), c, (A, b, used)


def depth_residual(M: np.ndarray, points: np.ndarray, normals: np.ndarray, target, pose: np.ndarray,
                   max_dist: float, *, min_cos: float = 0.3, min_points: int = 10) -> float:
    """How far the first frame's object points, moved by ``M``, lie from frame t's depth: RMS distance (metres).

    ``points`` / ``normals`` (N, 3): the first-frame object cloud, normals facing the first camera; ``target``:
    a ``scipy.spatial.cKDTree`` of frame t's points near the object (first-frame coordinates); ``pose``: frame
    t's camera. Only points that face that camera count (the rest are out of its sight), and each distance is
    capped at ``max_dist``. A turn about a true symmetry axis leaves it unchanged; a turn of an object that
    is not symmetric, or a swing the depth does not allow, raises it. inf with fewer than ``min_points``.
    """
    _, _, seen, d = depth_matches(M, points, normals, target, pose, max_dist, min_cos)
    if seen.sum() < min_points or target.n == 0:
        return float("inf")
    return float(np.sqrt(np.mean(np.minimum(d, max_dist) ** 2)))


def depth_matches(M: np.ndarray, points: np.ndarray, normals: np.ndarray, target, pose: np.ndarray, max_dist: float,
                  min_cos: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`depth_residual`'s matching: ``(Y, normals)`` moved by ``M``, ``seen`` (facing ``pose``), ``d``.

    ``d`` (seen.sum(),): metres to the nearest point of ``target``, inf beyond ``max_dist``; empty if it has none.
    """
    Y, n = points @ M[:3, :3].T + M[:3, 3], normals @ M[:3, :3].T
    seen = facing(Y, n, pose, min_cos)
    d = target.query(Y[seen], k=1, distance_upper_bound=max_dist)[0] if seen.any() and target.n else np.zeros(0)
    return Y, n, seen, d


def pose_disagreement_deg(A: np.ndarray, B: np.ndarray | None, symmetry=None) -> float:
    """How far apart two motions turn the object (degrees): here the refinement's (the shape) and the pixels' fit.

    The geodesic angle between their rotations; for a surface of revolution (``symmetry.quality`` is
    ``axis_symmetric``) the angle between where each turns its axis, since its shape cannot show the turn about
    it. Two largely independent measures of one pose that disagree by ``d`` put at least one of them ``d / 2``
    off: curation reads this per step (``CurationConfig.max_pose_disagreement_deg``, ``step_disagreement``). NaN
    where ``B`` is None (the pixels showed nothing: :func:`pose_by_photometry`'s ``unbounded`` fit).
    """
    if B is None:
        return float("nan")
    if getattr(symmetry, "quality", "ok") == "axis_symmetric":
        a = np.asarray(symmetry.axis, float) / np.linalg.norm(symmetry.axis)
        return float(np.degrees(np.arccos(np.clip((A[:3, :3] @ a) @ (B[:3, :3] @ a), -1.0, 1.0))))
    return float(np.degrees(geometry.geodesic_angle(A[:3, :3], B[:3, :3])))


def photometric_cost(M: np.ndarray, refs: list[tuple], surface, frame: tuple, K: np.ndarray, pose: np.ndarray,
                     depth: np.ndarray | None = None, occlusion: float = 0.03, *, min_cos: float = 0.3,
                     min_points: int = 50) -> float:
    """:func:`pose_by_photometry`'s cost (robust mean squared grey-level difference) of the motion ``M``; inf unseen."""
    return float(photometric_problem(M, refs, surface, frame, K, pose, depth, min_cos, occlusion, min_points)[1])
