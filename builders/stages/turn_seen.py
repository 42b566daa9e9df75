"""How well a step holds an object's rotation: the least-seen turn, and the depth's pin of a turn.

A photometric fit of the object's surface (:func:`~egotraj_builders.stages.twist.pose_by_photometry`) is a
Gauss-Newton problem whose normal matrix is the pixels' information about the six degrees of freedom of the
motion; the first frame's points against frame t's depth (point to plane) add the shape's. Where a texture
repeats along a turn (stripes ringing a flask about its axis) and the shape does not change with it (a surface of
revolution, a flat spoon rolled), that turn shows almost nothing: its standard deviation is large, whatever the
fits report as their optimum. :func:`least_seen_turn` reads it off both; :func:`turn_pin` asks the depth alone
about a given axis (a symmetry mark's test).

Frames: first-frame camera coordinates (OpenCV axes, metres); motions 4 x 4 that carry frame 0's points to t.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from egotraj_builders.stages.symmetry import perpendicular_basis
from egotraj_builders.stages.twist import depth_matches, photometric_problem, turn


class SeenTurn(NamedTuple):
    """:func:`least_seen_turn`'s answer."""

    sd_deg: float  # the standard deviation of the rotation about ``axis`` (degrees, at most 180); NaN: nothing seen
    axis: np.ndarray  # (3,) unit, first-frame camera coordinates at t (zeros where nothing is seen)


def least_seen_turn(M: np.ndarray, refs: list[tuple], surface, frame: tuple, K: np.ndarray, pose: np.ndarray,
                    depth: np.ndarray | None = None, occlusion: float = 0.03, *, shape: tuple | None = None,
                    min_cos: float = 0.3, min_points: int = 50) -> SeenTurn:
    """The standard deviation (degrees) of the rotation of ``M`` about the axis that pixels and depth see least.

    The arguments up to ``occlusion`` are :func:`~egotraj_builders.stages.twist.pose_by_photometry`'s, ``M`` the
    motion at t. The pixels' normal matrix of the small motion ``(v, w)`` after ``M`` (a translation, a rotation
    about the seen points' centre), over their robust mean squared grey-level residual, is their information;
    ``shape``: ``(points, normals, target, max_dist)``, the first frame's object points and normals facing its
    camera, a ``scipy.spatial.cKDTree`` of frame t's points near the object and the distance (metres) within
    which one counts, adds the depth's: each point moved by ``M`` that faces camera t and has a target point
    within ``max_dist`` constrains the motion along its normal, to the RMS of those distances. The translation
    along camera t's ray through the centre is the refinement's range (not a parameter); the two across it are
    unknown (the Schur complement). ``sd_deg`` is the root of the largest eigenvalue of the rotation's covariance,
    ``axis`` its eigenvector. Every point and pixel is taken as an independent measurement, and a depth error
    smooth over the object (a monocular estimate's) is not one: ``sd_deg`` is a lower bound, to be compared
    between steps and samples. 180 where they hold none of that turn, NaN where fewer than ``min_points`` points
    are seen.
    """
    problem, s2, c, (A, _, used) = photometric_problem(M, refs, surface, frame, K, pose, depth, min_cos, occlusion,
                                                        min_points)
    if problem is None or not np.isfinite(s2) or used < min_points:
        return SeenTurn(float("nan"), np.zeros(3))
    info = A / max(s2, 1e-12) + (0.0 if shape is None else _shape_information(M, *shape, pose, c, min_cos))
    ray = (c - pose[:3, 3]) / np.linalg.norm(c - pose[:3, 3])
    J = np.zeros((6, 5))
    J[:3, :2], J[3:, 2:] = perpendicular_basis(ray).T, np.eye(3)
    B = J.T @ info @ J
    lo, vecs = np.linalg.eigh(B[2:, 2:] - B[2:, :2] @ np.linalg.pinv(B[:2, :2]) @ B[:2, 2:])
    return SeenTurn(min(float(np.degrees(1.0 / np.sqrt(lo[0]))), 180.0) if lo[0] > 0 else 180.0, vecs[:, 0])


def _shape_information(M, points, normals, target, max_dist, pose, c, min_cos, floor_m: float = 1e-4):
    """(6, 6): the depth's information about a small motion ``(v, w)`` after ``M`` (``w`` about ``c``), point to plane.

    The noise: the RMS distance of the points that count, at least ``floor_m`` (metres). Zeros where fewer than 10
    count.
    """
    if not target.n:
        return np.zeros((6, 6))
    Y, n, seen, d = depth_matches(M, points, normals, target, pose, max_dist, min_cos)
    near = np.isfinite(d)
    if near.sum() < 10:
        return np.zeros((6, 6))
    Y, n, d = Y[seen][near], n[seen][near], d[near]
    j = np.c_[n, np.cross(Y - c, n)]  # d(n · Y) / d(v, w)
    return j.T @ j / max(float(np.sqrt(np.mean(d ** 2))), floor_m) ** 2


def turn_pin(distance, M: np.ndarray, symmetry, spacing: float, deg: float = 5.0, base: float | None = None) -> float:
    """How far a turn of ``M`` by +/- ``deg`` about ``symmetry``'s axis moves the points off the depth (pixels).

    ``distance``: :func:`~egotraj_builders.stages.twist.depth_residual` of a motion (metres); ``base``: ``distance(M)``
    where the caller has it. The root of what the turns add to ``M``'s mean square (so the depth's own noise
    cancels), over ``spacing`` (metres between pixels at the object: so much a turn adds where it slides the points
    between the depth's samples). About 0.5 or less for a surface of revolution; more where part of the shape is
    not (a mug's handle in view). NaN where ``distance(M)`` is not finite.
    """
    base = distance(M) if base is None else base
    if not np.isfinite(base):
        return float("nan")
    turned = [distance(turn(M, symmetry, s * np.radians(deg))) for s in (1, -1)]
    return float(np.sqrt(max(0.0, (turned[0] ** 2 + turned[1] ** 2) / 2 - base ** 2)) / spacing)


def pixel_spacing(target: np.ndarray, pose: np.ndarray, K: np.ndarray) -> float:
    """Metres between neighbouring pixels at the object (:func:`turn_pin`'s ``spacing``); NaN without points.

    The median distance of frame t's points ``target`` (N, 3) from camera t (``pose``, ``T_first_from_t``) over
    the focal length.
    """
    if not len(target):
        return float("nan")
    return float(np.median(np.linalg.norm(target - pose[:3, 3], axis=1)) / K[0, 0])
