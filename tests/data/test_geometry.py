import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from egotraj_data import geometry as G
from egotraj_data.errors import ConventionError

seeds = st.integers(min_value=0, max_value=2**31 - 1)


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_rotation_conversions_match_scipy(seed):
    r = Rotation.random(12, random_state=seed)
    R = r.as_matrix().reshape(3, 4, 3, 3)  # leading batch dims
    np.testing.assert_allclose(G.matrix_to_rotvec(R), r.as_rotvec().reshape(3, 4, 3), atol=1e-9)
    np.testing.assert_allclose(G.rotvec_to_matrix(r.as_rotvec().reshape(3, 4, 3)), R, atol=1e-9)
    q = G.matrix_to_quat(R)
    np.testing.assert_allclose(q, r.as_quat(canonical=True).reshape(3, 4, 4), atol=1e-9)
    np.testing.assert_allclose(G.quat_to_matrix(q), R, atol=1e-9)
    np.testing.assert_allclose(G.rpy_to_matrix(G.matrix_to_rpy(R)), R, atol=1e-9)
    np.testing.assert_allclose(G.matrix_to_rpy(R), r.as_euler("xyz").reshape(3, 4, 3), atol=1e-9)
    np.testing.assert_allclose(G.quat_to_rotvec(G.rotvec_to_quat(r.as_rotvec())), r.as_rotvec(), atol=1e-9)


def test_rpy_is_extrinsic_xyz():
    # roll about x by 90 deg maps +y to +z
    R = G.rpy_to_matrix(np.array([np.pi / 2, 0, 0]))
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)


def test_q_and_minus_q_are_the_same_rotation(rng):
    q = Rotation.random(5, random_state=3).as_quat()
    np.testing.assert_allclose(G.quat_to_matrix(q), G.quat_to_matrix(-q), atol=1e-12)
    assert np.all(G.matrix_to_quat(G.quat_to_matrix(-q))[:, 3] >= 0)  # canonical w >= 0


def test_wxyz_reorder_roundtrip():
    q = np.array([[0.1, 0.2, 0.3, 0.9]])
    assert G.xyzw_to_wxyz(q).tolist() == [[0.9, 0.1, 0.2, 0.3]]
    np.testing.assert_array_equal(G.wxyz_to_xyzw(G.xyzw_to_wxyz(q)), q)


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_se3_inverse_and_associativity(seed):
    rng = np.random.default_rng(seed)
    Ts = [G.se3(Rotation.random(4, random_state=seed + i).as_matrix(), rng.normal(size=(4, 3))) for i in range(3)]
    np.testing.assert_allclose(Ts[0] @ G.se3_inverse(Ts[0]), np.broadcast_to(np.eye(4), (4, 4, 4)), atol=1e-12)
    np.testing.assert_allclose(G.se3_compose(G.se3_compose(Ts[0], Ts[1]), Ts[2]),
                               G.se3_compose(Ts[0], G.se3_compose(Ts[1], Ts[2])), atol=1e-12)
    p = rng.normal(size=(4, 7, 3))
    back = G.transform_points(G.se3_inverse(Ts[0]), G.transform_points(Ts[0], p))
    np.testing.assert_allclose(back, p, atol=1e-12)


def test_rotation_about_keeps_its_point_and_rotates_the_rest(rng):
    R = Rotation.random(5, random_state=7).as_matrix()
    p = rng.normal(size=(5, 3))
    T = G.rotation_about(R, p)
    np.testing.assert_allclose(G.transform_points(T, p[:, None])[:, 0], p, atol=1e-12)
    x = rng.normal(size=(5, 3))
    np.testing.assert_allclose(G.transform_points(T, x[:, None])[:, 0], np.einsum("nij,nj->ni", R, x - p) + p,
                               atol=1e-12)


def test_backproject_then_project_roundtrip(rng):
    K = G.intrinsics_matrix(500.0, 480.0, 320.0, 240.0)
    uv = rng.uniform(0, 640, (10, 2))
    d = rng.uniform(0.3, 3.0, 10)
    p = G.backproject_pixels(uv, d, K)
    np.testing.assert_allclose(p[:, 2], d)
    np.testing.assert_allclose(G.project(p, K), uv, atol=1e-9)


