"""Geometry on numpy arrays: rotation conversions, SE(3), back-projection, projection, rigid fits.

Conventions (the schema's): metres; camera frames use OpenCV axes (x right, y down, z forward);
quaternions are scalar-last ``(x, y, z, w)`` as scipy's; roll/pitch/yaw are rotations about the fixed
x, y, z axes applied in that order (scipy ``from_euler("xyz")``, extrinsic), radians; 4x4 transforms
``T_a_from_b`` map points of frame b into frame a: ``p_a = T_a_from_b @ p_b``.
Every function is vectorised over leading batch dimensions. Rotations go through
``scipy.spatial.transform.Rotation``; nothing here re-derives what scipy does.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from egotraj_data.errors import ConventionError

# ------------------------------------------------------------------------------------------ rotations


def _check_last(a: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[a.ndim - len(shape):] != shape or a.ndim < len(shape):
        raise ConventionError(f"{name} must have shape (..., {', '.join(map(str, shape))}), got {a.shape}")
    return a


def _rot(a: np.ndarray, kind: str) -> tuple[Rotation, tuple[int, ...]]:
    shape = {"rotvec": (3,), "quat": (4,), "matrix": (3, 3), "rpy": (3,)}[kind]
    a = _check_last(a, shape, kind)
    lead = a.shape[: a.ndim - len(shape)]
    flat = a.reshape((-1, *shape))
    if kind == "rotvec":
        r = Rotation.from_rotvec(flat)
    elif kind == "quat":
        r = Rotation.from_quat(flat)  # scalar-last
    elif kind == "matrix":
        r = Rotation.from_matrix(flat)
    else:
        r = Rotation.from_euler("xyz", flat)
    return r, lead


def _out(r: Rotation, lead: tuple[int, ...], kind: str) -> np.ndarray:
    if kind == "rotvec":
        v = r.as_rotvec()
    elif kind == "quat":
        v = r.as_quat(canonical=True)
    elif kind == "matrix":
        v = r.as_matrix()
    else:
        v = r.as_euler("xyz")
    return v.reshape(lead + v.shape[1:])


def convert_rotation(a: np.ndarray, src: str, dst: str) -> np.ndarray:
    """Convert rotations between ``rotvec`` (3), ``quat`` (4, xyzw), ``matrix`` (3x3) and ``rpy`` (3).

    Convention:
        Quaternions are scalar-last and returned canonical (w >= 0). ``rpy`` is extrinsic x-y-z
        (roll about x, then pitch about y, then yaw about z), radians, as scipy's ``"xyz"``.

    Example:
        >>> convert_rotation(np.array([0.0, 0.0, np.pi / 2]), "rotvec", "quat").round(4).tolist()
        [0.0, 0.0, 0.7071, 0.7071]
    """
    r, lead = _rot(a, src)
    return _out(r, lead, dst)


def pose_6d(positions: np.ndarray, rotvecs: np.ndarray, rotation: str = "rpy") -> np.ndarray:
    """(..., 3) positions (m) and rotation vectors -> (..., 6) ``[x, y, z, r0, r1, r2]``.

    Convention:
        ``rotation`` is the form of columns 3:6: ``"rpy"`` (extrinsic x-y-z, the paper's tokenised form)
        or ``"rotvec"`` (the official release's).

    Example:
        >>> pose_6d(np.zeros((1, 3)), np.array([[0.0, 0.0, 0.5]])).round(3).tolist()
        [[0.0, 0.0, 0.0, 0.0, 0.0, 0.5]]
    """
    if rotation not in ("rpy", "rotvec"):
        raise ConventionError(f"rotation must be 'rpy' or 'rotvec', got {rotation!r}")
    rot = np.asarray(rotvecs, dtype=np.float64)
    if rotation == "rpy":
        rot = convert_rotation(rot, "rotvec", "rpy")
    return np.concatenate([np.asarray(positions, dtype=np.float64), rot], axis=-1)


def split_pose_6d(traj: np.ndarray, rotation: str = "rpy") -> tuple[np.ndarray, np.ndarray]:
    """(..., 6) poses as :func:`pose_6d` writes them -> ``(positions, rotvecs)``."""
    if rotation not in ("rpy", "rotvec"):
        raise ConventionError(f"rotation must be 'rpy' or 'rotvec', got {rotation!r}")
    t = _check_last(traj, (6,), "traj")
    rot = t[..., 3:6]
    if rotation == "rpy":
        rot = convert_rotation(rot, "rpy", "rotvec")
    return t[..., :3].copy(), rot


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors (radians) -> (..., 3, 3) matrices."""
    return convert_rotation(rotvec, "rotvec", "matrix")


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) rotation vectors, angle in [0, pi]."""
    return convert_rotation(R, "matrix", "rotvec")


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) scalar-last quaternions -> (..., 3, 3) matrices."""
    return convert_rotation(q, "quat", "matrix")


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) matrices -> (..., 4) canonical scalar-last quaternions."""
    return convert_rotation(R, "matrix", "quat")


def rotvec_to_quat(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 4) canonical scalar-last quaternions."""
    return convert_rotation(rotvec, "rotvec", "quat")


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) scalar-last quaternions -> (..., 3) rotation vectors."""
    return convert_rotation(q, "quat", "rotvec")


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, yaw (extrinsic x-y-z, radians) -> (..., 3, 3)."""
    return convert_rotation(rpy, "rpy", "matrix")


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) roll, pitch, yaw (extrinsic x-y-z): roll, yaw in (-pi, pi], pitch in [-pi/2, pi/2]."""
    return convert_rotation(R, "matrix", "rpy")


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder scalar-first quaternions (HOT3D's ``q_w, q_x, q_y, q_z``) to the schema's scalar-last."""
    q = _check_last(q, (4,), "quaternion")
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder scalar-last quaternions to scalar-first."""
    q = _check_last(q, (4,), "quaternion")
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def geodesic_angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle of ``R_aᵀ R_b`` in radians, ``arccos((tr(R_aᵀ R_b) - 1) / 2)`` with the cosine clipped to [-1, 1].

    Shapes (..., 3, 3) broadcast; returns (...). 0 for equal rotations, pi for a half turn.
    """
    R_a = _check_last(R_a, (3, 3), "R_a")
    R_b = _check_last(R_b, (3, 3), "R_b")
    tr = np.einsum("...ji,...ji->...", R_a, R_b)  # tr(R_aᵀ R_b) without forming the product
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles (radians) into [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


# ---------------------------------------------------------------------------------------------- SE(3)


def se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Stack (..., 3, 3) rotations and (..., 3) translations into (..., 4, 4) transforms."""
    R = _check_last(R, (3, 3), "R")
    t = _check_last(t, (3,), "t")
    lead = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*lead, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def rotation_about(R: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(..., 4, 4) rigid transforms that rotate by ``R`` (..., 3, 3) about ``point`` (..., 3), which stays put.

    ``x -> R (x - point) + point``, in whatever frame ``point`` is given (metres).
    """
    R = _check_last(R, (3, 3), "R")
    point = _check_last(point, (3,), "point")
    return se3(R, point - np.einsum("...ij,...j->...i", R, point))


def se3_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4): ``[Rᵀ, -Rᵀ t]``, exact for rigid motions."""
    T = _check_last(T, (4, 4), "T")
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return se3(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def se3_compose(*Ts: np.ndarray) -> np.ndarray:
    """Compose transforms left to right: ``se3_compose(T_a_b, T_b_c) = T_a_c``."""
    if not Ts:
        raise ValueError("se3_compose needs at least one transform")
    out = _check_last(Ts[0], (4, 4), "T")
    for T in Ts[1:]:
        out = out @ _check_last(T, (4, 4), "T")
    return out


def se3_problems(T: np.ndarray, *, rot_tol: float = 1e-3, max_translation: float | None = None) -> list[str]:
    """What keeps (N, 4, 4) matrices from being rigid transforms; an empty list when they are.

    Checks: finite entries, bottom row ``[0, 0, 0, 1]`` (to 1e-6), rotation blocks orthonormal with
    determinant +1 (``|R Rᵀ - I| <= rot_tol``: a scale or shear fails), and, if given, translations of at
    most ``max_translation`` (metres). Each message names the first offending index.

    Example:
        >>> se3_problems(np.eye(4)[None] * 2)
        ['pose 0: bottom row must be [0, 0, 0, 1], got [0.0, 0.0, 0.0, 2.0]']
    """
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        return [f"must have shape (N, 4, 4), got {T.shape}"]
    out: list[str] = []
    finite = np.isfinite(T).all(axis=(1, 2))
    if not finite.all():
        return [f"pose {int(np.flatnonzero(~finite)[0])}: has non-finite entries"]
    bad = np.flatnonzero(np.abs(T[:, 3] - [0, 0, 0, 1]).max(axis=1) > 1e-6)
    if bad.size:
        out.append(f"pose {int(bad[0])}: bottom row must be [0, 0, 0, 1], got {T[bad[0], 3].tolist()}")
    R = T[:, :3, :3]
    err = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((err > rot_tol) | (np.linalg.det(R) < 0))
    if bad.size:
        out.append(f"pose {int(bad[0])}: rotation block is not a rotation (|R Rᵀ - I| = {err[bad[0]]:.3g}, "
                   f"det {np.linalg.det(R[bad[0]]):.3g}; a scale or shear?)")
    if max_translation is not None:
        dist = np.linalg.norm(T[:, :3, 3], axis=1)
        bad = np.flatnonzero(dist > max_translation)
        if bad.size:
            out.append(f"pose {int(bad[0])}: translation {dist[bad[0]]:.3g} m exceeds {max_translation:g} m")
    return out


def transform_points(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply (..., 4, 4) transforms to (..., N, 3) points: ``R p + t``."""
    T = _check_last(T, (4, 4), "T")
    p = _check_last(p, (3,), "points")
    return np.einsum("...ij,...nj->...ni", T[..., :3, :3], p) + T[..., None, :3, 3]


