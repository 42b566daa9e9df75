"""Rotational symmetry of the object, from its first-frame point cloud (this project's addition).

A can, a bottle or a bowl is a surface of revolution: a turn about its axis leaves the shape unchanged, so
that part of its rotation can only come from texture, and a dataset should say so rather than present it
as measured. :func:`rotational_symmetry` tests, for candidate axes (the support plane's normal, axes tilted
from it by up to 30 degrees, the cloud's principal axes),
whether every surface normal's line meets the axis (:func:`normal_lines`) over a wide enough arc. A sphere
passes about every axis.

Frames: points and axes in first-frame camera coordinates (OpenCV axes, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from egotraj_data.schema import QUALITIES

MIN_SPREAD = 0.7  # the spread test's limit (normal_lines; chosen at stop 48, see rotational_symmetry)


@dataclass(frozen=True)
class Symmetry:
    """The test's verdict.

    ``quality`` (a :data:`~egotraj_data.schema.QUALITIES` value), the axis (unit, or zeros), its residual, and
    a point on the axis (a sphere's centre; metres).
    """

    quality: str
    axis: np.ndarray
    residual: float
    point: np.ndarray | None = None
    tight: Symmetry | None = None  # the verdict without the roughness allowance, where one widened the limit

    def __post_init__(self):
        """Refuse a quality the schema does not know."""
        if self.quality not in QUALITIES:
            raise ValueError(f"symmetry quality must be one of {QUALITIES}, got {self.quality!r}")


def perpendicular_basis(a: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal vectors spanning the plane normal to unit ``a``."""
    t = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(a, t)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(a, u)])


def anisotropy(xy: np.ndarray) -> float:
    """sqrt(least / greatest eigenvalue) of the covariance of 2D points ``xy`` (N, 2): 1 round, 0 a line."""
    lo, hi = np.linalg.eigvalsh(np.cov(np.asarray(xy, float).T))
    return float(np.sqrt(max(lo, 0.0) / hi)) if hi > 0 else 0.0


