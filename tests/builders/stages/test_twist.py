"""The turn of a can about its own axis, from the pixels of two rendered frames."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("open3d")

from egotraj_builders.stages.photometric_plane import blurred_frames, grey_frame, grey_levels
from egotraj_builders.stages.symmetry import Symmetry
from egotraj_builders.stages.twist import (
    depth_residual,
    occlusion_margin,
    photometric_cost,
    pose_by_photometry,
    revolved_surface,
    turn,
    twist_by_photometry,
)
from egotraj_builders.synthetic.render import Body, Renderer, Texture
from egotraj_builders.synthetic.shapes import _box, _cyl
from scipy.spatial.transform import Rotation

from egotraj_data.geometry import backproject_depth, se3

K = np.array([[220.0, 0, 80], [0, 220.0, 60], [0, 0, 1]])
AXIS, BASE = np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.05, 0.45])  # upright can, first-frame camera


def _frames(turn_deg: float, hand: bool | str, shift=(0.0, 0.0, 0.0), texture: Texture | None = None, mesh=None):
    """Frames 0 and 1 (rgb, depth) of a textured can turned by ``turn_deg`` about its axis between them.

    ``shift``: metres the can moves too (first-frame camera coordinates). ``hand``: a finger in front of the can,
    or ``"on"`` the can: 8 mm thick, its front 1.5-2.7 % nearer the camera than the surface behind it.
    ``texture``, ``mesh``: the can's, instead of a random texture and a cylinder.
    """
    rng = np.random.default_rng(4)
    tex = Texture.random(rng, (10, 25))
    mesh = _cyl(0.035, 0.10, res=48) if mesh is None else mesh
    can = Body.from_mesh("can", 1, mesh, tex if texture is None else texture)
    wall = Body.from_mesh("wall", 2, _box(2.0, 2.0, 0.01), Texture.random(rng, (3, 6)))
    T0 = se3(Rotation.from_euler("x", 90, degrees=True).as_matrix(), BASE)  # body z up the image
    T1 = se3(np.eye(3), shift) @ T0 @ se3(Rotation.from_euler("z", turn_deg, degrees=True).as_matrix(), np.zeros(3))
    r = Renderer(K, 160, 120, ss=1)
    on = Body.from_mesh("finger", 3, _box(0.015, 0.06, 0.008), Texture.random(rng, (30, 40))) if hand == "on" else None
    out = []
    for i, T in enumerate((T0, T1)):
        items = [(can, T), (wall, se3(Rotation.from_euler("x", 90, degrees=True).as_matrix(), [-1, 1, 1.2]))]
        if hand == "on":  # on the can's front (z 0.415 on its centre line), moving across it faster than its surface
            items.append((on, se3(np.eye(3), [0.012 * i, 0.05, 0.409])))
        elif hand:  # a "finger" in front of the can that moves with it, faster than its surface
            finger = Body.from_mesh("finger", 3, _box(0.015, 0.015, 0.06), Texture.random(rng, (30, 40)))
            items.append((finger, se3(np.eye(3), [0.01 + 0.012 * i, -0.03, 0.40])))
        f = r.render(items, np.eye(4))
        out.append((f.rgb, np.where(f.depth > 0, f.depth, np.nan), f.instance == 1))
    return out, T1 @ np.linalg.inv(T0)


@pytest.mark.parametrize("hand", [False, True])
def test_the_turn_comes_from_the_pixels_of_the_whole_revolved_surface(hand):
    (f0, f1), truth = _frames(6.0, hand)
    pts, valid = backproject_depth(np.nan_to_num(f0[1]), K)
    cloud = pts[valid & f0[2]]
    sym = Symmetry("axis_symmetric", AXIS, 0.0, BASE)
    X, n = revolved_surface(cloud, sym)
    r = np.linalg.norm((X - BASE) - np.outer((X - BASE) @ AXIS, AXIS), axis=1)
    assert len(X) > 1000 and np.allclose(r, 0.035, atol=0.002)  # the back of the can too, at its radius
    grey, poses, depth = (grey_frame(f0[0]), grey_frame(f1[0])), (np.eye(4), np.eye(4)), (f0[1], f1[1])
    out = twist_by_photometry(np.eye(4), np.eye(4), (X, n), grey, K, poses, sym, depth)
    err = np.degrees(Rotation.from_matrix(out[:3, :3] @ truth[:3, :3].T).magnitude())
    assert err < 0.3, err  # 0.6 with the finger when the depth is not used to see it
    # already right: left alone; and no turn without the pixels to show one
    assert np.allclose(twist_by_photometry(truth, np.eye(4), (X, n), grey, K, poses, sym, depth), truth, atol=1e-3)
    same = (grey[0], grey[0])
    assert np.array_equal(twist_by_photometry(np.eye(4), np.eye(4), (X, n), same, K, poses, sym), np.eye(4))


def test_a_finger_on_the_object_is_hidden_by_a_margin_as_fine_as_the_depth():
    """A finger 2-3 % in front of the surface it lies on passes a fixed 3 % margin and pulls the turn with it."""
    (f0, f1), truth = _frames(6.0, "on")
    pts, valid = backproject_depth(np.nan_to_num(f0[1]), K)
    sym = Symmetry("axis_symmetric", AXIS, 0.0, BASE)
    X, n = revolved_surface(pts[valid & f0[2]], sym)
    args = ((X, n), (grey_frame(f0[0]), grey_frame(f1[0])), K, (np.eye(4), np.eye(4)), sym, (f0[1], f1[1]))

    def err(occlusion):
        out = twist_by_photometry(np.eye(4), np.eye(4), *args, occlusion)
        return np.degrees(Rotation.from_matrix(out[:3, :3] @ truth[:3, :3].T).magnitude())

    exact = occlusion_margin(0.0)  # exact depth: its floor, 0.5 %
    assert exact == 0.005 and err(exact) < 1.0 < 2.5 < err(0.03), (err(exact), err(0.03))
    assert occlusion_margin(0.01) == 0.03 and occlusion_margin(float("nan")) == occlusion_margin(None) == 0.03


def test_turn_is_about_the_axis_where_the_motion_puts_it():
    sym = Symmetry("axis_symmetric", AXIS, 0.0, BASE)
    M = se3(Rotation.from_euler("z", 30, degrees=True).as_matrix(), [0.1, 0.0, 0.05])
    T = turn(M, sym, np.radians(20))
    p = M[:3, :3] @ BASE + M[:3, 3]
    assert np.allclose(T[:3, :3] @ BASE + T[:3, 3], p)  # the axis point stays
    assert np.isclose(np.degrees(Rotation.from_matrix(T[:3, :3] @ M[:3, :3].T).magnitude()), 20)


def test_the_whole_pose_comes_from_the_pixels_and_the_range_from_the_given_motion():
    (f0, f1), truth = _frames(5.0, False, shift=(0.004, -0.002, 0.0))
    pts, valid = backproject_depth(np.nan_to_num(f0[1]), K)
    sym = Symmetry("axis_symmetric", AXIS, 0.0, BASE)
    surface = revolved_surface(pts[valid & f0[2]], sym)
    g0, g1 = (blurred_frames(grey_levels(f[0])[None], 1.0) for f in (f0, f1))
    refs = [(np.eye(4), g0[0][0], np.eye(4), f0[1])]
    frame = tuple(a[0] for a in g1)
    out = pose_by_photometry([np.eye(4)], refs, surface, frame, K, np.eye(4), f1[1])
    err = np.degrees(Rotation.from_matrix(out[:3, :3] @ truth[:3, :3].T).magnitude())
    centre = surface[0].mean(0)
    moved = np.linalg.norm(out[:3, :3] @ centre + out[:3, 3] - (truth[:3, :3] @ centre + truth[:3, 3]))
    # from 5 degrees and 4.5 mm off; what is left is a turn about the axis traded for a sideways shift (nearly
    # the same image at 160 x 120), which is why the motion stage keeps the refinement's position
    assert err < 1.5 and moved < 0.001, (err, moved)
    assert photometric_cost(truth, refs, surface, frame, K, np.eye(4), f1[1]) < 0.2 * photometric_cost(
        np.eye(4), refs, surface, frame, K, np.eye(4), f1[1])
    # the distance along the ray to the object is the one given, the bearing the pixels'
    far = se3(np.eye(3), 0.01 * centre / np.linalg.norm(centre)) @ truth
    kept = pose_by_photometry([np.eye(4)], refs, surface, frame, K, np.eye(4), f1[1], range_from=far)
    c_kept, c_far = kept[:3, :3] @ centre + kept[:3, 3], far[:3, :3] @ centre + far[:3, 3]
    assert abs(np.linalg.norm(c_kept) - np.linalg.norm(c_far)) < 0.001
    # a correction beyond max_deg is refused: the best start comes back ...
    args = ([np.eye(4)], refs, surface, frame, K, np.eye(4), f1[1])
    assert np.array_equal(pose_by_photometry(*args, max_deg=1.0), np.eye(4))
    # ... and the unbounded fit still says how far the pixels would move it (what curation compares)
    bounded, free = pose_by_photometry(*args, max_deg=1.0, unbounded=True)
    assert np.array_equal(bounded, np.eye(4)) and np.allclose(free, out)
    # where no point of the surface is usable (the camera looks away), the pixels say nothing: no fit
    away = se3(Rotation.from_euler("y", 180, degrees=True).as_matrix(), np.zeros(3))
    kept, free = pose_by_photometry([away], *args[1:], unbounded=True)
    assert kept is away and free is None


def _prism(sides: int | None, step_m: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals of an upright can (``sides`` None) or a regular prism, 0.035 m across."""
    h = np.arange(-0.05, 0.05, step_m)
    phi = np.radians(np.arange(0.0, 360.0, 1.0))
    if sides is None:
        radial = np.stack([np.cos(phi), np.zeros_like(phi), np.sin(phi)], 1)
        P, N = 0.035 * radial, radial
    else:  # each side's points at the apothem, its normal the side's
        k = np.floor(phi / (2 * np.pi / sides))
        mid = (k + 0.5) * 2 * np.pi / sides
        N = np.stack([np.cos(mid), np.zeros_like(mid), np.sin(mid)], 1)
        P = 0.035 * np.cos(np.pi / sides) * N + 0.035 * np.sin(np.pi / sides) * np.tan(phi - mid)[:, None] * \
            np.stack([-np.sin(mid), np.zeros_like(mid), np.cos(mid)], 1) / np.tan(np.pi / sides)
    X = (P[None] + h[:, None, None] * np.array([0.0, 1.0, 0.0])).reshape(-1, 3) + BASE
    return X, np.broadcast_to(N, (len(h),) + N.shape).reshape(-1, 3)