# ------------------------------------------------------------------------------------- camera geometry


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Pinhole matrix ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (pixels)."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def backproject_pixels(uv: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Lift pixels to camera points: ``p = d K⁻¹ [u, v, 1]ᵀ``.

    Args:
        uv: (..., 2) pixel coordinates (u right, v down; pixel centres at integers).
        depth: (...) z-depth in metres (not ray length).
        K: (3, 3) or (..., 3, 3) pinhole matrix.

    Returns:
        (..., 3) points in the camera frame (OpenCV axes), metres.
    """
    uv = _check_last(uv, (2,), "uv")
    K = _check_last(K, (3, 3), "K")
    d = np.asarray(depth, dtype=np.float64)
    x = (uv[..., 0] - K[..., 0, 2]) / K[..., 0, 0]
    y = (uv[..., 1] - K[..., 1, 2]) / K[..., 1, 1]
    return np.stack([x * d, y * d, d], axis=-1)


def has_depth(depth: np.ndarray) -> np.ndarray:
    """(...) bool: where a depth map (metres) holds a measurement: finite and above 0 (0 or NaN = none)."""
    depth = np.asarray(depth)
    return np.isfinite(depth) & (depth > 0)


def backproject_depth(depth: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a whole (H, W) depth map (metres; 0 or non-finite = no measurement).

    Returns:
        ``(points (H, W, 3), valid (H, W) bool)``; invalid pixels hold NaN.
    """
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ConventionError(f"depth must have shape (H, W), got {depth.shape}")
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    valid = has_depth(depth)
    pts = backproject_pixels(np.stack([u, v], -1), np.where(valid, depth, np.nan), K)
    return pts, valid


