"""The refinement's growing model of the object (``stages/refinement.py``)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.stages.clouds import make_cloud
from egotraj_builders.stages.refinement import GrowingModel

from egotraj_data import geometry as G

K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])
CENTRE = np.array([0.0, 0.0, 0.6])


def face(axis: int, value: float, n: int = 25) -> np.ndarray:
    """(n², 3) points of the face of a 6 cm cube at CENTRE (cube coordinates ``axis`` = ``value``)."""
    u = np.linspace(-0.03, 0.03, n)
    a, b = np.meshgrid(u, u)
    cols = [a.ravel(), b.ravel()]
    cols.insert(axis, np.full(a.size, value))
    return np.stack(cols, 1) + CENTRE


def model_of(points: np.ndarray) -> GrowingModel:
    """The model of frame 0's ``points``, with frame 0's view of the whole cube: its mask and its nearest depth."""
    colours = np.full((len(points), 3), 0.2)
    cloud = make_cloud(points, colours, voxel=0.003, normal_radius=0.03)
    cube = np.concatenate([face(a, s, 80) for a in range(3) for s in (-0.03, 0.03)])
    uv = np.round(G.project(cube, K)).astype(int)
    depth0 = np.full((240, 320), np.inf)
    np.minimum.at(depth0, (uv[:, 1], uv[:, 0]), cube[:, 2])
    mask0 = np.isfinite(depth0)
    return GrowingModel(np.asarray(cloud.points), np.asarray(cloud.colors), cloud, 0.003, 0.03, mask0,
                        np.where(mask0, depth0, np.nan), K)


def turned(deg: float) -> np.ndarray:
    """The motion turning the cube by ``deg`` about its vertical axis (OpenCV: y), about its centre."""
    R = G.rotvec_to_matrix(np.array([0.0, np.radians(deg), 0.0]))
    return G.se3(R, CENTRE - R @ CENTRE)


def test_the_model_takes_the_faces_a_turn_shows_and_leaves_the_table_and_hand_out():
    """Frame 0 sees the top and the front; turned by 40°, the side shows: it joins the model, the rest does not."""
    model = model_of(np.concatenate([face(1, -0.03), face(2, -0.03)]))  # top (-y) and front (towards the camera)
    n0 = len(model.points)
    M = turned(40.0)
    side = G.transform_points(M, face(0, 0.03))
    table = np.stack(np.meshgrid(np.linspace(0.05, 0.12, 15), [0.03], np.linspace(0.55, 0.65, 15)), -1).reshape(-1, 3)
    hand = CENTRE + np.array([0.0, -0.07, 0.0]) + np.random.default_rng(0).normal(0, 0.005, (100, 3))
    rgb = np.full((240, 320, 3), 200, np.uint8)
    model.grow(M, 0.95, np.concatenate([side, table, hand]), rgb, np.eye(4))
    added = model.points[n0:]
    assert len(added) > 0.2 * len(side)  # the side where it meets the faces modelled, in frame 0's coordinates
    assert np.abs(added[:, 0] - 0.03).max() < 1e-6 and np.abs(added - CENTRE).max() <= 0.03 + 1e-6
    assert np.allclose(model.colors[n0:], 200 / 255)
    assert len(model.cloud.points) > 0 and np.allclose(model.reference, M)


@pytest.mark.parametrize("deg, fitness", [(20.0, 0.95), (40.0, 0.8)])
def test_the_model_grows_only_after_a_turn_and_from_a_tight_fit(deg, fitness):
    model = model_of(np.concatenate([face(1, -0.03), face(2, -0.03)]))
    n0, M = len(model.points), turned(deg)
    model.grow(M, fitness, G.transform_points(M, face(0, 0.03)), np.zeros((240, 320, 3), np.uint8), np.eye(4))
    assert len(model.points) == n0 and np.allclose(model.reference, np.eye(4))
