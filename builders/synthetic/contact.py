"""Contact in the synthetic world: a moved object neither sinks into the table nor passes through another body.

Before stop 45 the motion primitives ignored the scene: 3 of the 24 actions of the raw tuning takes 0-11 moved
an object through another (up to 3.3 cm deep), and 2 of 20 in the held-out takes 1220-1229; a pour or a shake
could sink an object 1-2 cm into the table. A real object cannot do either, and where ours did, the depth showed
the other body's surface where the object was: no method can follow that.

Now an action's motion is drawn again (:data:`TRIES` times at most) while it takes the object deeper than
:data:`TOLERANCE_M` into another rigid body. Where every draw does, the least penetrating one is cut short or
raised (:func:`alternatives`: a push that stops before the bottle, a hand-over that lifts the box over it), and
kept as it is where none of those clears either. Each pose is lifted where its lowest point would be below the
table top. A motion that touches nothing draws the same random numbers as before.

World: metres, z up, the table top at z = 0 (a held-out scene's tilt comes after and moves every body alike).
Bodies are taken as their convex hulls (a bowl's opening counts as solid).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import ConvexHull

from egotraj_data.geometry import se3_inverse, transform_points

TOLERANCE_M = 0.003  # penetration allowed: resting contact, a mesh's facets
TRIES = 20  # draws of an action's motion before the least penetrating one is changed
SHORTER = (0.8, 0.6, 0.4, 0.2)  # then the shares of its displacement and turn that the cut-short motion tries
HIGHER = (0.05, 0.1, 0.2)  # then metres added to its arc


@dataclass(frozen=True)
class Solid:
    """A rigid body's convex hull in its own frame (metres), and points on its surface.

    ``points`` (N, 3): the mesh's vertices and a grid on each triangle, :data:`SPACING_M` apart; ``planes``
    (P, 4): the hull's outward faces, a point ``x`` inside where ``planes[:, :3] @ x + planes[:, 3] <= 0`` for
    every plane; ``centre`` and ``radius`` bound the points, and ``box`` ((2, 3): lowest, highest corner) too.
    """

    name: str
    points: np.ndarray
    planes: np.ndarray
    centre: np.ndarray
    radius: float
    box: np.ndarray

    @classmethod
    def of(cls, body) -> Solid:
        """The hull of a :class:`~egotraj_builders.synthetic.render.Body`'s rest-frame mesh and points on it."""
        V = np.asarray(body.vertices, float)
        F = np.asarray(body.triangles, int).reshape(-1, 3)
        P = np.concatenate([V, _grids(V[F])])
        c = P.mean(0)
        planes = np.unique(np.round(ConvexHull(V).equations, 9), axis=0)
        return cls(body.name, P, planes, c, float(np.linalg.norm(P - c, axis=1).max()), np.stack([P.min(0), P.max(0)]))

    def depth(self, points: np.ndarray) -> np.ndarray:
        """(N,) metres: how deep each of ``points`` (N, 3; this body's frame) lies inside the hull; <= 0 outside.

        Points outside the points' bounding box are not tested against the planes (they are outside: -inf).
        """
        out = np.full(len(points), -np.inf)
        near = np.all((points >= self.box[0]) & (points <= self.box[1]), axis=1)
        out[near] = -(points[near] @ self.planes[:, :3].T + self.planes[:, 3]).max(1)
        return out


SPACING_M = 0.01  # the surface points' spacing: an overlap that no vertex and no such point enters is missed


def _grids(tris: np.ndarray) -> np.ndarray:
    """Points on triangles ``tris`` (T, 3, 3) on barycentric grids about :data:`SPACING_M` apart, corners left out."""
    longest = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max(1) if len(tris) else np.zeros(0)
    n_of = np.ceil(longest / SPACING_M).astype(int)
    out = [np.zeros((0, 3))]
    for n in np.unique(n_of[n_of >= 2]):
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = (i + j <= n) & ~(((i == 0) | (i == n)) & (j == 0)) & ~((i == 0) & (j == n))
        a, b = i[keep] / n, j[keep] / n  # (G,)
        t = tris[n_of == n]
        out.append((t[:, None, 0] + a[None, :, None] * (t[:, None, 1] - t[:, None, 0])
                    + b[None, :, None] * (t[:, None, 2] - t[:, None, 0])).reshape(-1, 3))
    return np.concatenate(out)