@pytest.mark.parametrize("sides", [None, 4])
def test_depth_residual_sees_a_turn_only_where_the_shape_shows_it(sides):
    from scipy.spatial import cKDTree

    X, N = _prism(sides)
    seen = (N * -X).sum(1) > 0.3 * np.linalg.norm(X, axis=1)  # what the camera at the origin sees of it
    truth = se3(np.eye(3), [0.01, 0.0, 0.005])
    Z, Nz = _prism(sides, 0.0017)  # frame t's depth, sampled elsewhere: the side facing the camera
    Z = Z @ truth[:3, :3].T + truth[:3, 3]
    target = cKDTree(Z[(Nz * -Z).sum(1) > 0.0])
    sym = Symmetry("axis_symmetric", AXIS, 0.0, BASE)
    base = depth_residual(truth, X[seen], N[seen], target, np.eye(4), 0.01)
    turned = depth_residual(turn(truth, sym, np.radians(25.0)), X[seen], N[seen], target, np.eye(4), 0.01)
    swing = se3(Rotation.from_euler("x", 10, degrees=True).as_matrix(), np.zeros(3))
    swung = depth_residual(truth @ se3(np.eye(3), BASE) @ swing @ se3(np.eye(3), -BASE), X[seen], N[seen],
                           target, np.eye(4), 0.01)
    assert 0 < base < 0.0015 and swung > 3 * base, (base, swung)
    if sides is None:
        assert turned < 1.1 * base, (base, turned)  # a turn about a true axis: the depth cannot tell
    else:
        assert turned > 1.35 * base, (base, turned)  # TrackedMotion's twist_depth_ratio refuses it


