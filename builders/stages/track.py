"""Stage 2c, point tracking: a built-in CPU tracker (pyramidal Lucas-Kanade), external tracks, or none.

Every backend's ``track(clip, mask, depth)`` returns :class:`Tracks`: pixel positions ``uv`` (T, N, 2) and
``visible`` (T, N), optionally camera-frame points ``xyz``. Lifting pixels to 3D with depth happens in the
motion stage, so any tracker works with any depth backend. ``none`` is for clips whose motion comes from
given object poses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egotraj_data.geometry import backproject_pixels, pixel_index, transform_points


@dataclass
class Tracks:
    """Tracked points of one clip.

    Tracked points: ``uv`` (T, N, 2) pixels (NaN once lost), ``visible`` (T, N) bool, optional
    ``xyz`` (T, N, 3) camera-frame points when the tracker gives 3D directly.
    """

    uv: np.ndarray
    visible: np.ndarray
    xyz: np.ndarray | None = None


def _grey(rgb: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


class LucasKanadeTracker:
    """OpenCV pyramidal LK, frame to frame, with a forward-backward check.

    Points are ``goodFeaturesToTrack`` corners inside the eroded first-frame mask (topped up with a
    grid so textureless objects still get points). A point is dropped for good when it leaves the
    frame, fails the forward-backward check (> ``fb_threshold`` px), or its depth jumps by more than
    ``depth_jump`` metres between consecutive frames (it slid onto the background).
    """

    def __init__(self, *, max_points: int = 400, window: int = 21, levels: int = 3, fb_threshold: float = 0.5,
                 min_distance: int = 3, quality: float = 0.005, erode_px: int = 2, depth_jump: float = 0.03,
                 depth_window: int = 5):
        """Corner and LK parameters (pixels), the depth-jump limit (metres) and its k x k median window."""
        self.max_points, self.window, self.levels = max_points, window, levels
        self.fb_threshold, self.min_distance, self.quality = fb_threshold, min_distance, quality
        self.erode_px, self.depth_jump, self.depth_window = erode_px, depth_jump, depth_window

    def seed_points(self, grey0: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(N, 2) float32 pixels to track: corners in the eroded mask, topped up with a grid."""
        import cv2

        m = mask.astype(np.uint8)
        if self.erode_px:
            eroded = cv2.erode(m, np.ones((2 * self.erode_px + 1,) * 2, np.uint8))
            m = eroded if eroded.sum() >= 20 else m
        pts = cv2.goodFeaturesToTrack(grey0, self.max_points, self.quality, self.min_distance, mask=m * 255)
        pts = np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2)
        if len(pts) < self.max_points // 2:  # top up with a grid over the mask
            ys, xs = np.nonzero(m)
            step = max(1, int(np.sqrt(len(xs) / max(1, self.max_points - len(pts)))))
            grid = np.stack([xs, ys], 1)[(xs % step == 0) & (ys % step == 0)].astype(np.float32)
            pts = np.concatenate([pts, grid[: self.max_points - len(pts)]])
        return pts.astype(np.float32)

    def track(self, clip, mask: np.ndarray, depth: np.ndarray | None = None) -> Tracks:
        """Track the mask's points through ``clip.rgb`` frame to frame."""
        import cv2

        rgb = clip.rgb
        T, H, W = rgb.shape[:3]
        greys = [_grey(f) for f in rgb]
        p = self.seed_points(greys[0], mask)
        n = len(p)
        uv = np.full((T, n, 2), np.nan, np.float32)
        vis = np.zeros((T, n), bool)
        uv[0], vis[0] = p, True
        lk = {"winSize": (self.window, self.window), "maxLevel": self.levels,
              "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
        alive = np.ones(n, bool)
        for t in range(1, T):
            idx = np.flatnonzero(alive)
            if not idx.size:
                break
            prev = uv[t - 1, idx].reshape(-1, 1, 2)
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(greys[t - 1], greys[t], prev, None, **lk)
            back, st2, _ = cv2.calcOpticalFlowPyrLK(greys[t], greys[t - 1], nxt, None, **lk)
            nxt, back = nxt.reshape(-1, 2), back.reshape(-1, 2)
            ok = (st.ravel() == 1) & (st2.ravel() == 1)
            ok &= np.linalg.norm(back - prev.reshape(-1, 2), axis=1) < self.fb_threshold
            ok &= (nxt[:, 0] >= 0) & (nxt[:, 0] <= W - 1) & (nxt[:, 1] >= 0) & (nxt[:, 1] <= H - 1)
            if depth is not None:
                z0 = sample_depth_robust(depth[t - 1], prev.reshape(-1, 2), self.depth_window)
                z1 = sample_depth_robust(depth[t], nxt, self.depth_window)
                ok &= ~(np.abs(z1 - z0) > self.depth_jump)  # NaN (no depth) does not drop a point
            alive[idx[~ok]] = False
            keep = idx[ok]
            uv[t, keep] = nxt[ok]
            vis[t, keep] = True
        return Tracks(uv, vis)


def sample_depth_robust(depth: np.ndarray, uv: np.ndarray, k: int = 5) -> np.ndarray:
    """Median depth of the k x k pixels around each ``uv`` (N, 2), ignoring holes (NaN).

    Robust to per-pixel noise, holes and flying pixels at depth edges (the median takes the
    majority surface); NaN where fewer than half the window has depth.
    """
    H, W = depth.shape
    r = k // 2
    u, v, _ = pixel_index(uv, depth.shape)
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    yy = np.clip(v[:, None] + dy.ravel(), 0, H - 1)
    xx = np.clip(u[:, None] + dx.ravel(), 0, W - 1)
    win = depth[yy, xx]
    enough = np.isfinite(win).sum(1) >= (k * k + 1) // 2
    out = np.full(len(uv), np.nan)
    if enough.any():
        out[enough] = np.nanmedian(win[enough], axis=1)
    return out


def median_depth(depth: np.ndarray, k: int = 5, min_valid: int | None = None) -> np.ndarray:
    """NaN-aware k x k median filter of a depth map (or crop): holes and flying pixels removed.

    NaN where fewer than ``min_valid`` of the window's pixels have depth (default: half of them).
    """
    H, W = depth.shape
    r = k // 2
    pad = np.pad(depth, r, mode="edge")
    stack = np.stack([pad[i : i + H, j : j + W] for i in range(k) for j in range(k)], axis=-1)
    valid = np.isfinite(stack).sum(-1) >= ((k * k + 1) // 2 if min_valid is None else min_valid)
    out = np.full(depth.shape, np.nan, dtype=np.float32)
    if valid.any():
        out[valid] = np.nanmedian(stack[valid], axis=-1)
    return out


def sample_depth(depth: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear depth at sub-pixel ``uv`` (N, 2); NaN where any of the 4 neighbours has no depth."""
    H, W = depth.shape
    u = np.clip(uv[:, 0], 0, W - 1.001)
    v = np.clip(uv[:, 1], 0, H - 1.001)
    x0, y0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fx, fy = u - x0, v - y0
    d00, d01 = depth[y0, x0], depth[y0, x0 + 1]
    d10, d11 = depth[y0 + 1, x0], depth[y0 + 1, x0 + 1]
    return (d00 * (1 - fx) * (1 - fy) + d01 * fx * (1 - fy) + d10 * (1 - fx) * fy + d11 * fx * fy).astype(np.float64)


class ExternalTracks:
    """Tracks computed elsewhere (SpaTracker, CoTracker, ...), read from a documented ``.npz``.

    The file holds ``tracks``: (T, N, 3) camera-frame points in metres (OpenCV axes), or (T, N, 2)
    pixels (then depth comes from the depth backend), and ``visible``: (T, N) bool. Read with
    ``allow_pickle=False``. ``path`` defaults to ``CLIP_DIR/tracks.npz``.
    """

    def __init__(self, *, path: str | None = None):
        """``path``: the ``.npz`` (default ``CLIP_DIR/tracks.npz``)."""
        self.path = path

    def track(self, clip, mask: np.ndarray, depth: np.ndarray | None = None) -> Tracks:
        """The file's tracks; 3D tracks get their pixels by projection with ``clip.K``."""
        from egotraj_data.geometry import project

        root = clip.root
        path = Path(self.path) if self.path else (root / "tracks.npz" if root else None)
        if path is None or not path.exists():
            raise FileNotFoundError(f"{path}: external tracks not found (expected tracks.npz with 'tracks', 'visible')")
        try:
            with np.load(path, allow_pickle=False) as z:
                if "tracks" not in z or "visible" not in z:
                    raise ValueError(f"{path}: needs arrays 'tracks' and 'visible', has {sorted(z.files)}")
                tr, vis = z["tracks"], z["visible"]
        except (OSError, ValueError, EOFError) as e:
            msg = str(e) if str(e).startswith(str(path)) else f"{path}: cannot read tracks ({type(e).__name__}: {e})"
            raise ValueError(msg) from None
        if tr.dtype.kind not in "fiu" or vis.dtype.kind not in "biu":
            raise ValueError(f"{path}: 'tracks' must be numeric and 'visible' boolean, got {tr.dtype} and {vis.dtype}")
        tr, vis = tr.astype(np.float64), vis.astype(bool)
        T = clip.n_frames
        if tr.ndim != 3 or tr.shape[0] != T or tr.shape[2] not in (2, 3) or vis.shape != tr.shape[:2]:
            raise ValueError(f"{path}: 'tracks' must be ({T}, N, 2|3) and 'visible' ({T}, N); "
                             f"got {tr.shape} and {vis.shape}")
        if tr.shape[2] == 2:
            return Tracks(tr.astype(np.float32), vis)
        uv = project(tr, clip.K).astype(np.float32)
        return Tracks(uv, vis & np.isfinite(uv).all(-1), xyz=tr)


class NoTracks:
    """No tracking (the motion comes from given object poses): zero points."""

    def __init__(self):
        """No parameters."""

    def track(self, clip, mask: np.ndarray, depth: np.ndarray | None = None) -> Tracks:
        """Empty tracks of shape (T, 0, 2)."""
        T = clip.n_frames
        return Tracks(np.zeros((T, 0, 2), np.float32), np.zeros((T, 0), bool))


def lift_tracks(tracks: Tracks, depth: np.ndarray, K: np.ndarray, poses: np.ndarray,
                k: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, 3) tracked points in first-frame coordinates and (T, N) validity (depth: k x k median if k > 1)."""
    T, N = tracks.visible.shape
    xyz = np.full((T, N, 3), np.nan)
    for t in range(T):
        if tracks.xyz is not None:
            cam = tracks.xyz[t]
        else:
            uv = np.nan_to_num(tracks.uv[t])
            z = sample_depth_robust(depth[t], uv, k) if k > 1 else sample_depth(depth[t], uv)
            cam = backproject_pixels(uv, z, K)
        xyz[t] = transform_points(poses[t], cam)
    ok = tracks.visible & np.isfinite(xyz).all(-1)
    return xyz, ok
