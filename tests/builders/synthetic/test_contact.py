"""The synthetic world's contact: moved objects neither pass through other bodies nor sink into the table."""

from __future__ import annotations

from itertools import product
from types import SimpleNamespace

import numpy as np
import pytest
from egotraj_builders.synthetic import contact
from scipy.spatial import ConvexHull

from egotraj_data.geometry import rotvec_to_matrix, se3


def _cube(name: str, side: float = 0.1) -> contact.Solid:
    """A cube of ``side`` metres standing on its frame's origin (z from 0 to ``side``)."""
    h = side / 2
    V = np.array([(x, y, z) for x, y, z in product((-h, h), (-h, h), (0.0, side))])
    return contact.Solid.of(SimpleNamespace(name=name, vertices=V, triangles=ConvexHull(V).simplices))


def _at(x: float, frames: int = 1) -> np.ndarray:
    return np.tile(se3(np.eye(3), np.array([x, 0.0, 0.0])), (frames, 1, 1))


def test_a_point_s_depth_inside_a_hull_is_its_distance_to_the_nearest_face():
    cube = _cube("c")
    d = cube.depth(np.array([[0.0, 0.0, 0.05], [0.04, 0.0, 0.05], [0.2, 0.0, 0.05]]))
    np.testing.assert_allclose(d[:2], [0.05, 0.01], atol=1e-9)
    assert d[2] < 0  # outside


def test_the_surface_points_lie_on_the_faces_about_a_centimetre_apart():
    cube = _cube("c")
    assert len(cube.points) > 8 * 25  # a grid on each face, not only the corners
    assert np.abs(cube.depth(cube.points)).max() < 1e-9  # all on the surface


def test_penetration_is_how_far_one_body_reaches_into_another_and_zero_when_apart():
    a, b = _cube("a"), _cube("b")  # face to face 1 cm deep: no corner of either is inside the other
    into = np.concatenate([_at(-0.2), _at(0.0, 2)])  # a moves from well apart to 1 cm into b
    assert contact.penetration(a, into, [(b, _at(0.09, 3))]) == pytest.approx(0.01, abs=1e-9)
    assert contact.penetration(a, into, [(b, _at(0.12, 3))]) <= 0
    # a corner of the other body inside this one counts too: b turned 45 degrees about z, its corner 2 cm in
    turned = se3(rotvec_to_matrix(np.array([0.0, 0.0, np.pi / 4])), np.array([0.05 + 0.05 * np.sqrt(2) - 0.02, 0, 0]))
    assert contact.penetration(a, into, [(b, np.stack([turned] * 3))]) == pytest.approx(0.02, abs=1e-9)


def test_overlap_at_one_pose_is_the_depth_either_way_and_negative_apart():
    a, b = _cube("a"), _cube("b")
    assert contact.overlap(a, _at(0.0)[0], b, _at(0.09)[0]) == pytest.approx(0.01, abs=1e-9)
    assert contact.overlap(a, _at(0.0)[0], b, _at(0.12)[0]) < 0


def test_bodies_placed_touching_may_stay_so_but_not_go_deeper():
    a, b = _cube("a"), _cube("b")
    assert contact.penetration(a, _at(0.0, 3), [(b, _at(0.09, 3))]) == pytest.approx(0.0, abs=1e-9)
    deeper = np.concatenate([_at(0.0), _at(0.01)])  # 1 cm in at the start, then 2 cm
    assert contact.penetration(a, deeper, [(b, _at(0.09, 2))]) == pytest.approx(0.01, abs=1e-9)


def test_a_pose_sunk_into_the_table_is_lifted_and_one_above_it_is_left_bit_for_bit():
    cube = _cube("c")
    tilted = se3(rotvec_to_matrix(np.array([np.pi / 4, 0.0, 0.0])), np.zeros(3))  # an edge 3.5 cm below z = 0
    resting = _at(0.1)[0]
    out = contact.above_table(np.stack([tilted, resting]), cube.points)
    lowest = (np.einsum("ij,vj->vi", out[0, :3, :3], cube.points) + out[0, :3, 3])[:, 2].min()
    assert lowest == pytest.approx(0.0, abs=1e-12)
    assert np.array_equal(out[0, :3, :3], tilted[:3, :3])  # lifted, not turned
    assert np.array_equal(out[1], resting)


def test_a_motion_that_sank_an_object_into_another_now_stops_short_of_it():
    pytest.importorskip("open3d", reason="install egotraj[build]")
    from egotraj_builders.synthetic.world import TakeConfig, sample_take

    # clip seed 97 moved a sphere 3.6 cm into another, and seed 54 pulled an object 2.6 cm into one: every draw
    # of seed 54's pull hit it, so the pull is cut short
    for seed in (97, 54):
        take = sample_take(seed, TakeConfig(actions=1))
        act = take.actions[0]
        fps = take.config.fps
        frames = np.arange(int(np.ceil(act.start_s * fps)), min(take.n_frames, int(act.end_s * fps) + 2))
        body = take.body(act.body)
        others = contact.obstacles(take.bodies, body.name, frames, take.poses)
        assert contact.penetration(contact.Solid.of(body), take.poses[body.name][frames], others) <= \
            contact.TOLERANCE_M, seed
