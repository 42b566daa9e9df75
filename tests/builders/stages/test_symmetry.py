"""Rotational symmetry from a first-frame cloud: cans and bowls pass about their axis, boxes do not."""

import numpy as np
import pytest

pytest.importorskip("open3d")

from egotraj_builders.config import CurationConfig
from egotraj_builders.stages.symmetry import Symmetry, lying_flat, normal_lines, rotational_symmetry
from scipy.spatial.transform import Rotation

CONTACT_M = CurationConfig().plane_contact_m  # what the pipeline passes


def _visible(points: np.ndarray, normals: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Points of a closed surface that face ``eye`` (a camera at ``eye``)."""
    return points[np.einsum("ij,ij->i", normals, eye - points) > 0]


def _cylinder(r=0.035, h=0.1, n=4000, rng=None):
    rng = rng or np.random.default_rng(0)
    a, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, h, n)
    side = np.stack([r * np.cos(a), r * np.sin(a), z], 1)
    rr, b = r * np.sqrt(rng.random(n // 2)), rng.uniform(0, 2 * np.pi, n // 2)
    top = np.stack([rr * np.cos(b), rr * np.sin(b), np.full(n // 2, h)], 1)
    nrm = np.concatenate([side * [1, 1, 0] / r, np.tile([0, 0, 1.0], (n // 2, 1))])
    return np.concatenate([side, top]), nrm


def _box(w=0.08, d=0.06, h=0.1, n=6000, rng=None):
    rng = rng or np.random.default_rng(0)
    p = rng.uniform([-w / 2, -d / 2, 0], [w / 2, d / 2, h], (n, 3))
    face = rng.integers(0, 5, n)
    nrm = np.zeros((n, 3))
    for f, (ax, val, s) in enumerate([(0, -w / 2, -1), (0, w / 2, 1), (1, -d / 2, -1), (1, d / 2, 1), (2, h, 1)]):
        p[face == f, ax] = val
        nrm[face == f, ax] = s
    return p, nrm


def _view(points, normals, R, t):
    """Into a camera looking at the object from above and in front (OpenCV axes)."""
    return points @ R.T + t, normals @ R.T


def _camera(tilt_deg=50.0):
    a = np.radians(tilt_deg)  # the camera looks down at the table by `a`
    R = np.array([[1, 0, 0], [0, -np.sin(a), -np.cos(a)], [0, np.cos(a), -np.sin(a)]])
    return R, np.array([0.0, 0.02, 0.45])


def _seen_from_above(shape):
    """(points, normals) of ``shape`` (a closed surface) that the camera of :func:`_camera` sees, in its frame."""
    R, t = _camera()
    p, n = shape
    keep = np.einsum("ij,ij->i", n, -R.T @ t - p) > 0
    return _view(p[keep], n[keep], R, t)


def test_a_can_seen_from_above_is_axis_symmetric_about_its_axis():
    R, t = _camera()
    eye = -R.T @ t  # camera centre in object coordinates
    p, n = _cylinder()
    keep = np.einsum("ij,ij->i", n, eye - p) > 0
    pts, _ = _view(p[keep], n[keep], R, t)
    pts += np.random.default_rng(1).normal(0, 3e-4, pts.shape)
    s = rotational_symmetry(pts, normal=R @ [0, 0, 1.0])
    assert s.quality == "axis_symmetric"
    assert np.degrees(np.arccos(abs(s.axis @ (R @ [0, 0, 1.0])))) < 3
    # also found without the plane's normal (from the normals the side's points share)
    assert rotational_symmetry(pts).quality == "axis_symmetric"


def test_a_box_is_not_symmetric():
    R, _ = _camera()
    p, n = _box()
    pts, _ = _seen_from_above((p, n))
    assert rotational_symmetry(pts, normal=R @ [0, 0, 1.0]).quality == "ok"


def test_a_sphere_is_spherical_and_tiny_clouds_are_not_judged():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(6000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = d * 0.04 + [0, 0, 0.45]
    pts = pts[d[:, 2] < 0]  # the half facing the camera at the origin
    s = rotational_symmetry(pts)
    assert s.quality == "spherical"
    np.testing.assert_allclose(s.point, [0, 0, 0.45], atol=2e-3)
    assert rotational_symmetry(pts[:50]).quality == "ok"
    with pytest.raises(ValueError, match="must be one of"):
        Symmetry("unknown", np.zeros(3), 0.0)


def test_normal_lines_meet_a_cylinders_axis_not_a_boxs():
    p, n = _cylinder()
    res, arc, centre = normal_lines(p, n, np.array([0, 0, 1.0]))
    assert res < 1e-6 and arc > 350
    np.testing.assert_allclose(centre[:2], 0, atol=1e-9)  # on the axis
    p, n = _box()
    res, _, _ = normal_lines(p, n, np.array([0, 0, 1.0]))
    assert res > 0.2


def _ring(arc_deg=360.0, r=0.03, n=400, rng=None):
    """A short band of a cylinder about z, over ``arc_deg`` of its turn, with its outward normals."""
    rng = rng or np.random.default_rng(3)
    a = rng.uniform(0, np.radians(arc_deg), n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, 0.01, n)], 1), np.stack([np.cos(a), np.sin(a),
                                                                                            np.zeros(n)], 1)


def test_a_flat_bar_across_a_ring_fails_the_spread_test_a_ring_sector_passes():
    z = np.array([0, 0, 1.0])
    rng = np.random.default_rng(4)
    ring, ring_n = _ring()
    bar = np.stack([rng.uniform(-0.035, 0.035, 3000), rng.uniform(-0.003, 0.003, 3000), np.full(3000, 0.01)], 1)
    p, n = np.concatenate([ring, bar]), np.concatenate([ring_n, np.tile(z, (3000, 1))])
    assert normal_lines(p, n, z, min_spread=None)[0] < 1e-6  # the cap test lets a bar inside the ring through
    assert normal_lines(p, n, z)[0] == float("inf")  # seen along the axis it is a line; the ring turns all round
    for arc in (120.0, 200.0):  # a can the hand half hides: a sector is as round as its arc
        assert normal_lines(*_ring(arc), z)[0] < 1e-6
    flying = np.tile([0.3, 0.0, 0.005], (12, 1))  # 3 % of the points far off (the cap test allows 5 %)
    p, n = np.concatenate([ring, flying]), np.concatenate([ring_n, np.tile(z, (12, 1))])
    assert normal_lines(p, n, z)[0] < 1e-6  # left out of the spread, which they would stretch into a line


def test_the_plane_normal_is_preferred_within_its_margin_and_only_there():
    R, _ = _camera()
    pts, _ = _seen_from_above(_cylinder())
    pts += np.random.default_rng(2).normal(0, 3e-4, pts.shape)
    up = R @ [0, 0, 1.0]

    def plane_normal(tilt_deg):  # a support plane's normal, ``tilt_deg`` off the can's axis
        return R @ Rotation.from_euler("x", tilt_deg, degrees=True).apply([0, 0, 1.0])

    near = plane_normal(5.0)
    free = rotational_symmetry(pts, normal=near, prefer_normal=0.0)
    assert np.degrees(np.arccos(abs(free.axis @ near))) > 5  # a candidate 10 degrees from the plane's normal fits best
    assert np.isclose(abs(rotational_symmetry(pts, normal=near).axis @ near), 1.0, atol=1e-9)  # within the margin
    far = plane_normal(25.0)  # a can not standing on that plane: its own axis, not the plane's normal
    s = rotational_symmetry(pts, normal=far)
    assert np.degrees(np.arccos(abs(s.axis @ up))) < 6 and np.degrees(np.arccos(abs(s.axis @ far))) > 15


def _bend(points: np.ndarray, amount: float) -> np.ndarray:
    """Points moved along their rays by a smooth scale field over the image, as a monocular estimate errs."""
    u, v = points[:, 0] / points[:, 2], points[:, 1] / points[:, 2]
    return points * (1 + amount * np.sin(u / 0.04) * np.cos(v / 0.05))[:, None]


def test_a_rougher_depth_widens_the_limit_for_a_bent_can_not_for_a_bent_box():
    R, t = _camera()
    p, n = _cylinder()
    can, _ = _view(*[a[np.einsum("ij,ij->i", n, -R.T @ t - p) > 0] for a in (p, n)], R, t)
    box, _ = _seen_from_above(_box())
    axis = R @ [0, 0, 1.0]
    bent_can, bent_box = _bend(can, 0.02), _bend(box, 0.02)
    assert rotational_symmetry(bent_can, normal=axis).quality == "ok"  # the bend pushes it past 0.08
    assert rotational_symmetry(bent_can, normal=axis, roughness=0.03).quality == "axis_symmetric"
    assert rotational_symmetry(bent_box, normal=axis, roughness=0.03).quality == "ok"
    assert rotational_symmetry(can, normal=axis, roughness=0.2).quality == "axis_symmetric"  # never "spherical"
    # a table no rougher than the reference's, or none measured, leaves the limit as it was
    for rough in (0.005, float("nan"), None):
        assert rotational_symmetry(bent_can, normal=axis, roughness=rough).quality == "ok"


@pytest.mark.parametrize("rough", [0.03, float("nan")])
def test_the_mark_allows_for_a_rough_depth_and_the_motion_takes_the_tight_test(rough):
    import egotraj_builders.pipeline as pipeline

    R, t = _camera()
    p, n = _cylinder()
    can, _ = _view(*[a[np.einsum("ij,ij->i", n, -R.T @ t - p) > 0] for a in (p, n)], R, t)
    plane = (R @ [0, 0, 1.0], 0.4)
    mark, shape = pipeline._symmetry(plane, rough, _bend(can, 0.02), CONTACT_M)
    assert mark.quality == ("axis_symmetric" if rough == rough else "ok") and shape.quality == "ok"
    mark, shape = pipeline._symmetry(None, float("nan"), can, CONTACT_M)  # no table: no roughness, one test
    assert mark is shape and mark.quality == "axis_symmetric"
    # the lead-in's fused cloud (here the can unbent) decides the mark; the motion keeps frame 0's own test
    mark, shape = pipeline._symmetry(None, float("nan"), _bend(can, 0.02), CONTACT_M, rest=can)
    assert mark.quality == "axis_symmetric" and shape.quality == "ok"


def test_an_object_lying_flat_is_symmetric_only_about_the_tables_normal():
    """A spoon lying on the table marked about an axis 20° off the normal is taken as not symmetric (diagnosis 1125)."""
    up = np.array([0.0, -0.8, -0.6])
    tilted = Symmetry("axis_symmetric", np.array([0.0, -0.6, -0.8]), 0.05)  # 16° off the normal
    upright = Symmetry("axis_symmetric", -up, 0.05)  # a plate lying flat: the axis is the normal (either sign)
    assert lying_flat(tilted, 0.48, up).quality == "ok"
    assert lying_flat(tilted, 0.10, up) is tilted  # standing on the table: the test's own verdict holds
    assert lying_flat(upright, 0.9, up) is upright
    sphere = Symmetry("spherical", np.zeros(3), 0.01, np.zeros(3))
    assert lying_flat(sphere, 0.9, up) is sphere
