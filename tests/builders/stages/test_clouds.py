"""Point-cloud helpers: flying pixels at silhouettes, the centroid of a surface with holes in its depth."""

from __future__ import annotations

import numpy as np
import pytest
from egotraj_builders.stages.clouds import off_surface, surface_centroid

from egotraj_data.geometry import backproject_depth


def cylinder_depth(size: int = 120, radius_px: float = 30.0, z: float = 0.5, r: float = 0.04, back: float = 1.5):
    """A vertical cylinder (axis across the image centre) at ``z`` metres before a wall at ``back``."""
    x = (np.arange(size) - size / 2 + 0.5) / radius_px  # -1..1 across the cylinder
    inside = np.abs(x) < 1
    front = z - r * np.sqrt(np.clip(1 - x ** 2, 0, 1))  # nearer in the middle, grazing at the sides
    depth = np.tile(np.where(inside, front, back), (size, 1)).astype(np.float32)
    mask = np.tile(inside, (size, 1))
    return depth, mask


def test_flying_pixels_at_the_silhouette_go_and_the_grazing_surface_stays():
    depth, mask = cylinder_depth()
    assert not off_surface(depth, mask).any()  # exact: the grazing columns are kept
    rng = np.random.default_rng(0)
    cols = np.flatnonzero(mask[0])
    edge = np.zeros_like(mask)
    edge[:, [cols[0], cols[-1]]] = rng.random((len(mask), 2)) < 0.6  # the outermost columns, as the noise model
    noisy = depth.copy()
    mix = rng.random(depth.shape).astype(np.float32)
    noisy[edge] = (depth + mix * (1.5 - depth))[edge]
    noisy[5:9, 50:54] = np.nan  # a hole is neither kept nor off
    far = edge & (noisy > 1.1 * depth)
    off = off_surface(noisy, mask)
    assert far.sum() > 20 and np.array_equal(off & far, far)  # every pixel smeared more than 10 % goes
    assert not (off & ~edge).any() and not off[5:9, 50:54].any()
    assert not off_surface(noisy, mask, rel=10.0).any()


def test_a_thin_part_keeps_its_pixels():
    depth = np.full((40, 40), 2.0, np.float32)
    mask = np.zeros((40, 40), bool)
    mask[:, 20] = True  # a one-pixel handle, sloping away
    depth[:, 20] = np.linspace(0.4, 0.5, 40)
    assert not off_surface(depth, mask).any()


def test_the_centroid_of_a_surface_does_not_move_away_from_a_hole_in_its_depth():
    depth, mask = cylinder_depth()
    mask[:20] = mask[-20:] = False  # a band of the cylinder, the wall around it
    K = np.array([[100.0, 0, 60], [0, 100.0, 60], [0, 0, 1]])
    pts, valid = backproject_depth(depth, K)
    whole = pts[mask].mean(0)
    assert np.allclose(surface_centroid(depth, mask, mask & valid, K), whole)  # nothing missing: the plain mean
    holed = depth.copy()
    holed[20:60, 30:60] = np.nan  # depth missing over a quarter of the band, on one side
    measured = mask & np.isfinite(holed)
    pts_h, _ = backproject_depth(holed, K)
    seen = pts_h[measured].mean(0)  # the measured pixels alone: 3.9 cm off, towards the side with depth
    filled = surface_centroid(holed, mask, measured, K)
    assert np.linalg.norm(seen - whole) > 0.01
    assert np.linalg.norm(filled - whole) < 0.1 * np.linalg.norm(seen - whole)
    assert np.isnan(surface_centroid(holed, mask, np.zeros_like(mask), K)).all()


def test_normals_are_turned_to_face_the_eye_and_nearness_has_a_radius():
    o3d = pytest.importorskip("open3d")
    from egotraj_builders.stages.clouds import facing_normals, within

    pts = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.normals = o3d.utility.Vector3dVector(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    P, N = facing_normals(cloud, np.zeros(3))  # the eye at the origin, in front of the points' -z side
    np.testing.assert_array_equal(P, pts)
    np.testing.assert_array_equal(N, [[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    assert not facing_normals(o3d.geometry.PointCloud(cloud.points), np.zeros(3))[1].any()  # no normals: zeros
    assert within(pts, pts[:1] + [0.0, 0.0, 0.009], 0.01).tolist() == [True, False]
    assert within(np.zeros((0, 3)), pts, 0.01).shape == (0,)
