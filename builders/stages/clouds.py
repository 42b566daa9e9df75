"""Point-cloud helpers (voxels, normals, nearness, inner pixels, surface centroid, depth fused at rest), in metres.

Their output order is deterministic (Open3D's voxel_down_sample is not:
its hash-map order changes between runs, and ICP on reordered points differs in the last bits, which
breaks byte-identical rebuilds).
"""

from __future__ import annotations

import warnings

import numpy as np


def voxel_downsample(points: np.ndarray, colors: np.ndarray | None, voxel: float):
    """Mean point (and colour) per voxel of size ``voxel`` metres, ordered by voxel index."""
    p = np.asarray(points, dtype=np.float64)
    if not len(p):
        return p.reshape(0, 3), None if colors is None else np.zeros((0, 3))
    k = np.floor(p / voxel).astype(np.int64)
    k -= k.min(0)
    span = k.max(0) + 1
    key = (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]
    uniq, inv = np.unique(key, return_inverse=True)
    n = np.bincount(inv, minlength=len(uniq)).astype(np.float64)[:, None]
    mean = np.stack([np.bincount(inv, p[:, d], len(uniq)) for d in range(3)], 1) / n
    if colors is None:
        return mean, None
    c = np.asarray(colors, dtype=np.float64)
    return mean, np.stack([np.bincount(inv, c[:, d], len(uniq)) for d in range(3)], 1) / n


def make_cloud(points: np.ndarray, colors: np.ndarray | None = None, *, voxel: float | None = None,
               normal_radius: float | None = None):
    """An Open3D cloud, optionally voxel-downsampled (deterministically) and with normals."""
    import open3d as o3d

    if voxel:
        points, colors = voxel_downsample(points, colors, voxel)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if colors is not None:
        pc.colors = o3d.utility.Vector3dVector(np.asarray(colors, dtype=np.float64))
    if normal_radius:
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius, max_nn=30))
    return pc


def off_surface(depth: np.ndarray, mask: np.ndarray, *, window: int = 5, rel: float = 0.1) -> np.ndarray:
    """(H, W) bool: mask pixels whose depth is off the surface their mask neighbours agree on.

    Flying pixels: estimated depth smears silhouette pixels between the object and what is behind it. A
    pixel is off when its depth (metres, NaN = none) differs from the median of the mask's pixels in the
    ``window`` x ``window`` square around it by more than ``rel`` times that median. A surface seen at a
    grazing angle changes depth by far less than that between neighbours, so it is kept.
    """
    from egotraj_builders.stages.track import median_depth

    out = np.zeros(mask.shape, bool)
    if not mask.any():
        return out
    ys, xs = np.nonzero(mask)
    r, (H, W) = window // 2, mask.shape
    y1, y2, x1, x2 = max(0, ys.min() - r), min(H, ys.max() + r + 1), max(0, xs.min() - r), min(W, xs.max() + r + 1)
    m = mask[y1:y2, x1:x2]  # the mask's box and the window's reach: all the windows see
    d = np.where(m, depth[y1:y2, x1:x2], np.nan).astype(np.float32)
    med = median_depth(d, window, min_valid=1)
    with np.errstate(invalid="ignore"):
        out[y1:y2, x1:x2] = m & np.isfinite(d) & ~(np.abs(d - med) <= rel * med)
    return out


