"""CPU ray-cast rendering of textured bodies (Open3D ``RaycastingScene``, no OpenGL).

Colour comes from a procedural solid texture evaluated in each body's own rest frame, so texture
moves rigidly with the body; it is supersampled (``ss`` rays per pixel, averaged) so that
fine texture does not alias. Depth and instance ids come from one ray through each pixel centre: the
depth is the exact z-depth of that ray's hit (rays are ``K⁻¹[u, v, 1]``, so ``t_hit`` is z).
Camera frames follow OpenCV axes; poses are ``T_world_from_x``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

BACKGROUND = np.array([0.42, 0.44, 0.47])
LIGHT = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])


@dataclass
class Texture:
    """Procedural solid texture: a product of plane waves, two colours, cycles per metre ``freq``."""

    base: np.ndarray
    accent: np.ndarray
    waves: np.ndarray  # (4, 3) wave vectors, radians per metre
    phases: np.ndarray  # (4,)

    @classmethod
    def random(cls, rng: np.random.Generator, freq: tuple[float, float]) -> Texture:
        """A random two-colour procedural texture with spatial frequencies in ``freq`` (cycles/metre)."""
        dirs = rng.normal(size=(4, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        k = 2 * np.pi * rng.uniform(*freq, size=(4, 1)) * dirs
        base = rng.uniform(0.15, 0.85, 3)
        accent = np.clip(1.0 - base + rng.normal(0, 0.15, 3), 0.05, 0.95)
        return cls(base, accent, k, rng.uniform(0, 2 * np.pi, 4))

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """(N, 3) rest-frame points (m) -> (N, 3) RGB in [0, 1]."""
        p = np.asarray(p, dtype=np.float32)
        s = p @ self.waves.T.astype(np.float32)  # (N, 4)
        s += self.phases.astype(np.float32)
        np.sin(s, out=s)
        v = s[:, 0] * s[:, 1]
        v += 0.5 * s[:, 2] * s[:, 3]  # in [-1.5, 1.5], blob-like: corners to track
        v *= 0.45
        v += 0.5
        np.clip(v, 0.0, 1.0, out=v)
        base = self.base.astype(np.float32)
        return base + v[:, None] * (self.accent - self.base).astype(np.float32)


@dataclass
class Body:
    """A renderable body: rest-frame mesh (vertices (V, 3), triangles (F, 3)), texture, instance id."""

    name: str
    instance_id: int
    vertices: np.ndarray
    triangles: np.ndarray
    texture: Texture
    rigid: bool = True
    rest_vertices: np.ndarray | None = None  # non-rigid bodies: texture coordinates per vertex
    meta: dict = field(default_factory=dict)

    @classmethod
    def from_mesh(cls, name: str, instance_id: int, mesh, texture: Texture, **kw) -> Body:
        """A body from an Open3D triangle mesh (vertices in metres, body frame)."""
        return cls(name, instance_id, np.asarray(mesh.vertices, dtype=np.float64),
                   np.asarray(mesh.triangles, dtype=np.int32), texture, **kw)


@dataclass
class Frame:
    """One rendered frame.

    One rendered frame: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres (0 = nothing hit),
    ``instance`` (H, W) uint8 instance ids (0 = background).
    """

    rgb: np.ndarray
    depth: np.ndarray
    instance: np.ndarray


def sample_offsets(samples: int) -> np.ndarray:
    """Sub-pixel offsets (S, 2) of a supersampling pattern, symmetric about the pixel centre.

    1: the centre; 2: the two diagonal points (±1/4, ±1/4); n² (4, 9, ...): an n x n grid.
    """
    if samples == 1:
        return np.zeros((1, 2))
    if samples == 2:
        return np.array([[-0.25, -0.25], [0.25, 0.25]])
    n = int(round(np.sqrt(samples)))
    if n * n != samples:
        raise ValueError(f"supersampling needs 1, 2 or a square number of samples per pixel, got {samples}")
    g = (np.arange(n) + 0.5) / n - 0.5
    return np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)[:, ::-1]


def _camera_dirs(K: np.ndarray, width: int, height: int, samples: int) -> np.ndarray:
    """(H * W * S, 3) float32 ray directions ``K⁻¹[u, v, 1]`` in the camera frame, S per pixel (pixel-major)."""
    off = sample_offsets(samples)
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    uu = u[..., None] + off[:, 0]
    vv = v[..., None] + off[:, 1]
    d = np.empty((height, width, len(off), 3), dtype=np.float32)
    d[..., 0] = (uu - K[0, 2]) / K[0, 0]
    d[..., 1] = (vv - K[1, 2]) / K[1, 1]
    d[..., 2] = 1.0
    return d.reshape(-1, 3)


def _fisheye_dirs(params, width: int, height: int, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Ray directions of a FISHEYE624 image.

    Ray directions (z = 1) through every sub-sample of a FISHEYE624 image, and per pixel whether its
    centre lies inside the model's domain (the rest is rendered black, as an Aria image's unlit corners).
    """
    from egotraj_builders.readers.aria import fisheye624_unproject

    off = sample_offsets(samples)
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    uv = np.stack([u[..., None] + off[:, 0], v[..., None] + off[:, 1]], -1)
    rays, ok = fisheye624_unproject(uv, params)
    rays[~ok] = [0.0, 0.0, 1.0]
    return rays.reshape(-1, 3).astype(np.float32), ok.all(-1)