def test_pose_disagreement_leaves_out_the_turn_about_a_symmetry_axis():
    from egotraj_builders.stages.twist import pose_disagreement_deg

    about_y = Rotation.from_euler("y", 30, degrees=True).as_matrix()
    tilt_x = Rotation.from_euler("x", 4, degrees=True).as_matrix()
    A, B = se3(np.eye(3), np.zeros(3)), se3(tilt_x @ about_y, np.zeros(3))
    assert pose_disagreement_deg(A, B) == pytest.approx(np.degrees(Rotation.from_matrix(B[:3, :3]).magnitude()))
    can = Symmetry("axis_symmetric", np.array([0.0, 1.0, 0.0]), 0.0)
    assert pose_disagreement_deg(A, B, can) == pytest.approx(4.0)  # only where the axis points
    assert pose_disagreement_deg(A, se3(about_y, np.zeros(3)), can) == pytest.approx(0.0, abs=1e-6)
    assert np.isnan(pose_disagreement_deg(A, None, can))  # no fit (the pixels showed nothing): not an agreement


def _mug(step_m: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_prism`'s can with a handle in view: a plate of points at its right side, facing the camera."""
    X, N = _prism(None, step_m)
    u, v = np.meshgrid(np.arange(0.04, 0.065, step_m), np.arange(-0.03, 0.03, step_m))
    H = np.stack([u.ravel(), v.ravel(), np.full(u.size, -0.012)], 1) + BASE
    return np.r_[X, H], np.r_[N, np.tile([0.0, 0.0, -1.0], (len(H), 1))]


@pytest.mark.parametrize("handle", [False, True])
def test_turn_pin_says_whether_the_depth_holds_a_turn_about_the_axis(handle):
    """A can turned about its axis stays where the depth is; a mug's handle in view does not: TrackedMotion's
    ``pin_m`` takes such a step as one that refutes the symmetry mark."""
    from egotraj_builders.stages.turn_seen import turn_pin
    from scipy.spatial import cKDTree

    X, N = _mug() if handle else _prism(None)
    seen = (N * -X).sum(1) > 0.3 * np.linalg.norm(X, axis=1)
    truth = se3(np.eye(3), [0.01, 0.0, 0.005])
    Z, Nz = _mug(0.0017) if handle else _prism(None, 0.0017)
    Z = Z @ truth[:3, :3].T + truth[:3, 3]
    target = cKDTree(Z[(Nz * -Z).sum(1) > 0.0])
    sym = Symmetry("axis_symmetric", AXIS, 0.0, BASE)
    pixel = 0.45 / K[0, 0]  # metres between pixels at the can
    pin = turn_pin(lambda M: depth_residual(M, X[seen], N[seen], target, np.eye(4), 0.01), truth, sym, pixel)
    assert (pin > 0.4) if handle else (pin < 0.1), pin  # pixels


RINGS = Texture(np.array([0.2, 0.3, 0.7]), np.array([0.8, 0.7, 0.2]),  # every wave along the can's own axis (body z)
                2 * np.pi * np.outer([20.0, 33.0, 27.0, 41.0], [0.0, 0.0, 1.0]), np.array([0.0, 1.0, 2.0, 3.0]))


def _least_seen(texture, mesh=None, depth: bool = True):
    """:func:`least_seen_turn` at the true motion of :func:`_frames`' object turned by 3°, and that motion."""
    from egotraj_builders.stages.clouds import facing_normals, make_cloud
    from egotraj_builders.stages.turn_seen import least_seen_turn
    from scipy.spatial import cKDTree

    (f0, f1), truth = _frames(3.0, False, texture=texture, mesh=mesh)
    pts, valid = backproject_depth(np.nan_to_num(f0[1]), K)
    cloud = make_cloud(pts[valid & f0[2]], voxel=0.003, normal_radius=0.03)
    X, n = facing_normals(cloud, np.zeros(3))  # as the motion stage has them
    g0, g1 = (blurred_frames(grey_levels(f[0])[None], 1.0) for f in (f0, f1))
    args = ([(np.eye(4), g0[0][0], np.eye(4), f0[1])], (X, n), tuple(a[0] for a in g1), K, np.eye(4), f1[1])
    pts1, valid1 = backproject_depth(np.nan_to_num(f1[1]), K)
    shape = (X, n, cKDTree(pts1[valid1 & f1[2]]), 0.01) if depth else None
    return least_seen_turn(truth, *args, shape=shape), truth, args


def test_the_least_seen_turn_is_the_one_neither_texture_nor_shape_shows():
    """A can ringed by stripes about its axis shows a turn about that axis only in its facets' shading, and its
    shape hardly; a random texture shows it. A box's shape holds that turn where its rings do not."""
    from egotraj_builders.stages.turn_seen import least_seen_turn

    textured = _least_seen(None)[0]
    rings, truth, args = _least_seen(RINGS)
    assert rings.sd_deg > 2.5 * textured.sd_deg, (rings, textured)  # 0.16 against 0.06 degrees
    assert abs(rings.axis @ truth[:3, :3] @ AXIS) > 0.99, rings  # about the can's axis, where the truth puts it at t
    assert rings.sd_deg > 0.8 * _least_seen(RINGS, depth=False)[0].sd_deg  # the depth adds little there (0.19)
    box = _box(0.05, 0.05, 0.10)
    alone, held = _least_seen(RINGS, box, depth=False)[0], _least_seen(RINGS, box)[0]
    assert held.sd_deg < 0.5 * alone.sd_deg, (alone, held)  # a box's turn about its rings' axis: 0.33 -> 0.13
    away = se3(Rotation.from_euler("y", 180, degrees=True).as_matrix(), np.zeros(3))
    assert np.isnan(least_seen_turn(away, *args).sd_deg)  # the camera sees none of it
