"""Point-cloud helpers: flying pixels at silhouettes, the centroid of a surface with holes in its depth, depth fused at
rest."""

from __future__ import annotations

import numpy as np
import pytest
from egotraj_builders.stages.clouds import fused_at_rest, off_surface, surface_centroid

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


def _plane_depth(K: np.ndarray, T_first_from_k: np.ndarray, size: int, n: np.ndarray, d: float) -> np.ndarray:
    """Depth (metres) seen from camera k of the plane ``n . X = d`` (first-frame camera coordinates)."""
    v, u = np.mgrid[:size, :size].astype(float)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T  # camera k, z = 1
    R, t = T_first_from_k[:3, :3], T_first_from_k[:3, 3]
    return ((d - n @ t) / (rays @ R.T @ n)).astype(np.float32)


def test_depth_fused_at_rest_takes_the_noise_out_of_the_mask_and_leaves_the_rest():
    """A tilted board at rest seen from 9 head poses, per-pixel noise (2 %) and holes new in every frame."""
    from scipy.spatial.transform import Rotation

    size, rng = 96, np.random.default_rng(3)
    K = np.array([[90.0, 0, 48], [0, 90.0, 48], [0, 0, 1]])
    n = np.array([0.0, -0.3, -1.0]) / np.linalg.norm([0.0, -0.3, -1.0])
    poses = [np.eye(4)]
    for _ in range(8):  # a head turned by up to 2 degrees and moved by up to 1 cm
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rotation.from_rotvec(rng.normal(0, 0.02, 3)).as_matrix(), rng.normal(0, 0.006, 3)
        poses.append(T)
    truth = [_plane_depth(K, T, size, n, -0.5) for T in poses]
    noisy = [z * (1 + 0.02 * rng.normal(size=z.shape)).astype(np.float32) for z in truth]
    for z in noisy:
        z[rng.random(z.shape) < 0.05] = np.nan  # holes
    mask = np.zeros((size, size), bool)
    mask[20:76, 20:76] = True
    fused = fused_at_rest(noisy[0], np.stack(noisy[1:]), K, np.stack(poses[1:]), mask)
    err = lambda z: np.nanmedian(np.abs(z / truth[0] - 1)[mask])  # noqa: E731
    assert err(fused) < 0.5 * err(noisy[0]), (err(fused), err(noisy[0]))  # median of 9: 0.41 of one frame's
    assert np.isfinite(fused[mask]).mean() > 0.999 > np.isfinite(noisy[0][mask]).mean()  # its holes filled
    np.testing.assert_array_equal(fused[~mask], noisy[0][~mask])  # outside the mask: frame 0's own
    assert fused.dtype == noisy[0].dtype
    exact = fused_at_rest(truth[0], np.stack(truth[1:]), K, np.stack(poses[1:]), mask)
    assert np.abs(exact / truth[0] - 1)[mask].max() < 2e-3  # carried and back: no bias at pixel rounding
    empty = fused_at_rest(np.full_like(truth[0], np.nan), np.full((2, size, size), np.nan, np.float32), K,
                          np.stack(poses[1:3]), mask)
    assert np.isnan(empty).all()  # nothing measured anywhere: nothing invented
