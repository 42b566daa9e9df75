"""Pictures of a sample's motion: ``egotraj viz`` (figure, video), the per-verb gallery, the card's examples.

Everything is drawn from a record in schema types: the object's box (``init_bbox``, moved by each step's
``positions`` and ``rotvecs``) and its centre, projected with the pinhole intrinsics into the first frame,
coloured by time (``viridis``: dark = start, yellow = end); the 3D panel shows the first camera's
coordinates turned so that up is up (x right, z forward, -y up; metres).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egotraj_data.geometry import intrinsics_matrix, project, rotvec_to_matrix

EDGES = [(0, 1), (0, 2), (0, 3), (1, 6), (1, 7), (2, 5), (2, 7), (3, 5), (3, 6), (4, 5), (4, 6), (4, 7)]
CMAP = "viridis"


def boxes_over_time(rec: dict) -> np.ndarray:
    """(T, 8, 3) box corners: the initial box moved by each step's rigid motion (first-camera coordinates)."""
    R = rotvec_to_matrix(rec["rotvecs"].astype(float))
    c0 = rec["positions"][0].astype(float)
    corners = rec["init_bbox"].astype(float) - c0
    return np.einsum("tij,nj->tni", R, corners) + rec["positions"][:, None].astype(float)


def _colours(T: int) -> np.ndarray:
    """(T, 3) uint8 BGR colours of the steps, from the colour map."""
    from matplotlib import colormaps

    rgb = colormaps[CMAP](np.linspace(0, 1, max(T, 2)))[:T, :3]
    return (rgb[:, ::-1] * 255).round().astype(np.uint8)


def _box(img: np.ndarray, uv: np.ndarray, colour, width: int) -> None:
    import cv2

    if not np.isfinite(uv).all():
        return
    for i, j in EDGES:
        cv2.line(img, tuple(np.round(uv[i]).astype(int)), tuple(np.round(uv[j]).astype(int)),
                 tuple(int(c) for c in colour), width, cv2.LINE_AA)