def project(points: np.ndarray, K: np.ndarray, min_depth: float = 1e-6) -> np.ndarray:
    """Project (..., 3) camera points to (..., 2) pixels: ``u = fx x/z + cx``, ``v = fy y/z + cy``.

    Points with ``z < min_depth`` (behind or on the camera plane) give NaN.
    """
    p = _check_last(points, (3,), "points")
    K = _check_last(K, (3, 3), "K")
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        zs = np.where(z >= min_depth, z, np.nan)
        u = _expand(K[..., 0, 0], p) * p[..., 0] / zs + _expand(K[..., 0, 2], p)
        v = _expand(K[..., 1, 1], p) * p[..., 1] / zs + _expand(K[..., 1, 2], p)
    return np.stack([u, v], axis=-1)


def pixel_index(uv: np.ndarray, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixel each image point ``uv`` (..., 2) falls in: ``(column, row, inside)``, each (...,).

    Pixel centres lie at integer coordinates (OpenCV), so pixel ``(u, v)`` covers ``[u - 0.5, u + 0.5) x
    [v - 0.5, v + 0.5)``; ``inside``: the point lies in an image of ``shape`` ``(H, W, ...)``, NaN (behind
    the camera, :func:`project`) never. The indices are clipped into the image, so that they index it
    wherever ``inside`` is False too. The stages that read the pixel under a projected point ask this (bilinear
    samplers, which need the neighbours, keep their own margins).
    """
    uv = _check_last(uv, (2,), "uv")
    H, W = shape[:2]
    with np.errstate(invalid="ignore"):
        col, row = np.floor(uv[..., 0] + 0.5), np.floor(uv[..., 1] + 0.5)
        inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    col = np.clip(np.nan_to_num(col), 0, W - 1).astype(np.intp)
    return col, np.clip(np.nan_to_num(row), 0, H - 1).astype(np.intp), inside


def _expand(k: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Broadcast a per-camera scalar (B...) against points (B..., N..., 3)."""
    k = np.asarray(k)
    return k.reshape(k.shape + (1,) * (p.ndim - 1 - k.ndim))


# ------------------------------------------------------------------------------------------ rigid fits


def kabsch(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None, *, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares similarity/rigid fit ``dst ≈ s R src + t`` (Kabsch; Umeyama with ``with_scale``).

    ``H = Σ w (src - c_src)(dst - c_dst)ᵀ = U Σ Vᵀ``, ``R = V diag(1, 1, det(V Uᵀ)) Uᵀ`` (reflection fix).

    Args:
        src: (..., N, 3) points.
        dst: (..., N, 3) the corresponding points.
        weights: optional (..., N) non-negative weights.
        with_scale: also fit an isotropic scale (Umeyama); otherwise ``s = 1``.

    Returns:
        ``(R (..., 3, 3), t (..., 3), s (...))``.
    """
    src = _check_last(src, (3,), "src")
    dst = _check_last(dst, (3,), "dst")
    if src.shape != dst.shape:
        raise ConventionError(f"src and dst must have the same shape, got {src.shape} and {dst.shape}")
    w = np.ones(src.shape[:-1]) if weights is None else np.asarray(weights, dtype=np.float64)
    wsum = w.sum(-1, keepdims=True)
    if np.any(wsum <= 0):
        raise ValueError("kabsch needs positive total weight")
    wn = (w / wsum)[..., None]
    cs, cd = (wn * src).sum(-2), (wn * dst).sum(-2)
    a, b = src - cs[..., None, :], dst - cd[..., None, :]
    H = np.einsum("...ni,...nj->...ij", wn * a, b)
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    R = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)
    if with_scale:
        var = (wn[..., 0] * (a**2).sum(-1)).sum(-1)
        s = (S[..., 0] + S[..., 1] + d * S[..., 2]) / var
    else:
        s = np.ones(src.shape[:-2])
    t = cd - s[..., None] * np.einsum("...ij,...j->...i", R, cs)
    return R, t, s