def test_backproject_depth_marks_invalid():
    K = G.intrinsics_matrix(100.0, 100.0, 1.0, 1.0)
    depth = np.array([[1.0, 0.0, np.nan], [2.0, 2.0, np.inf]])
    pts, valid = G.backproject_depth(depth, K)
    assert valid.tolist() == [[True, False, False], [True, True, False]]
    np.testing.assert_allclose(pts[1, 0], [2.0 * (0 - 1) / 100, 0.0, 2.0])
    assert np.isnan(pts[0, 1]).all()


def test_project_behind_camera_is_nan():
    K = G.intrinsics_matrix(100.0, 100.0, 50.0, 50.0)
    uv = G.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]), K)
    assert np.isnan(uv[0]).all() and uv[1].tolist() == [50.0, 50.0]


def test_pixel_index_rounds_to_the_pixel_square_that_holds_the_point():
    uv = np.array([[-0.5, 0.0], [-0.51, 0.0], [3.49, 1.5], [2.5, 2.5], [3.5, 0.0], [np.nan, np.nan], [1.0, -0.6]])
    col, row, inside = G.pixel_index(uv, (3, 4))  # H 3, W 4: u in [-0.5, 3.5), v in [-0.5, 2.5)
    assert inside.tolist() == [True, False, True, False, False, False, False]
    assert col.tolist() == [0, 0, 3, 3, 3, 0, 1]  # 2.5 -> 3, not numpy's half-to-even 2; outside: clipped in
    assert row.tolist() == [0, 0, 2, 2, 0, 0, 0]
    assert G.pixel_index(np.zeros((2, 5, 2)), (3, 4, 3))[2].shape == (2, 5)


def test_project_batched_intrinsics():
    K = np.stack([G.intrinsics_matrix(100, 100, 0, 0), G.intrinsics_matrix(200, 200, 10, 10)])
    p = np.ones((2, 5, 3))
    uv = G.project(p, K)
    assert uv.shape == (2, 5, 2)
    np.testing.assert_allclose(uv[1, 0], [210, 210])


@pytest.mark.parametrize("with_scale", [False, True])
def test_kabsch_recovers_motion(rng, with_scale):
    src = rng.normal(size=(50, 3))
    R = Rotation.random(random_state=7).as_matrix()
    s = 1.7 if with_scale else 1.0
    dst = s * src @ R.T + [0.3, -0.2, 1.0]
    R_hat, t_hat, s_hat = G.kabsch(src, dst, with_scale=with_scale)
    np.testing.assert_allclose(R_hat, R, atol=1e-9)
    np.testing.assert_allclose(t_hat, [0.3, -0.2, 1.0], atol=1e-9)
    np.testing.assert_allclose(s_hat, s, atol=1e-9)


def test_kabsch_never_returns_a_reflection(rng):
    src = rng.normal(size=(20, 3))
    dst = src * [1, 1, -1]  # a mirror image: the best proper rotation, det +1
    R, _, _ = G.kabsch(src, dst)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_kabsch_batched(rng):
    src = rng.normal(size=(6, 30, 3))
    Rs = Rotation.random(6, random_state=1).as_matrix()
    dst = np.einsum("bij,bnj->bni", Rs, src)
    R, t, _ = G.kabsch(src, dst)
    np.testing.assert_allclose(R, Rs, atol=1e-9)
    np.testing.assert_allclose(t, 0, atol=1e-9)


def test_geodesic_angle_and_wrap():
    I = np.eye(3)
    half = G.rotvec_to_matrix(np.array([np.pi, 0, 0]))
    assert G.geodesic_angle(I, half) == pytest.approx(np.pi)
    assert G.geodesic_angle(I, I) == pytest.approx(0.0)
    np.testing.assert_allclose(G.wrap_angle([np.pi, -np.pi, 3 * np.pi / 2, 0.1]), [-np.pi, -np.pi, -np.pi / 2, 0.1])


def test_bad_shapes_raise_convention_error():
    with pytest.raises(ConventionError, match=r"quat must have shape \(\.\.\., 4\), got \(3,\)"):
        G.quat_to_matrix(np.zeros(3))
    with pytest.raises(ConventionError, match="same shape"):
        G.kabsch(np.zeros((4, 3)), np.zeros((5, 3)))
