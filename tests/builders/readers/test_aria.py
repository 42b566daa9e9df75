"""Aria FISHEYE624 projection and undistortion to a pinhole image, implemented here."""

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from egotraj_builders.readers.aria import fisheye624_project, scale_params, undistort, undistort_maps  # noqa: E402

# a realistic Aria RGB calibration (values of the order of the public sample's)
PARAMS = np.array([609.4, 706.3, 704.2, 0.40, -0.45, -0.05, 1.2, -1.6, 0.6, 1e-4, -2e-4, -3e-4, 1e-4, 2e-4, -1e-4])


def test_zero_distortion_is_equidistant():
    p = np.array([300.0, 320.0, 240.0] + [0.0] * 12)
    pts = np.array([[0.1, -0.2, 1.0], [0.0, 0.0, 2.0], [1.0, 0.5, 0.5]])
    uv = fisheye624_project(pts, p)
    r = np.linalg.norm(pts[:, :2] / pts[:, 2:], axis=1)
    theta = np.arctan(r)
    expect = np.c_[320 + 300 * theta * pts[:, 0] / pts[:, 2] / np.maximum(r, 1e-12),
                   240 + 300 * theta * pts[:, 1] / pts[:, 2] / np.maximum(r, 1e-12)]
    expect[1] = [320, 240]
    np.testing.assert_allclose(uv, expect, atol=1e-9)


def test_16_param_form_equals_15_with_equal_focals():
    p16 = np.r_[PARAMS[0], PARAMS[0], PARAMS[1:]]
    pts = np.random.default_rng(0).normal(size=(20, 3)) + [0, 0, 3]
    np.testing.assert_allclose(fisheye624_project(pts, p16), fisheye624_project(pts, PARAMS))


def test_undistorted_image_puts_points_where_the_pinhole_projects_them():
    """Dots drawn at fisheye projections of 3D points land, after undistortion, at their pinhole projections."""
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-0.6, 0.6, (40, 2)), np.ones(40)] * rng.uniform(0.5, 2.0, (40, 1))
    img = np.zeros((1408, 1408), np.uint8)
    for u, v in fisheye624_project(pts, PARAMS):
        cv2.circle(img, (int(round(u)), int(round(v))), 4, 255, -1)
    out, K = undistort(img, PARAMS)
    assert K[0, 0] == pytest.approx(605.343) and K[0, 2] == pytest.approx(703.5)
    uv = pts[:, :2] / pts[:, 2:] * K[0, 0] + K[0, 2]
    for u, v in uv:
        patch = out[int(v) - 6 : int(v) + 7, int(u) - 6 : int(u) + 7].astype(float)
        ys, xs = np.mgrid[-6:7, -6:7]
        cu, cv_ = (patch * xs).sum() / patch.sum() + int(u), (patch * ys).sum() / patch.sum() + int(v)
        assert abs(cu - u) < 1.0 and abs(cv_ - v) < 1.0


def test_scaled_parameters_match_a_resized_image():
    pts = np.random.default_rng(2).normal(size=(10, 3)) * [0.3, 0.3, 0.1] + [0, 0, 1]
    full = fisheye624_project(pts, PARAMS)
    small = fisheye624_project(pts, scale_params(PARAMS, 448 / 1408))
    np.testing.assert_allclose((full + 0.5) * 448 / 1408 - 0.5, small, atol=1e-9)
    mx, my = undistort_maps(PARAMS, (8, 6), 100.0, (3.5, 2.5))
    assert mx.shape == (6, 8) and mx.dtype == np.float32
