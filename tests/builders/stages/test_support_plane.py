"""Support-plane depth calibration: a known affine scale error on a table is undone near the object,
frames whose object does not stand on the plane are left alone, and a scene without a plane is unchanged."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")
pytest.importorskip("cv2", reason="install egotraj[build]")

from egotraj_builders.stages.support_plane import calibrate_to_plane, fit_affine_ratio

from egotraj_data.geometry import intrinsics_matrix, se3

H = W = 160
K = intrinsics_matrix(112.0, 112.0, 79.5, 79.5)


def table_depth(pose: np.ndarray, normal=(0.0, -0.8, -0.6), d: float = -0.45) -> np.ndarray:
    """Exact depth (H, W) of the plane n·X = d (first-frame coordinates) seen from camera ``pose`` (T_first_from_t)."""
    n0 = np.asarray(normal) / np.linalg.norm(normal)
    R, c = pose[:3, :3], pose[:3, 3]
    n_t, d_t = R.T @ n0, d - n0 @ c
    v, u = np.mgrid[0:H, 0:W].astype(float)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    z = d_t / (rays @ n_t)
    return np.where(z > 0, z, 0.0)


def object_mask(cu: int, cv: int, r: int = 12) -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W]
    return (u - cu) ** 2 + (v - cv) ** 2 <= r**2


def field(a: float, b: float, c: float) -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W].astype(float)
    return a + b * (u / W - 0.5) + c * (v / H - 0.5)


def test_affine_ratio_fit_is_robust_to_outliers(rng):
    uv = rng.uniform(0, W, (2000, 2))
    truth = np.array([1.02, -0.03, 0.015])
    ratio = truth[0] + truth[1] * (uv[:, 0] / W - 0.5) + truth[2] * (uv[:, 1] / H - 0.5) + rng.normal(0, 1e-3, 2000)
    ratio[:300] += rng.uniform(0.05, 0.3, 300)  # 15 % of the pixels are something else
    np.testing.assert_allclose(fit_affine_ratio(uv, ratio, (H, W)), truth, atol=2e-3)


def test_a_tilted_scale_error_on_the_table_is_undone_near_the_object(rng):
    poses = np.stack([se3(np.eye(3), np.zeros(3)), se3(np.eye(3), np.array([0.02, 0.0, 0.01]))])
    exact = np.stack([table_depth(p) for p in poses])
    moving = np.stack([object_mask(70, 95), object_mask(90, 90)])
    # frame 0: a smooth, mostly global scale error (the plane fit over the whole table absorbs it);
    # frame 1: 2 % off and tilted by 4 %/image, which the object would inherit
    errors = np.stack([field(1.0, 0.0, 0.0), field(1.02, 0.04, -0.03)])
    noisy = (exact / errors * (1 + rng.normal(0, 0.002, exact.shape))).astype(np.float32)
    out, cal = calibrate_to_plane(noisy, K, poses, moving)
    assert cal.plane is not None and cal.applied.all()
    near = ~moving[1] & object_mask(90, 90, 30)
    before = np.abs(noisy[1][near] / exact[1][near] - 1).mean()
    after = np.abs(out[1][near] / exact[1][near] - 1).mean()
    assert before > 0.005 and after < 0.2 * before
    assert np.abs(cal.coeffs[1] - [1.02, 0.04, -0.03]).max() < 0.01, cal.coeffs[1]


def test_frames_whose_object_is_not_on_the_plane_are_left_alone(rng):
    poses = np.stack([se3(np.eye(3), np.zeros(3))] * 2)
    exact = np.stack([table_depth(p) for p in poses])
    moving = np.stack([object_mask(70, 95), object_mask(80, 80)])
    noisy = exact.astype(np.float32).copy()
    # frame 1: the object sits on a pot (non-planar surroundings 8 cm above the table)
    pot = object_mask(80, 80, 40) & ~moving[1]
    noisy[1][pot] *= 0.85
    out, cal = calibrate_to_plane(noisy, K, poses, moving)
    assert cal.applied[0] and not cal.applied[1]
    np.testing.assert_array_equal(out[1], noisy[1])


def test_no_plane_leaves_the_depth_unchanged(rng):
    poses = np.stack([se3(np.eye(3), np.zeros(3))] * 2)
    clutter = rng.uniform(0.4, 2.0, (2, H, W)).astype(np.float32)  # no surface at all
    moving = np.stack([object_mask(70, 95)] * 2)
    out, cal = calibrate_to_plane(clutter, K, poses, moving)
    assert cal.plane is None and not cal.applied.any()
    np.testing.assert_array_equal(out, clutter)


def test_the_first_frames_scale_is_kept_and_the_others_brought_to_it(rng):
    poses = np.stack([se3(np.eye(3), np.zeros(3)), se3(np.eye(3), np.array([0.01, 0.0, 0.0]))])
    exact = np.stack([table_depth(p) for p in poses])
    moving = np.stack([object_mask(70, 95), object_mask(80, 95)])
    # the object's neighbourhood is 3 % too far in frame 0 only (a local error the whole-table plane fit
    # averages away), frame 1 is exact
    local = np.where(object_mask(70, 95, 45), 1.03, 1.0)
    noisy = np.stack([exact[0] * local, exact[1]]).astype(np.float32)
    out, cal = calibrate_to_plane(noisy, K, poses, moving)
    assert cal.applied.all()
    ring = object_mask(70, 95, 30) & ~moving[0]
    np.testing.assert_allclose(out[0][ring] / exact[0][ring], 1.03, atol=3e-3)  # frame 0 keeps its scale
    ring1 = object_mask(80, 95, 30) & ~moving[1]
    np.testing.assert_allclose(np.median(out[1][ring1] / exact[1][ring1]), 1.03, atol=5e-3)  # frame 1 follows
    out2, _ = calibrate_to_plane(noisy, K, poses, moving, scale="plane")
    # without it frame 0 is pulled most of the way to the plane (the bump biases the whole-table fit a little)
    assert abs(np.median(out2[0][ring] / exact[0][ring]) - 1) < 0.012


def textured_table(poses: np.ndarray, normal=(0.0, -0.8, -0.6), d: float = -0.45) -> tuple[np.ndarray, np.ndarray]:
    """Exact depth (T, H, W) and grey images (T, H, W) of a plane with a smooth texture fixed on it."""
    n0 = np.asarray(normal) / np.linalg.norm(normal)
    v, u = np.mgrid[0:H, 0:W].astype(float)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    depth, images = [], []
    for p in poses:
        R, c = p[:3, :3], p[:3, 3]
        z = (d - n0 @ c) / (rays @ (R.T @ n0))
        X = (rays * z[..., None]) @ R.T + c  # first-frame coordinates of what each pixel sees
        tex = sum(np.sin(k * X[..., 0] * 40 + 1.3 * k) * np.cos(k * X[..., 1] * 55 - 0.7 * k) / k for k in (1, 2, 3))
        depth.append(np.where(z > 0, z, 0.0))
        images.append((128 + 60 * tex).astype(np.float32))
    return np.stack(depth), np.stack(images)


def walk(steps: int, trans: np.ndarray) -> np.ndarray:
    """Poses of a camera translating along ``trans`` (metres over the walk) while turning slightly."""
    from egotraj_data.geometry import rpy_to_matrix

    return np.stack([se3(rpy_to_matrix(np.radians([0.5, -0.8, 0.3]) * s), np.asarray(trans) * s)
                     for s in np.linspace(0, 1, steps)])


def test_the_plane_distance_is_measured_from_images_and_metric_poses():
    from egotraj_builders.stages.photometric_plane import photometric_plane
    from egotraj_builders.stages.support_plane import support_plane

    poses = walk(9, [0.03, -0.01, 0.01])
    exact, images = textured_table(poses)
    images = images * (1 + 0.03 * np.arange(9))[:, None, None] - 2.0 * np.arange(9)[:, None, None]  # exposure
    moving = np.zeros(exact.shape, bool)
    moving[:, 85:105, 60:80] = True
    wrong = (exact * 1.03).astype(np.float32)  # the depth is 3 % too far everywhere
    plane = support_plane(wrong[0], K, moving[0])
    metric, report = photometric_plane(images, K, poses, plane, wrong, moving, frame_step=1, min_pixels=500)
    assert metric is not None, report
    n, d = metric
    truth = np.array([0.0, -0.8, -0.6])
    assert abs(abs(d) - 0.45) < 0.45 * 0.002, d  # the wrong depth said 0.4635
    assert np.degrees(np.arccos(min(1.0, abs(n @ truth)))) < 0.2
    assert abs(report["change"] + 0.03 / 1.03) < 0.003 and report["rel_sd"] < 0.005


def test_under_per_pixel_depth_noise_the_plane_band_widens_with_the_measured_roughness(rng):
    from egotraj_builders.stages.photometric_plane import photometric_plane
    from egotraj_builders.stages.support_plane import plane_roughness, support_plane

    poses = walk(9, [0.03, -0.01, 0.01])
    exact, images = textured_table(poses)
    moving = np.zeros(exact.shape, bool)
    moving[:, 85:105, 60:80] = True
    noisy = (exact * 1.03 * (1 + 0.03 * rng.standard_normal(exact.shape))).astype(np.float32)  # 3 % per pixel
    plane = support_plane(noisy[0], K, moving[0])
    rough = plane_roughness(noisy[0], K, plane, moving[0])
    assert 0.02 < rough < 0.04, rough
    kw = dict(frame_step=1, min_pixels=500, depth_roughness=rough)
    narrow, report = photometric_plane(images, K, poses, plane, noisy, moving, noise_band=None, **kw)
    assert narrow is None and report["pixels"] == 0 and report["band"] == 0.02  # eroded away: too few pixels
    metric, report = photometric_plane(images, K, poses, plane, noisy, moving, **kw)
    assert metric is not None and report["band"] == pytest.approx(3 * rough), report
    assert abs(abs(metric[1]) - 0.45) < 0.45 * 0.003, metric[1]  # the noisy depth's own plane is 3 % too far
    smooth = (exact * 1.03).astype(np.float32)  # enough pixels in the narrow band: it stays, whatever the roughness
    _, report = photometric_plane(images, K, poses, support_plane(smooth[0], K, moving[0]), smooth, moving, **kw)
    assert report["band"] == 0.02 and report["pixels"] >= 500


def test_without_translation_the_plane_distance_is_not_observable():
    from egotraj_builders.stages.photometric_plane import photometric_plane
    from egotraj_builders.stages.support_plane import support_plane

    poses = walk(6, [0.0, 0.0, 0.0])  # the head only turns
    exact, images = textured_table(poses)
    moving = np.stack([object_mask(70, 95)] * len(poses))
    plane = support_plane(exact[0], K, moving[0])
    metric, report = photometric_plane(images, K, poses, plane, exact.astype(np.float32), moving, frame_step=1,
                                       min_pixels=500)
    assert metric is None and not report["rel_sd"] <= 0.005


def test_photometric_scale_makes_the_depth_metric_near_the_object():
    poses = walk(9, [0.03, -0.01, 0.01])
    exact, images = textured_table(poses)
    moving = np.stack([object_mask(70 + 2 * t, 95) for t in range(len(poses))])
    noisy = (exact * 1.03).astype(np.float32)
    first, cal_first = calibrate_to_plane(noisy, K, poses, moving)  # poses not known to be metric
    metric, cal = calibrate_to_plane(noisy, K, poses, moving, images=images, metric_poses=True,
                                     photometric={"frame_step": 1, "min_pixels": 500})
    assert cal_first.scale == "first" and cal.scale == "photometric" and cal.applied.all()
    near = object_mask(80, 95, 30) & ~moving[5]
    np.testing.assert_allclose(np.median(first[5][near] / exact[5][near]), 1.03, atol=3e-3)
    np.testing.assert_allclose(np.median(metric[5][near] / exact[5][near]), 1.0, atol=3e-3)


@pytest.mark.parametrize("error", [1.03, 0.88, 1.15])
def test_the_objects_own_scale_is_measured_while_it_rests_in_the_lead_in(error):
    from egotraj_builders.stages.object_scale import object_scale

    poses = walk(7, [0.02, -0.01, 0.01])  # frame 0: the first action frame; 1..6: the lead-in
    exact, images = textured_table(poses)
    images = images * (1 + 0.02 * np.arange(7))[:, None, None]  # exposure
    mask = object_mask(80, 95, 25)
    depth0 = np.where(mask, exact[0] * error, exact[0]).astype(np.float32)  # wrong on the object only
    s, report = object_scale(images, K, poses, depth0, mask)
    assert s is not None and report["reason"] == "", report  # 12-15 %: refused until stop 27 (|s - 1| > 6 %)
    assert abs(report["scale"] * error - 1) < 1e-3 and report["rel_sd"] < 1e-3 and report["frames"] == 6
    assert abs(s * error - 1) < 2e-3 and report["weight"] > 0.95  # weighed against the table's 0 %: kept nearly whole


@pytest.mark.parametrize("case", ["head_turns_only", "one_frame", "tiny_object"])
def test_the_objects_scale_is_refused_where_the_lead_in_cannot_show_it(case):
    from egotraj_builders.stages.object_scale import object_scale

    poses = walk(6, [0.0, 0.0, 0.0] if case == "head_turns_only" else [0.02, -0.01, 0.01])
    exact, images = textured_table(poses)
    mask = object_mask(80, 95, 4 if case == "tiny_object" else 25)
    n = 2 if case == "one_frame" else 6
    s, report = object_scale(images[:n], K, poses[:n], exact[0].astype(np.float32), mask)
    reason = {"head_turns_only": "camera moves", "one_frame": "lead-in frame", "tiny_object": "object pixels"}[case]
    assert s is None and reason in report["reason"], report


def test_the_objects_scale_is_refused_or_outweighed_where_its_halves_disagree():
    """A depth error that differs within the object (one half 4 % far): no single factor makes it metric."""
    from egotraj_builders.stages.object_scale import object_scale

    poses = walk(7, [0.02, -0.01, 0.01])
    exact, images = textured_table(poses)
    mask = object_mask(80, 95, 25)
    right = np.mgrid[0:H, 0:W][1] >= 80  # the mask's centre column
    depth0 = np.where(mask & right, exact[0] * 1.04, exact[0]).astype(np.float32)
    hard = {"prior_sd": None}  # the tests refuse, as until stop 44
    blind, report = object_scale(images, K, poses, depth0, mask, split_halves=False, **hard)
    assert blind is not None and report["rel_sd"] < 0.004 and 0.005 < 1 - blind < 0.035, report  # taken at its word
    s, report = object_scale(images, K, poses, depth0, mask, **hard)
    assert s is None and "halves disagree" in report["reason"] and report["split_sd"] > 0.01, report
    split = report["split_sd"]
    s, report = object_scale(images, K, poses, depth0, mask)  # weighed: the table, read exactly, outweighs it
    assert report["weight"] < 0.1 and abs(s - 1) < 0.002 and report["measured_sd"] >= split, report
    rough, _ = object_scale(images, K, poses, depth0, mask, depth_roughness=2 * split, **hard)
    assert rough == pytest.approx(blind, abs=1e-3)  # a depth that bends the table by more: its error may differ
    # over the object as much (and the occlusion test's margin widens with it)
    s, report = object_scale(images, K, poses, depth0, mask, depth_roughness=2 * split)
    assert report["weight"] > 0.7 and abs(s - 1) > 0.7 * abs(rough - 1), report  # and weighs the fit the more
    for opts in (hard, {}):
        unknown, report = object_scale(images, K, poses, depth0, mask, depth_roughness=np.inf, **opts)
        assert unknown == blind and np.isnan(report["weight"])  # no support plane calibrated the depth: its error
        # there is unknown, and larger
    s, report = object_scale(images, K, poses, exact[0].astype(np.float32), mask)
    assert s is not None and report["split_sd"] < 0.004, report  # one error over the whole object: the halves agree


def test_where_the_object_hides_part_of_itself_in_a_lead_in_frame_its_pixels_are_left_out(rng):
    """A near face (0.5 m) beside a far one (0.7 m); the head moves 3 cm sideways: the near face slides over the far."""
    from egotraj_builders.stages.object_scale import self_hidden

    depth0 = np.zeros((H, W), np.float32)
    depth0[60:100, 60:80], depth0[60:100, 80:100] = 0.5, 0.7
    pix = np.nonzero(depth0 > 0)
    inv = np.stack([np.eye(4), se3(np.eye(3), np.array([0.03, 0.0, 0.0]))])  # T_t_from_first
    hidden = self_hidden(depth0, pix, K, inv, (H, W))
    assert not hidden[0].any()
    v, u = np.nonzero(hidden[1])
    # the near face's edge moves 112 * 0.03 / 0.5 = 6.7 px, the far face 4.8 px: it covers 1.9 px of it
    assert 40 <= len(u) <= 160 and u.min() >= 84 and u.max() <= 87 and set(v) == set(range(60, 100)), (u, v)
    flat = np.where(depth0 > 0, 0.5, 0).astype(np.float32)
    assert not self_hidden(flat, pix, K, inv, (H, W)).any()  # a surface facing the camera hides nothing of itself
    noisy = (flat * (1 + rng.uniform(-0.03, 0.03, flat.shape))).astype(np.float32)  # up to 6 % between neighbours
    assert self_hidden(noisy, pix, K, inv, (H, W)).any()  # at a 5 % margin the bumps hide one another ...
    assert not self_hidden(noisy, pix, K, inv, (H, W), margin=0.09).any()  # ... at three times the noise, none


def test_the_objects_scale_is_applied_on_it_and_fades_with_the_distance():
    from egotraj_builders.stages.object_scale import correction_field

    mask = object_mask(80, 80, 10)
    f = correction_field(mask, 0.98, spread=1.0)
    np.testing.assert_allclose(f[mask], 0.98, atol=1e-6)
    assert abs(f[80, 100] - (1 - 0.02 * np.exp(-0.5))) < 2e-3  # 10 px (one radius) outside it
    assert abs(f[80, 150] - 1) < 1e-6 and np.all((f >= 0.98 - 1e-6) & (f <= 1 + 1e-6))
    np.testing.assert_allclose(correction_field(mask, 0.98, spread=None), 0.98)


def test_by_default_the_objects_scale_reaches_as_far_as_a_push_or_a_lift_takes_it():
    from egotraj_builders.stages.calibrate import SupportPlaneCalibration
    from egotraj_builders.stages.object_scale import correction_field

    mask = object_mask(80, 80, 10)
    f = correction_field(mask, 0.98, SupportPlaneCalibration().object_scale_spread)
    assert 1 - f[80, 110] > 0.75 * 0.02  # 20 px (two radii) outside it: most of the factor is still there
    assert 1 - f[80, 159] < 0.1 * 0.02  # far away it has faded (the estimator's error there is unknown)


def test_plane_roughness_measures_how_far_the_depth_bends_the_table():
    from egotraj_builders.stages.support_plane import plane_roughness, support_plane

    exact = table_depth(np.eye(4))
    mask = object_mask(80, 95)
    plane = support_plane(exact, K, mask)
    v, u = np.mgrid[0:H, 0:W].astype(float)
    bumps = np.sin(u / 9.0) * np.cos(v / 11.0)  # a smooth scale field, a few bumps over the ring
    clutter = exact.copy()
    clutter[40:60, 100:130] *= 0.9  # a jar on the table, 4-5 cm tall, beside the object
    assert plane_roughness(exact, K, plane, mask) < 1e-6
    assert plane_roughness(clutter, K, plane, mask) < 1e-6  # not part of the table's bend
    crowded = exact.copy()  # a box 1-2 cm tall over 43 % of the ring: a plane through all of it is tilted
    crowded[:, :70] *= 0.97
    assert plane_roughness(crowded, K, plane, mask) < 1e-6  # (it was 1.1 % when the first fit took every point)
    r1, r3 = (plane_roughness(exact * (1 + a * bumps), K, plane, mask) for a in (0.01, 0.03))
    assert 0.003 < r1 < 0.012 and 2.5 < r3 / r1 < 3.5, (r1, r3)
    assert np.isnan(plane_roughness(exact, K, plane, np.ones_like(mask)))  # no table around the object
    facing = np.full((H, W), 0.5, np.float32)  # a table facing the camera, read exactly: every residual 0
    assert plane_roughness(facing, K, (np.array([0.0, 0.0, 1.0]), 0.5), mask) == 0.0


def shifted(image: np.ndarray, du: float, dv: float) -> np.ndarray:
    """``image`` with its content moved by (du, dv) pixels (bilinear): what a codec does to a frame."""
    import cv2

    return cv2.warpAffine(image, np.float32([[1, 0, du], [0, 1, dv]]), image.shape[::-1], flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def test_a_displaced_reference_frame_is_not_read_as_the_planes_distance():
    from egotraj_builders.stages.photometric_plane import photometric_plane
    from egotraj_builders.stages.support_plane import support_plane

    poses = walk(9, [0.03, -0.01, 0.01])
    exact, images = textured_table(poses)
    images[0] = shifted(images[0], 0.15, -0.1)  # frame 0 displaced by a fifth of a pixel: parallax to the fit
    moving = np.zeros(exact.shape, bool)
    moving[:, 85:105, 60:80] = True
    plane = support_plane(exact[0].astype(np.float32), K, moving[0])
    kw = dict(frame_step=1, min_pixels=500)
    blind, report = photometric_plane(images, K, poses, plane, exact.astype(np.float32), moving, max_disagreement=None,
                                      both_references=False, **kw)
    assert blind is not None and abs(report["change"]) > 0.03, report  # 3 % off with a tiny standard error
    metric, report = photometric_plane(images, K, poses, plane, exact.astype(np.float32), moving, **kw)
    assert metric is None and report["disagreement"] > 0.015, report
    images[0] = textured_table(poses[:1])[1][0]  # the same frames, frame 0 in place: the two references agree
    metric, report = photometric_plane(images, K, poses, plane, exact.astype(np.float32), moving, **kw)
    assert metric is not None and report["disagreement"] < 0.002, report


def test_the_plane_is_the_mean_of_both_references_whose_errors_are_independent():
    from egotraj_builders.stages.photometric_plane import photometric_plane
    from egotraj_builders.stages.support_plane import support_plane

    poses = walk(17, [0.03, -0.01, 0.01])
    exact, images = textured_table(poses)
    moving = np.zeros(exact.shape, bool)
    moving[:, 85:105, 60:80] = True
    plane = support_plane(exact[0].astype(np.float32), K, moving[0])
    rng, kw, depth = np.random.default_rng(0), dict(frame_step=4, min_pixels=500), exact.astype(np.float32)
    alone, both = [], []
    for _ in range(6):  # a codec displaces every frame a little, each its own way
        coded = np.stack([shifted(im, *rng.normal(0.0, 0.03, 2)) for im in images])
        alone.append(photometric_plane(coded, K, poses, plane, depth, moving, both_references=False, **kw)[1]["change"])
        _, report = photometric_plane(coded, K, poses, plane, depth, moving, **kw)
        assert report["references"] == 2, report
        both.append(report["change"])
    rms = [float(np.sqrt(np.mean(np.square(c)))) for c in (alone, both)]
    assert rms[1] < 0.8 * rms[0], rms  # 0.87 % -> 0.61 %: frame 0's displacement shifts only one of the two


def test_a_fit_whose_error_is_not_finite_is_refused_not_applied(monkeypatch):
    import egotraj_builders.stages.object_scale as os_

    poses = walk(7, [0.02, -0.01, 0.01])
    exact, images = textured_table(poses)
    mask = object_mask(80, 95, 25)
    monkeypatch.setattr(os_, "_fit_scale", lambda *a, **k: (1.02, float("nan"), 500))  # a singular normal matrix
    for opts in ({}, {"prior_sd": None}):
        s, report = os_.object_scale(images, K, poses, exact[0].astype(np.float32), mask, **opts)
        assert s is None and ("not finite" in report["reason"] or "standard error nan" in report["reason"]), report
        # not a NaN on every depth near the object, nor a fit of unknown error taken as sure


def test_a_scale_whose_shifted_fit_fails_is_refused_for_that_not_for_a_limit(monkeypatch):
    import egotraj_builders.stages.object_scale as os_

    poses = walk(7, [0.02, -0.01, 0.01])
    exact, images = textured_table(poses)
    mask = object_mask(80, 95, 25)
    fit = os_._fit_scale
    monkeypatch.setattr(os_, "_fit_scale", lambda *a, offset=False, **k: None if offset else fit(*a, **k))
    for opts in ({}, {"prior_sd": None}):  # weighed, the limit is not applied at all
        s, report = os_.object_scale(images, K, poses, exact[0].astype(np.float32), mask, **opts)
        assert s is None and "that fit failed" in report["reason"] and "apart" not in report["reason"], report


def test_a_displaced_first_frame_is_not_read_as_the_objects_scale():
    from egotraj_builders.stages.object_scale import object_scale

    poses = walk(7, [0.02, -0.01, 0.01])
    exact, images = textured_table(poses)
    mask = object_mask(80, 95, 25)
    depth0 = exact[0].astype(np.float32)
    s, report = object_scale(images, K, poses, depth0, mask)
    assert s is not None and abs(report["offset_scale"] / s - 1) < 1e-3, report  # nothing displaced: agreed
    images[0] = shifted(images[0], 0.3, 0.2)  # a codec's displacement, or an object that began to move
    blind, _ = object_scale(images, K, poses, depth0, mask, max_offset_change=None, split_halves=False)
    assert blind is not None and abs(blind - 1) > 0.02, blind  # taken for a 2 % scale error
    s, report = object_scale(images, K, poses, depth0, mask, prior_sd=None)
    assert s is None and "frame 0 may shift" in report["reason"], report
    assert abs(report["offset_scale"] - 1) < 0.005, report  # the shift, fitted, leaves the true scale
    s, report = object_scale(images, K, poses, depth0, mask)  # weighed: the change is the fit's error
    assert report["weight"] < 0.1 and abs(s - 1) < 0.002, report


def test_the_support_plane_is_one_the_object_can_rest_on_not_the_wall_behind_it():
    """A tall object on a table seen against a wall 2.5 m away: the ring around it holds more wall than table."""
    from egotraj_builders.stages.support_plane import support_plane

    normal, d = (0.0, -0.97, -0.24), -0.45  # a camera looking nearly level
    table = table_depth(se3(np.eye(3), np.zeros(3)), normal=normal, d=d)
    depth = np.where((table > 0) & (table < 2.5), table, 2.5).astype(np.float32)
    col = np.where(depth[:, 80] < 2.5, depth[:, 80], np.inf)
    contact, wall_ends = int(np.argmin(np.abs(col - 1.2))), int(np.argmax(np.isfinite(col)))
    mask = np.zeros((H, W), bool)
    mask[wall_ends - 45:contact + 1, 70:91] = True  # its front face, 1.2 m away, from the table up into the wall
    depth[mask] = depth[contact, 80]
    n, dist = support_plane(depth, K, mask, object0=mask, ring_px=40)
    unit = np.asarray(normal) / np.linalg.norm(normal)
    assert abs(abs(n @ unit) - 1) < 1e-3 and abs(abs(dist) - abs(d)) < 2e-3, (n, dist)
    assert support_plane(depth, K, mask, ring_px=40, tries=1) is None  # the ring's largest plane is the wall
