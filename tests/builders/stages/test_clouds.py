"""Point-cloud helpers: flying pixels at silhouettes."""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.clouds import off_surface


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
