"""Object meshes built from Open3D primitives, each in its own local frame (metres).

Local frame convention: z up, origin at the centre of the object's base, so an object resting on the
table has its origin on the table plane. ``centre_height`` is the height of the rotation pivot used by
flips and tilts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Category:
    """An object category: how to build it, what it is called, and which verbs apply to it."""

    name: str
    names: tuple[str, ...]
    verbs: tuple[str, ...]
    rigid: bool = True


RIGID_VERBS = ("pick up", "lift", "move", "push", "pull", "rotate", "flip", "shake", "hand over")
CATEGORIES: dict[str, Category] = {
    "box": Category("box", ("box", "carton", "package"), RIGID_VERBS),
    "cylinder": Category("cylinder", ("can", "jar", "container"), (*RIGID_VERBS, "pour")),
    "sphere": Category("sphere", ("ball", "orange", "apple"), ("pick up", "lift", "move", "push", "pull",
                                                                "shake", "hand over")),
    "mug": Category("mug", ("mug", "cup"), (*RIGID_VERBS, "pour")),
    "bottle": Category("bottle", ("bottle", "flask"), (*RIGID_VERBS, "pour")),
    "knife": Category("knife", ("knife",), ("pick up", "lift", "move", "rotate", "push", "pull", "hand over")),
    "spoon": Category("spoon", ("spoon", "ladle"), ("pick up", "lift", "move", "stir", "rotate")),
    "bowl": Category("bowl", ("bowl",), ("pick up", "lift", "move", "push", "pull", "rotate", "hand over")),
    "pot": Category("pot", ("pot",), ("open",)),
    "towel": Category("towel", ("towel", "cloth"), ("fold",), rigid=False),
}
RIGID_CATEGORIES = tuple(k for k, c in CATEGORIES.items() if c.rigid and k != "pot")


def _o3d():
    import open3d as o3d

    return o3d


def _lathe(profile: np.ndarray, segments: int = 32):
    """Surface of revolution about z from a (K, 2) profile of (radius, height)."""
    o3d = _o3d()
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    verts = np.array([[r * np.cos(a), r * np.sin(a), z] for r, z in profile for a in ang])
    tris = []
    for i in range(len(profile) - 1):
        for j in range(segments):
            a, b = i * segments + j, i * segments + (j + 1) % segments
            c, d = a + segments, b + segments
            tris += [[a, b, d], [a, d, c]]
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts), o3d.utility.Vector3iVector(np.array(tris)))
    return m


def _box(w, d, h, centre=(0.0, 0.0, 0.0)):
    m = _o3d().geometry.TriangleMesh.create_box(w, d, h)
    m.translate(np.array(centre) - [w / 2, d / 2, 0])
    return m


def _cyl(r, h, z0=0.0, res=32):
    m = _o3d().geometry.TriangleMesh.create_cylinder(r, h, resolution=res, split=1)
    m.translate([0, 0, z0 + h / 2])
    return m


def _utensil(category: str, s: float):
    """A mug, knife or spoon scaled by ``s``: ``(mesh, (w, d, h))``, metres."""
    if category == "mug":
        r, h = s * 0.04, s * 0.095
        body = _lathe(np.array([[0.0, 0.0], [r, 0.0], [r, h], [r * 0.9, h], [r * 0.9, 0.01], [0.0, 0.01]]))
        handle = _o3d().geometry.TriangleMesh.create_torus(h * 0.3, 0.008 * s, 24, 10)
        handle.rotate(handle.get_rotation_matrix_from_xyz((np.pi / 2, 0, 0)), center=(0, 0, 0))
        handle.translate([r + h * 0.18, 0, h * 0.5])
        return body + handle, (2 * r + h * 0.5, 2 * r, h)
    if category == "knife":
        L = s * 0.2
        blade = _box(0.62 * L, 0.022, 0.004, centre=(0.19 * L, 0, 0.004))
        handle = _box(0.38 * L, 0.025, 0.018, centre=(-0.31 * L, 0, 0.0))
        return blade + handle, (L, 0.025, 0.018)
    if category == "spoon":
        L = s * 0.18
        bowl = _o3d().geometry.TriangleMesh.create_sphere(0.02, resolution=14)
        bowl.scale(1.0, center=(0, 0, 0))
        verts = np.asarray(bowl.vertices) * [1.6, 1.0, 0.35]
        bowl.vertices = _o3d().utility.Vector3dVector(verts + [0.35 * L, 0, 0.008])
        handle = _box(0.7 * L, 0.012, 0.005, centre=(-0.12 * L, 0, 0.004))
        return bowl + handle, (L, 0.04, 0.015)
    raise KeyError(category)


def build_mesh(category: str, rng: np.random.Generator):
    """Return ``(mesh, size)`` for a category with randomised dimensions; ``size`` = (w, d, h) in metres."""
    s = rng.uniform(0.85, 1.15)
    if category == "box":
        w, d, h = s * rng.uniform(0.06, 0.12), s * rng.uniform(0.05, 0.10), s * rng.uniform(0.04, 0.12)
        return _box(w, d, h), (w, d, h)
    if category == "cylinder":
        r, h = s * rng.uniform(0.03, 0.045), s * rng.uniform(0.07, 0.13)
        return _cyl(r, h), (2 * r, 2 * r, h)
    if category == "sphere":
        r = s * rng.uniform(0.03, 0.045)
        m = _o3d().geometry.TriangleMesh.create_sphere(r, resolution=20)
        m.translate([0, 0, r])
        return m, (2 * r, 2 * r, 2 * r)
    if category in ("mug", "knife", "spoon"):
        return _utensil(category, s)
    if category == "bottle":
        r, h = s * 0.035, s * 0.22
        prof = np.array([[0.0, 0.0], [r, 0.0], [r, 0.6 * h], [0.4 * r, 0.8 * h], [0.4 * r, h], [0.0, h]])
        return _lathe(prof), (2 * r, 2 * r, h)
    if category == "bowl":
        r, h = s * 0.07, s * 0.06
        prof = np.array([[0.0, 0.0], [0.6 * r, 0.0], [0.9 * r, 0.4 * h], [r, h], [0.92 * r, h],
                         [0.82 * r, 0.4 * h], [0.5 * r, 0.008], [0.0, 0.008]])
        return _lathe(prof), (2 * r, 2 * r, h)
    if category == "pot":
        r, h = s * 0.08, s * 0.1
        prof = np.array([[0.0, 0.0], [r, 0.0], [r, h], [0.93 * r, h], [0.93 * r, 0.01], [0.0, 0.01]])
        return _lathe(prof), (2 * r, 2 * r, h)
    if category == "lid":
        r = s * 0.083
        lid = _cyl(r, 0.01, res=32) + _cyl(0.015, 0.02, z0=0.01, res=12)
        return lid, (2 * r, 2 * r, 0.03)
    if category == "towel":
        return towel_mesh(0.3 * s, 0.0), (0.3 * s, 0.3 * s, 0.004)
    raise KeyError(f"unknown category {category!r}; known: {sorted(CATEGORIES)}")


def towel_mesh(size: float, fold: float, n: int = 16):
    """A square cloth of side ``size`` lying at z=0, folded by ``fold`` in [0, 1] along its y axis.

    The half with x > 0 turns about the line x = 0 by ``fold * 175`` degrees, lifted slightly so the
    halves never touch: a non-rigid motion no single rigid transform explains.
    """
    o3d = _o3d()
    xs = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    Z = np.zeros_like(X) + 0.002
    ang = np.radians(175.0) * fold
    right = X > 0
    Xr, Zr = X * np.cos(ang), X * np.sin(ang) + 0.004 * fold
    X = np.where(right, Xr, X)
    Z = np.where(right, Z + Zr, Z)
    verts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, i * n + j + 1, (i + 1) * n + j + 1
            tris += [[a, b, d], [a, d, c], [a, d, b], [a, c, d]]  # both faces visible
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts), o3d.utility.Vector3iVector(np.array(tris)))