def inner_pixels(depth: np.ndarray, mask: np.ndarray, erode_px: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``(v, u)`` of the pixels of ``mask`` (H, W) bool with depth, ``erode_px`` or more inside its outline.

    ``depth`` (H, W) metres, NaN or 0 where none. The outline is left out: there a depth estimate mixes the
    object with what lies behind it.
    """
    import cv2

    inner = cv2.erode(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * erode_px + 1,) * 2))
    return np.nonzero(inner.astype(bool) & np.isfinite(depth) & (np.nan_to_num(depth) > 0))


def inner_pixels_at(depth: np.ndarray, mask: np.ndarray, side: int = 448) -> float:
    """How many :func:`inner_pixels` ``mask`` (H, W) would have in a ``side`` x ``side`` frame of the same view.

    The outline left out is 2 px at ``side`` (1 px at half the size, never less), and the count is scaled by
    ``side**2 / (H * W)``: a threshold on it means the same at any resolution.
    """
    k = np.sqrt(mask.size) / side
    return len(inner_pixels(depth, mask, max(1, round(2 * k)))[0]) / k ** 2


def surface_centroid(depth: np.ndarray, mask: np.ndarray, measured: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(3,) metres, camera coordinates (OpenCV axes): the centroid of the surface that every pixel of ``mask`` shows.

    ``measured`` (H, W) bool: the pixels whose ``depth`` (metres) is usable (in the mask, with depth, not
    flying: :func:`off_surface`); each other mask pixel (a hole in the depth, a flying pixel left out) takes the
    depth of the nearest measured pixel. The centroid of the measured pixels alone moves away from a hole: the
    trajectory's position would be that of another point of the object, by as much as the hole is large (a
    blob of missing depth over part of a bottle moved it 2.4 cm sideways: raw tuning take 0, 2 % depth error).
    NaN where no pixel is measured.
    """
    from scipy import ndimage

    from egotraj_data.geometry import backproject_pixels

    measured = measured & mask
    if not measured.any():
        return np.full(3, np.nan)
    ys, xs = np.nonzero(mask)
    y0, x0 = ys.min(), xs.min()
    box = (slice(y0, ys.max() + 1), slice(x0, xs.max() + 1))
    _, (iy, ix) = ndimage.distance_transform_edt(~measured[box], return_indices=True)
    z = depth[box][iy, ix][ys - y0, xs - x0]  # each mask pixel: its own depth, or its nearest measured one's
    return backproject_pixels(np.stack([xs, ys], -1).astype(np.float64), z, K).mean(0)


def facing_normals(cloud, eye: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points (N, 3) and unit normals of an Open3D ``cloud``, each normal turned to face the point ``eye``.

    ``eye`` (3,): a camera centre in the cloud's coordinates (metres). Normals are zeros where the cloud has none.
    """
    P, N = np.asarray(cloud.points), np.asarray(cloud.normals)
    if len(N) != len(P):
        return P, np.zeros_like(P)
    return P, np.where(((eye - P) * N).sum(1, keepdims=True) < 0, -N, N)


def within(points: np.ndarray, ref: np.ndarray, radius: float) -> np.ndarray:
    """(N,) bool: which of ``points`` (N, 3) lie within ``radius`` (metres) of one of ``ref`` (M, 3)."""
    from scipy.spatial import cKDTree

    if not len(points):
        return np.zeros(0, bool)
    d, _ = cKDTree(ref).query(points, k=1, distance_upper_bound=radius)
    return np.isfinite(d)


def fused_at_rest(depth0: np.ndarray, others: np.ndarray, K: np.ndarray, T_first_from_k: np.ndarray,
                  mask: np.ndarray) -> np.ndarray:
    """(H, W) metres: ``depth0`` with each ``mask`` pixel the median of its depth over frame 0 and ``others``.

    ``others`` (F, H, W): depth (metres, NaN or 0 = none) of frames in which what ``mask`` shows is at rest (a
    clip's lead-in), seen from ``T_first_from_k`` (F, 4, 4), first-frame camera from camera k in the depth's
    units (metric poses). A mask pixel is carried into frame k at its own depth (the mask's median where it
    has none), the depth found at the pixel it lands on is carried back into frame 0, and the pixel takes the
    median of those depths (along frame 0's optical axis, OpenCV axes) and its own. An estimator's per-pixel
    noise, holes and flying pixels differ from frame to frame and shrink in the median; its smooth scale error
    is much the same in neighbouring frames and stays. Pixels outside ``mask`` keep ``depth0``.
    """
    from egotraj_data.geometry import backproject_pixels, pixel_index, project, transform_points

    out = np.array(depth0, dtype=np.float64)
    v, u = np.nonzero(mask)
    z0 = np.where(out[v, u] > 0, out[v, u], np.nan)
    if not len(z0) or not np.isfinite(z0).any():
        return out
    X = backproject_pixels(np.stack([u, v], 1).astype(np.float64), np.where(np.isfinite(z0), z0, np.nanmedian(z0)), K)
    zs = [z0]
    for dk, Tk in zip(others, T_first_from_k):
        uv = project(transform_points(np.linalg.inv(Tk), X), K)
        ui, vi, inside = pixel_index(uv, out.shape)
        zk = np.full(len(z0), np.nan)
        zk[inside] = dk[vi[inside], ui[inside]]
        zk[~(zk > 0)] = np.nan
        zs.append(transform_points(Tk, backproject_pixels(uv, zk, K))[:, 2])
    with warnings.catch_warnings():  # a pixel no frame measured stays NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        out[v, u] = np.nanmedian(np.stack(zs), axis=0)
    return out.astype(np.asarray(depth0).dtype)
