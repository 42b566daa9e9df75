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


def test_rectified_depth_is_the_depth_of_the_pixels_own_ray():
    """A synthetic take's fisheye depth rectified, against the same scene rendered through the clip's pinhole."""
    from egotraj_builders.readers.aria import Rectifier
    from egotraj_builders.synthetic import aria_device as aria
    from egotraj_builders.synthetic.render import Renderer
    from egotraj_builders.synthetic.world import TakeConfig, sample_take

    size = 448  # the benchmarks' raw takes
    take = sample_take(3, TakeConfig(width=size, height=size, supersample=1))
    sensor = aria.sensor_poses(take.camera)[0]
    fish = take.render(0, Renderer(np.eye(3), size, size, ss=1, fisheye=aria.rgb_params(size)), sensor).depth
    rect = Rectifier(aria.rgb_params(size), (size, size), upright=True)
    frame = take.render(0, Renderer(rect.K, size, size, ss=1), sensor @ rect.camera_from_sensor())
    fish, pin = np.where(fish > 0, fish, np.nan), np.where(frame.depth > 0, frame.depth, np.nan)
    nearest, smooth = rect.mask(fish), rect.depth(fish)
    # inside a surface: the pinhole pixel and its 8 neighbours see one body
    ids = np.lib.stride_tricks.sliding_window_view(np.pad(frame.instance.astype(int), 1, constant_values=-1), (3, 3))
    inner = np.all(ids == frame.instance[..., None, None], axis=(2, 3)) & np.isfinite(pin)
    assert inner.mean() > 0.5
    err_nearest, err_smooth = np.abs(nearest - pin)[inner], np.abs(smooth - pin)[inner]
    assert np.median(err_nearest) > 1e-3  # metres: the nearest fisheye pixel's ray is another one
    assert np.median(err_smooth) < 0.05 * np.median(err_nearest)
    assert np.percentile(err_smooth, 90) < 0.1 * np.percentile(err_nearest, 90)
    # never a blend of two surfaces: within 2 % of the nearest pixel's depth everywhere, outlines included
    both = np.isfinite(nearest)
    assert np.all(np.isfinite(smooth) == both)
    assert np.all(np.abs(smooth - nearest)[both] <= 0.02 * nearest[both] + 1e-6)