def penetration(moving: Solid, poses: np.ndarray, others: list[tuple[Solid, np.ndarray]]) -> float:
    """Metres: the deepest that ``moving`` reaches into any of ``others`` beyond how deep it was at first, or 0.

    ``moving`` is at world ``poses`` (F, 4, 4); two bodies placed touching may stay so, not go deeper.
    ``others``: each solid with its world poses at the same F frames. Points are tested both ways, so that either
    body's surface inside the other counts; frames where the bounding spheres do not meet are skipped.
    """
    worst = 0.0
    for solid, at in others:
        gap = np.linalg.norm(transform_points(poses, moving.centre[None])[:, 0]
                             - transform_points(at, solid.centre[None])[:, 0], axis=1)
        near = np.flatnonzero(gap < moving.radius + solid.radius)
        if not len(near):
            continue
        rel = se3_inverse(at[near]) @ poses[near]  # moving's frame -> the other's, per frame
        depth = np.maximum(_reach(moving, solid, rel), 0.0)
        worst = max(worst, float(depth.max() - (depth[0] if near[0] == 0 else 0.0)))
    return worst


def overlap(a: Solid, pose_a: np.ndarray, b: Solid, pose_b: np.ndarray) -> float:
    """Metres: how deep solids ``a`` and ``b`` at world poses (4, 4) reach into each other, either way; < 0 apart."""
    return float(_reach(a, b, (se3_inverse(pose_b) @ pose_a)[None])[0])


def _reach(a: Solid, b: Solid, rel: np.ndarray) -> np.ndarray:
    """(F,) metres: how deep ``a`` and ``b`` reach into each other, the deeper way; < 0 apart.

    Each of ``rel`` (F, 4, 4) takes ``a``'s frame to ``b``'s.
    """
    F = len(rel)
    into_b = b.depth(_moved(rel, a.points).reshape(-1, 3)).reshape(F, -1).max(1)
    return np.maximum(into_b, a.depth(_moved(se3_inverse(rel), b.points).reshape(-1, 3)).reshape(F, -1).max(1))


def _moved(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(F, N, 3): ``points`` (N, 3) moved by each of ``T`` (F, 4, 4) (a matrix product: einsum is slower here)."""
    return points @ T[:, :3, :3].transpose(0, 2, 1) + T[:, None, :3, 3]


def above_table(poses: np.ndarray, vertices: np.ndarray, top: float = 0.0) -> np.ndarray:
    """World ``poses`` (F, 4, 4) of a body, each lifted where the body would sink into the table.

    ``vertices`` (V, 3): the body's, in its frame. A pose whose lowest point is more than :data:`TOLERANCE_M`
    below the table ``top`` (metres) is lifted to it; the others are returned as they were.
    """
    low = transform_points(poses, vertices)[..., 2].min(-1)
    out = poses.copy()
    sunk = low < top - TOLERANCE_M
    out[sunk, 2, 3] += top - low[sunk]
    return out


def alternatives(prim) -> list:
    """What a :class:`~egotraj_builders.synthetic.motion.Primitive` that hits something may do instead.

    In order: go :data:`SHORTER` shares of its displacement and turn (a push stops before the bottle), or arc
    :data:`HIGHER` metres higher (a hand-over lifts the box over it; a slide has no arc to raise).
    """
    return [*(replace(prim, translation=f * np.asarray(prim.translation), angle=f * prim.angle) for f in SHORTER),
            *(replace(prim, lift=prim.lift + h) for h in HIGHER)]


def obstacles(bodies: list, moving: str, frames: np.ndarray, poses: dict) -> list[tuple[Solid, np.ndarray]]:
    """The rigid bodies a motion of ``moving`` must keep out of, each with its world poses at ``frames``.

    Not the room, the table (:func:`above_table`) or the hand. ``frames``: indices into ``poses[name]``.
    """
    skip = {moving, "room", "table", "hand"}
    return [(Solid.of(b), poses[b.name][frames]) for b in bodies if b.rigid and b.name not in skip]