def normal_lines(points: np.ndarray, normals: np.ndarray, axis: np.ndarray, max_outside: float = 0.05,
                 min_spread: float | None = MIN_SPREAD) -> tuple[float, float, np.ndarray]:
    """How nearly the surface normals' lines all meet one line along unit ``axis``.

    On a surface of revolution every normal lies in a plane through the axis, so its line meets the axis;
    on a box's side face the normal lines are parallel and no line meets them all. Normals parallel to the
    axis (a can's lid) hold in any case and are left out. With ``w = n × a`` (unit), the distance of the
    normal line through ``p`` to the axis through ``c`` is ``(p - c)·w``: linear in ``c``, fitted by
    iteratively reweighted least squares. The points left out must be a cap on the axis: no more than
    ``max_outside`` of all points may lie farther from it than 1.25 times the side's 95th percentile radius
    (a spoon's bowl is nearly round; its flat handle is no lid). And all points must spread about the axis as
    the side turns around it: seen along the axis, the cloud's :func:`anisotropy` must be at least
    ``min_spread`` times that of the side points' directions from the axis (a ring sector is as round as its
    arc, whatever its radius; a flat handle held about its normal is a line across a round bowl; points beyond
    the cap test's radius, flying pixels among them, are left out of both). Returns (median
    distance / median radius, the arc in degrees the points cover about the axis, the point of the axis nearest
    the points' mean); ``inf`` when fewer than 30 points are usable or the cap or the spread test fails.
    """
    w = np.cross(normals, axis)
    nw = np.linalg.norm(w, axis=1)
    side = nw > 0.5
    if side.sum() < 30:
        return float("inf"), 0.0, points.mean(0)
    ws, ps = w[side] / nw[side, None], points[side]
    B = perpendicular_basis(axis)
    c0 = ps.mean(0)
    A, b = ws @ B.T, np.einsum("ij,ij->i", ws, ps - c0)
    wt = np.ones(len(b))
    for _ in range(4):
        x, *_ = np.linalg.lstsq(A * wt[:, None], b * wt, rcond=None)
        r = A @ x - b
        wt = 1.0 / np.maximum(1.0, np.abs(r) / (1.5 * np.median(np.abs(r)) + 1e-12))
    uv = (ps - c0) @ B.T - x
    rad = np.linalg.norm(uv, axis=1)
    ang = np.sort(np.arctan2(uv[:, 1], uv[:, 0]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    arc = float(np.degrees(2 * np.pi - gaps.max()))
    centre = c0 + x @ B
    xy = (points - centre) @ B.T
    near = np.linalg.norm(xy, axis=1) <= 1.25 * np.quantile(rad, 0.95)
    if (~side & ~near).mean() > max_outside:
        return float("inf"), arc, centre
    turn = anisotropy(uv[near[side]] / np.maximum(rad[near[side]], 1e-12)[:, None])  # the side's directions
    if min_spread is not None and anisotropy(xy[near]) < min_spread * turn:
        return float("inf"), arc, centre
    return float(np.median(np.abs(r)) / max(np.median(rad), 1e-9)), arc, centre


def _candidates(points: np.ndarray, normals: np.ndarray, normal: np.ndarray | None) -> list[np.ndarray]:
    """Candidate axes, the points' principal axes last.

    The principal directions of the surface normals (a can's side normals are orthogonal to its axis, its
    lid's along it), the plane normal and axes around it (10, 20, 30 degrees, 8 azimuths), and the principal
    axes of the points.
    """
    out = list(np.linalg.eigh(normals.T @ normals)[1].T)
    if normal is not None:
        n = np.asarray(normal, float) / np.linalg.norm(normal)
        B = perpendicular_basis(n)
        out.append(n)
        for tilt in np.radians([10, 20, 30]):
            for az in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                out.append(np.cos(tilt) * n + np.sin(tilt) * (np.cos(az) * B[0] + np.sin(az) * B[1]))
    _, _, vt = np.linalg.svd(points - points.mean(0), full_matrices=False)
    return out + list(vt)


def rotational_symmetry(points: np.ndarray, normal: np.ndarray | None = None, *, max_residual: float = 0.08,
                        min_arc_deg: float = 90.0, normal_radius: float = 0.02, normal_nn: int = 150,
                        min_points: int = 100, prefer_normal: float = 0.3, roughness: float | None = None,
                        roughness_ref: float = 0.009, roughness_gain: float = 2.0,
                        min_spread: float | None = MIN_SPREAD) -> Symmetry:
    """Whether the object cloud ``points`` (N, 3) is a surface of revolution, and about which axis.

    ``normal``: the support plane's normal (first-frame camera coordinates), the likely axis of an object
    standing on it. Surface normals are estimated from at most ``normal_nn`` points within ``normal_radius``
    (m). An axis passes when the normals' lines meet it to within ``max_residual`` of the radius
    (:func:`normal_lines`, whose spread test takes ``min_spread``) over an arc of at least ``min_arc_deg``.
    ``spherical`` when all three principal axes pass (the point is then the centre, where the three axes come
    nearest). ``min_spread`` 0.7 (stop 48): the surfaces of revolution the test marks score 0.91 or more on
    the first frames of tuning and diagnosis clips (exact to 5 % depth error) and raw takes (exact to 2 %),
    mugs 0.74 or more, spoons 0.29 (one held up) to 0.86. The plane's normal is
    taken over a better-fitting axis when its residual is within ``prefer_normal`` (relative) of that one's:
    depth noise tilts the best of the candidates, 10 degrees apart, by one step more often than an object
    standing on the table is tilted. ``max_residual`` 0.08 (0.07 until stop 25) passes a bottle whose
    normals 2 % depth noise had tilted just past 0.07 (tuning seed 102), and no other object of the tuning
    clips, exact or noisy.

    ``roughness``: how far the same depth bends the table beside the object
    (:func:`~egotraj_builders.stages.support_plane.plane_roughness`), where there is one. The smooth error
    field of a monocular estimate bends the object as it bends the table, and the residual of a true surface
    of revolution grows with it (first frames of tuning seeds 0-149: a median of 0.011 at exact depth, about
    0.011 + 4.5 times the roughness under noise). The limit becomes ``max_residual + roughness_gain * max(0,
    roughness - roughness_ref)``; ``roughness_ref`` is the median roughness of the 2 % tuning depth, at which
    ``max_residual`` was chosen. Gain 2 (the same first frames): cans, bottles and bowls marked at 3.5 % 21/48
    -> 33/48, at 5 % 4/48 -> 21/48; boxes, knives and spoons marked 3/56 and 1/56 as before, 12/56 -> 14/56
    at 2 %. ``spherical`` keeps the tight limit: it gives up the whole rotation, and the ring can hold more
    than a flat table where the depth is exact (tuning seed 5: roughness 0.018; a held-out bowl at exact
    depth became "spherical" without this).
    """
    import open3d as o3d

    pts = np.asarray(points, float)
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts) < min_points:
        return Symmetry("ok", np.zeros(3), float("inf"))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius, max_nn=normal_nn))
    nrm = np.asarray(pc.normals)
    cands = _candidates(pts, nrm, normal)  # the plane normal, where given, comes after the normals' 3 directions
    scores = [normal_lines(pts, nrm, a / np.linalg.norm(a), min_spread=min_spread)
              for a in cands]  # (residual, arc, centre) per axis
    verdict = partial(_verdict, scores, cands, tight=max_residual, min_arc_deg=min_arc_deg,
                      normal_at=3 if normal is not None else None, prefer_normal=prefer_normal)
    tight = verdict(max_residual)
    if roughness is None or not np.isfinite(roughness) or roughness <= roughness_ref:
        return tight
    return replace(verdict(max_residual + roughness_gain * (roughness - roughness_ref)), tight=tight)


