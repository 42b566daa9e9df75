"""Robust rigid fits and the minimal bounding box (``stages/rotation.py``)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.stages.rotation import minimal_bbox, robust_kabsch
from scipy.spatial import Delaunay

from egotraj_data import geometry as G


def test_robust_kabsch_with_30_percent_outliers(rng):
    src = rng.normal(0, 0.05, (200, 3))
    T = G.se3(G.rpy_to_matrix(np.array([0.3, -0.2, 0.9])), np.array([0.05, -0.02, 0.1]))
    dst = G.transform_points(T, src) + rng.normal(0, 0.0005, (200, 3))
    bad = rng.choice(200, 60, replace=False)
    dst[bad] += rng.normal(0, 0.05, (60, 3))
    fit, inliers = robust_kabsch(src, dst)
    assert np.degrees(G.geodesic_angle(fit[:3, :3], T[:3, :3])) < 0.2
    assert np.linalg.norm(fit[:3, 3] - T[:3, 3]) < 0.002
    assert inliers[bad].mean() < 0.1 and inliers[np.setdiff1d(np.arange(200), bad)].mean() > 0.9
    plain = G.kabsch(src, dst)[0]
    assert np.degrees(G.geodesic_angle(plain, T[:3, :3])) > 1.0  # outliers do hurt a plain fit


def test_robust_kabsch_needs_three_points():
    with pytest.raises(ValueError, match=">= 3 points, got 2"):
        robust_kabsch(np.zeros((2, 3)), np.zeros((2, 3)))


def test_minimal_bbox_contains_every_point_and_is_tight(rng):
    R = G.rpy_to_matrix(np.array([0.4, -0.3, 1.1]))
    pts = (rng.uniform(-1, 1, size=(500, 3)) * [0.05, 0.02, 0.01]) @ R.T + [0.1, 0.0, 0.6]
    box = minimal_bbox(pts)
    assert box.shape == (8, 3)
    hull = Delaunay(box)
    inside = hull.find_simplex(pts, tol=1e-6) >= 0
    assert inside.all(), f"{(~inside).sum()} points outside the box"
    volume = np.prod(2 * np.array([0.05, 0.02, 0.01]))  # the generating box; the minimal one is no larger
    hull_volume = sum(abs(np.linalg.det(box[s[1:]] - box[s[0]])) / 6 for s in hull.simplices)
    assert hull_volume <= 1.05 * volume