def overlay(rec: dict, *, upto: int | None = None, boxes: tuple[int, ...] | None = None,
            image: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB: the centre's projected path (to step ``upto``) and boxes at steps ``boxes``.

    ``image`` replaces the first frame (a later frame of the clip, for videos); ``boxes`` defaults to the
    first and the last step.
    """
    import cv2

    T = len(rec["positions"])
    upto = T - 1 if upto is None else upto
    boxes = (0, T - 1) if boxes is None else boxes
    img = np.ascontiguousarray((rec["image"] if image is None else image)[..., ::-1]).copy()
    width = max(1, round(img.shape[1] / 224))
    K = intrinsics_matrix(rec["fx"], rec["fy"], rec["cx"], rec["cy"])
    col = _colours(T)
    centre = project(rec["positions"].astype(float), K)
    for t in range(1, upto + 1):
        a, b = centre[t - 1], centre[t]
        if np.isfinite(a).all() and np.isfinite(b).all():
            cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)),
                     tuple(int(c) for c in col[t]), width + 1, cv2.LINE_AA)
    corners = boxes_over_time(rec)
    for t in boxes:
        _box(img, project(corners[t], K), col[t], width)
    return np.ascontiguousarray(img[..., ::-1])


def _axes3d(ax, rec: dict, every: int | None) -> None:
    """Positions coloured by time and the object's axes every ``every`` steps (default: 6 times), (x, z, -y) m."""
    p = rec["positions"].astype(float)
    R = rotvec_to_matrix(rec["rotvecs"].astype(float))
    size = float(np.ptp(rec["init_bbox"], axis=0).max()) * 0.3 or 0.02
    t = np.linspace(0, 1, len(p))
    ax.plot(p[:, 0], p[:, 2], -p[:, 1], color="0.6", lw=1)
    ax.scatter(p[:, 0], p[:, 2], -p[:, 1], c=t, cmap=CMAP, s=12, depthshade=False)
    every = every or max(1, len(p) // 6)
    for k in sorted(set(range(0, len(p), every)) | {len(p) - 1}):
        for axis, colour in zip(R[k].T, ("tab:red", "tab:green", "tab:blue")):
            d = axis * size
            ax.quiver(p[k, 0], p[k, 2], -p[k, 1], d[0], d[2], -d[1], color=colour, lw=1, arrow_length_ratio=0.2)
    lo, hi = p.min(0) - size, p.max(0) + size
    half = float((hi - lo).max()) / 2
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[2] - half, mid[2] + half)
    ax.set_zlim(-mid[1] - half, -mid[1] + half)
    ax.set_xlabel("x right (m)")
    ax.set_ylabel("z forward (m)")
    ax.set_zlabel("-y up (m)")
    ax.set_title("position, object axes (x r, y g, z b)", fontsize=8)


def figure(rec: dict, out: str | Path, *, every: int | None = None) -> Path:
    """The trajectory figure: the path and first / last boxes over the first frame, and the 3D panel."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    ax.imshow(overlay(rec))
    ax.set_axis_off()
    T = len(rec["positions"])
    ax.set_title(f"{rec.get('action_description', '')}\n{rec.get('key', '')}  ({T} steps, "
                 f"{T / float(rec.get('fps') or 20):.1f} s)", fontsize=8)
    bar = fig.colorbar(ScalarMappable(Normalize(0, (T - 1) / float(rec.get("fps") or 20)), cmap=CMAP), ax=ax,
                       fraction=0.04)
    bar.set_label("time (s)", fontsize=8)
    _axes3d(fig.add_subplot(1, 2, 2, projection="3d"), rec, every)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def video(rec: dict, out: str | Path, *, frames: list[np.ndarray] | None = None, fps: float | None = None) -> Path:
    """An MP4 (``.mp4``) or GIF (``.gif``) of the box at every step; the path grows with it.

    Each step is drawn over its own frame where ``frames`` (RGB, one per step) are given, else over the first.
    """
    out = Path(out)
    T = len(rec["positions"])
    if frames is not None and len(frames) < T:
        raise ValueError(f"{len(frames)} frames for {T} steps")
    images = [overlay(rec, upto=t, boxes=(t,), image=None if frames is None else frames[t]) for t in range(T)]
    fps = float(fps or rec.get("fps") or 20)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".gif":
        from PIL import Image

        pil = [Image.fromarray(i) for i in images]
        pil[0].save(out, save_all=True, append_images=pil[1:], duration=round(1000 / fps), loop=0)
    elif out.suffix.lower() == ".mp4":
        import cv2

        h, w = images[0].shape[:2]
        writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise OSError(f"{out}: OpenCV cannot write MP4 here")
        for i in images:
            writer.write(np.ascontiguousarray(i[..., ::-1]))
        writer.release()
    else:
        raise ValueError(f"{out}: the video must be .mp4 or .gif")
    return out


def gallery(records: list[dict], out: str | Path, *, per_verb: int = 3, max_verbs: int = 12) -> Path:
    """One PNG: a row per verb (the most frequent ``max_verbs``), up to ``per_verb`` samples each."""
    from collections import Counter

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    verbs = [v for v, _ in Counter(r["verb"] for r in records).most_common(max_verbs)]
    if not verbs:
        raise ValueError("no samples to draw")
    fig = Figure(figsize=(2.2 * per_verb, 2.3 * len(verbs)))
    FigureCanvasAgg(fig)
    for i, verb in enumerate(verbs):
        rs = [r for r in records if r["verb"] == verb][:per_verb]
        for j in range(per_verb):
            ax = fig.add_subplot(len(verbs), per_verb, i * per_verb + j + 1)
            ax.set_axis_off()
            if j < len(rs):
                ax.imshow(overlay(rs[j]))
                ax.set_title(rs[j]["action_normalized"][:40], fontsize=7)
        fig.axes[i * per_verb].text(-0.08, 0.5, verb, transform=fig.axes[i * per_verb].transAxes, rotation=90,
                                    ha="right", va="center", fontsize=9, weight="bold")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    return out
