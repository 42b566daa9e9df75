"""The held-out scene family: what :class:`~egotraj_builders.synthetic.world.TakeConfig` ``scene="heldout"`` changes.

No method choice of this project is made on these scenes (``benchmarks/extraction_accuracy.py --protocol
heldout`` reports them apart, on seeds disjoint from the tuning seeds). Against the tuning family they have
another room (size, wall and table textures), other clutter (jars and boxes, more of them, also at the sides),
another object mix (rotationally symmetric objects, cans, bottles and bowls, half the time, and turned about
their axis more often), tables that tilt by 3 to 10 degrees, and objects resting on a riser 4 to 12 cm above
the table rather than on it.

World: metres, z up before the tilt; the tilt turns the table and everything on it, not the room or the camera.
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.synthetic.render import Body, Texture
from egotraj_builders.synthetic.shapes import RIGID_CATEGORIES, _box, _cyl
from scipy.spatial.transform import Rotation

from egotraj_data.geometry import rotation_about

#: categories whose shape is a surface of revolution about their local z (a sphere: about every axis)
SYMMETRIC = ("cylinder", "bottle", "bowl", "sphere", "lid", "pot")
SCENES = ("tuning", "heldout")
RISER_ID = 8  # static bodies use ids 1-9; objects start at 10


def static_bodies(rng: np.random.Generator) -> list[Body]:
    """Room, table and clutter of a held-out scene (ids 1 to 7)."""
    w, d = rng.uniform(3.2, 5.0, 2)
    room = _box(w, d, rng.uniform(2.4, 3.0), centre=(rng.uniform(-0.3, 0.3), rng.uniform(0.3, 0.7), -0.76))
    room.triangles = type(room.triangles)(np.asarray(room.triangles)[:, ::-1])
    tw, td = rng.uniform(1.0, 1.6), rng.uniform(0.75, 1.0)
    table = _box(tw, td, 0.04, centre=(0, 0.15, -0.04))
    out = [Body.from_mesh("room", 1, room, Texture.random(rng, (1, 12)), meta={"static": True}),
           Body.from_mesh("table", 2, table, Texture.random(rng, (4, 60)), meta={"static": True})]
    for k in range(int(rng.integers(3, 6))):  # jars and boxes, at the back and the sides
        side = rng.random() < 0.4
        c = ((rng.choice([-1, 1]) * rng.uniform(0.35, 0.5), rng.uniform(0.0, 0.45), 0.0) if side
             else (rng.uniform(-0.45, 0.45), rng.uniform(0.38, 0.55), 0.0))
        if rng.random() < 0.5:
            mesh = _cyl(rng.uniform(0.03, 0.07), rng.uniform(0.06, 0.25), res=24).translate(c)
        else:
            mesh = _box(rng.uniform(0.06, 0.25), rng.uniform(0.06, 0.15), rng.uniform(0.03, 0.25), centre=c)
        out.append(Body.from_mesh(f"clutter{k}", 3 + k, mesh, Texture.random(rng, (8, 60)), meta={"static": True}))
    return out


def category(rng: np.random.Generator) -> str:
    """A manipulated object's category: a symmetric one half the time."""
    if rng.random() < 0.5:
        return str(rng.choice(SYMMETRIC[:3]))
    return str(rng.choice(RIGID_CATEGORIES))


def riser(rng: np.random.Generator, xy: np.ndarray, dims) -> tuple[Body, float] | None:
    """Four times in ten a box under the object at ``xy`` (its top the object's new base height), else None."""
    if rng.random() >= 0.4:
        return None
    h = rng.uniform(0.04, 0.12)
    w, d = dims[0] + rng.uniform(0.02, 0.06), dims[1] + rng.uniform(0.02, 0.06)
    mesh = _box(w, d, h, centre=(xy[0], xy[1], 0.0))
    return Body.from_mesh("riser", RISER_ID, mesh, Texture.random(rng, (10, 50)), meta={"static": True}), h


def prefer_rotate(rng: np.random.Generator, category_name: str, verb: str, allowed: tuple[str, ...]) -> str:
    """``verb``, or half the time "rotate" (a turn about up, the symmetry axis) for a symmetric object."""
    if category_name in SYMMETRIC and "rotate" in allowed and rng.random() < 0.5:
        return "rotate"
    return verb


def tilt(rng: np.random.Generator, poses: dict[str, np.ndarray]) -> np.ndarray:
    """Tilt the table and what is on it (every body but the room) in place; returns the (4, 4) tilt applied."""
    a = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(a), np.sin(a), 0.0])
    pivot = np.array([0.0, 0.15, 0.0])
    R = Rotation.from_rotvec(np.radians(rng.uniform(3, 10)) * axis).as_matrix()
    T = rotation_about(R, pivot)
    for name in poses:
        if name != "room":
            poses[name] = T @ poses[name]
    return T