def lying_flat(mark: Symmetry, share: float, normal: np.ndarray, *, min_share: float = 0.25,
               max_off_deg: float = 1.0) -> Symmetry:
    """``mark``, or ``ok`` where an object lying flat on its support plane was marked about another axis.

    ``share``: the share of the object's first-frame points within 1 cm of the plane
    (:func:`~egotraj_builders.stages.curate.plane_share`); ``normal``: the plane's unit normal. An object
    lying flat on the table can be a surface of revolution only about the table's normal (a plate); under
    noisy depth the thin cloud of a spoon can pass the test about a candidate tilted from it. Diagnosis clip
    1125 at 2 %: a spoon with 48 % of its points on the table, marked about an axis 20° off the normal and
    turned 127° on the table, came out 26.8° off, and 4.2° taken as not symmetric. In the first frames at 2 %
    (tuning and diagnosis clips), objects not lying on the table have 0-12 % of their points there, spoons
    lying on it 36-59 %: ``min_share`` lies in the gap. ``max_off_deg``: how far from the normal the axis may be.
    """
    if mark.quality != "axis_symmetric" or share < min_share:
        return mark
    if abs(float(np.asarray(mark.axis) @ np.asarray(normal, float))) >= np.cos(np.radians(max_off_deg)):
        return mark
    return Symmetry("ok", np.zeros(3), mark.residual)


def _verdict(scores: list, cands: list, limit: float, *, tight: float, min_arc_deg: float, normal_at: int | None,
             prefer_normal: float) -> Symmetry:
    """:func:`rotational_symmetry`'s verdict from the candidates' ``scores`` under the residual ``limit``.

    ``spherical`` always takes the ``tight`` limit; ``normal_at``: the plane normal's index in ``cands``.
    """
    ok = [res < limit and arc >= min_arc_deg for res, arc, _ in scores]
    if all(res < tight and arc >= min_arc_deg for res, arc, _ in scores[-3:]):
        centre = _nearest_point([c for _, _, c in scores[-3:]], cands[-3:])
        return Symmetry("spherical", np.zeros(3), max(res for res, _, _ in scores[-3:]), centre)
    good = [(scores[i][0], i) for i in range(len(scores)) if ok[i]]
    if not good:
        return Symmetry("ok", np.zeros(3), min(res for res, _, _ in scores))
    r, i = min(good)
    if normal_at is not None and ok[normal_at] and scores[normal_at][0] <= (1 + prefer_normal) * r:
        r, i = scores[normal_at][0], normal_at  # an object resting on the plane stands on its axis
    a = cands[i] / np.linalg.norm(cands[i])
    return Symmetry("axis_symmetric", a if a[1] <= 0 else -a, float(r), scores[i][2])  # axis up in the image


def _nearest_point(points: list[np.ndarray], dirs: list[np.ndarray]) -> np.ndarray:
    """The point nearest (least squares) to the lines through ``points`` along unit ``dirs``."""
    A = sum(np.eye(3) - np.outer(d, d) for d in dirs)
    b = sum((np.eye(3) - np.outer(d, d)) @ p for p, d in zip(points, dirs))
    return np.linalg.solve(A, b)