class Renderer:
    """Renders a list of (body, pose) pairs from a pinhole camera, or an Aria fisheye (FISHEYE624) one.

    Args:
        K: (3, 3) pinhole intrinsics of the output image (pixels); ignored with ``fisheye``.
        width, height: output size in pixels.
        ss: colour samples per pixel (1 = none, 2 = two diagonal samples, 4 = a 2 x 2 grid, ...).
        threads: ray-casting threads (0 = Open3D's default, all cores).
        fisheye: FISHEYE624 parameters for this image size: rays come from that model (pixels outside
            ``valid_radius`` of the principal point, or outside the model's domain, are black and empty).
        valid_radius: the fisheye image circle's radius in pixels (Aria RGB: 707.5 at 1408).
    """

    def __init__(self, K: np.ndarray, width: int, height: int, *, ss: int = 2, threads: int = 1,
                 fisheye=None, valid_radius: float | None = None):
        self.K = np.asarray(K, dtype=np.float64)
        self.width, self.height, self.ss, self.threads = int(width), int(height), int(ss), int(threads)
        self.valid = None
        if fisheye is None:
            self._dirs = {s: _camera_dirs(self.K, self.width, self.height, s) for s in {1, self.ss}}
        else:
            from egotraj_builders.readers.aria import split_params

            self._dirs, valid = {}, None
            for s in sorted({1, self.ss}):
                self._dirs[s], ok = _fisheye_dirs(fisheye, self.width, self.height, s)
                valid = ok if valid is None else valid & ok
            if valid_radius is not None:
                _, _, cx, cy, *_ = split_params(fisheye)
                v, u = np.mgrid[0 : self.height, 0 : self.width]
                valid &= (u - cx) ** 2 + (v - cy) ** 2 <= valid_radius**2
            self.valid = valid

    def _rays(self, T_world_cam: np.ndarray, ss: int) -> np.ndarray:
        """World-frame rays (casting in the camera frame, rays all from the origin, measured 35 % slower)."""
        d = self._dirs[ss]
        rays = np.empty((len(d), 6), dtype=np.float32)
        rays[:, :3] = T_world_cam[:3, 3]
        np.matmul(d, T_world_cam[:3, :3].T.astype(np.float32), out=rays[:, 3:])
        return rays

    def render(self, items: list[tuple[Body, np.ndarray]], T_world_cam: np.ndarray,
               vertices: dict[str, np.ndarray] | None = None) -> Frame:
        """Render bodies at world poses.

        Render bodies at world poses (4x4 ``T_world_from_body``); ``vertices`` overrides the rest
        vertices of non-rigid bodies (their current shape, in the body frame).
        """
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        gid_to_item: dict[int, tuple[Body, np.ndarray]] = {}
        for body, pose in items:
            verts = (vertices or {}).get(body.name, body.vertices)
            vw = verts @ pose[:3, :3].T + pose[:3, 3]
            gid = scene.add_triangles(o3d.core.Tensor(vw.astype(np.float32)),
                                      o3d.core.Tensor(body.triangles.astype(np.uint32)))
            gid_to_item[gid] = (body, pose)
        h, w, ss = self.height, self.width, self.ss
        if ss == 1:
            centre = self._cast(scene, self._rays(T_world_cam, 1), want_colour=True, items=gid_to_item)
            rgb, depth, gid = centre["rgb"], centre["t"], centre["gid"]
        else:
            sub = self._cast(scene, self._rays(T_world_cam, ss), want_colour=True, items=gid_to_item)
            rgb = sub["rgb"].reshape(h * w, ss, 3).mean(axis=1)
            depth, gid = self._centre_depth(scene, sub, T_world_cam)
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32).reshape(h, w)
        if self.valid is not None:  # outside the fisheye's image circle: nothing seen
            rgb = np.where(self.valid.reshape(-1, 1), rgb.reshape(h * w, 3), 0.0)
            depth[~self.valid] = 0.0
            gid = np.where(self.valid.ravel(), gid.ravel(), -1)
        inst = np.zeros(h * w, np.uint8)
        for g, (body, _) in gid_to_item.items():
            inst[gid.ravel() == g] = body.instance_id
        return Frame((np.clip(rgb.reshape(h, w, 3), 0, 1) * 255 + 0.5).astype(np.uint8), depth, inst.reshape(h, w))

    def _centre_depth(self, scene, sub: dict, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact pixel-centre depth without casting every centre ray.

        Where all sub-samples of a pixel hit one triangle, 1/z is affine over it, so the mean of 1/z
        over the symmetric sub-sample grid is exactly 1/z at the centre. Only the other pixels (edges,
        where samples straddle triangles) get a centre ray.
        """
        import open3d as o3d

        h, w, ss = self.height, self.width, self.ss
        t = sub["t"].reshape(h * w, ss)
        gid = sub["gid"].reshape(h * w, ss)
        prim = sub["prim"].reshape(h * w, ss)
        same = (gid == gid[:, :1]).all(1) & (prim == prim[:, :1]).all(1) & np.isfinite(t).all(1)
        with np.errstate(divide="ignore"):
            depth = np.where(same, 1.0 / (1.0 / t).mean(1), np.nan)
        out_gid = np.where(same, gid[:, 0], -1)
        rest = np.flatnonzero(~same)
        if rest.size:
            rays = self._rays(T_world_cam, 1)[rest]
            ans = scene.cast_rays(o3d.core.Tensor(rays), nthreads=self.threads)
            depth[rest] = ans["t_hit"].numpy()
            out_gid[rest] = ans["geometry_ids"].numpy().astype(np.int64)
        out_gid[~np.isfinite(depth)] = -1
        return depth, out_gid

    def _cast(self, scene, rays: np.ndarray, *, want_colour: bool, items) -> dict:
        import open3d as o3d

        ans = scene.cast_rays(o3d.core.Tensor(rays), nthreads=self.threads)
        out = {"t": ans["t_hit"].numpy(), "gid": ans["geometry_ids"].numpy().astype(np.int64),
               "prim": ans["primitive_ids"].numpy(), "uv": ans["primitive_uvs"].numpy(),
               "n": ans["primitive_normals"].numpy(), "rays": rays}
        if want_colour:
            out["rgb"] = self._colour(out, items)
        return out

    def _colour(self, hit: dict, items) -> np.ndarray:
        t = hit["t"].ravel()
        rays = hit["rays"]
        hits = np.isfinite(t)
        # group hits by geometry with one radix sort (ids are small), then work on contiguous segments
        small = np.where(hits, hit["gid"].ravel(), len(items)).astype(np.uint8 if len(items) < 255 else np.uint16)
        order = np.argsort(small, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(np.bincount(small, minlength=len(items) + 1))])
        n_hit = int(bounds[len(items)])
        idx = order[:n_hit]
        P = rays[idx, 3:] * t[idx, None]  # rays share one origin: the camera centre
        P += rays[0, :3]
        shade = hit["n"].reshape(-1, 3)[idx] @ LIGHT.astype(np.float32)
        np.abs(shade, out=shade)
        shade *= 0.2
        shade += 0.8
        out = np.empty((n_hit, 3), dtype=np.float32)
        for g, (body, pose) in items.items():
            seg = slice(int(bounds[g]), int(bounds[g + 1]))
            if seg.start == seg.stop:
                continue
            if body.rigid:
                p = P[seg]
                p -= pose[:3, 3].astype(np.float32)
                local = p @ pose[:3, :3].astype(np.float32)  # R^T (p - t), row-wise
            else:  # barycentric interpolation of rest positions: the texture deforms with the cloth
                sel = idx[seg]
                tri = body.triangles[hit["prim"].ravel()[sel]]
                uv = hit["uv"].reshape(-1, 2)[sel]
                rest = body.rest_vertices if body.rest_vertices is not None else body.vertices
                local = ((1 - uv.sum(1))[:, None] * rest[tri[:, 0]] + uv[:, :1] * rest[tri[:, 1]]
                         + uv[:, 1:] * rest[tri[:, 2]])
            out[seg] = body.texture(local)
        out *= shade[:, None]
        rgb = np.empty((t.size, 3), dtype=np.float32)
        rgb[order[n_hit:]] = BACKGROUND
        rgb[idx] = out
        return rgb
