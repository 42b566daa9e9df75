"""The clip-directory contract that ``egotraj extract`` reads, and its reader.

``CLIP_DIR/rgb/000000.jpg`` (or ``.png``), one per frame, in order; ``depth/000000.png`` (uint16 mm)
or ``depth/000000.npy`` (float32 metres), optional; ``intrinsics.json`` (``fx, fy, cx, cy, width,
height``, pixels); ``mask.png`` (first-frame object mask, non-zero = object), optional;
``meta.json`` (``fps``, ``action``, ``object``, optional ``box`` [x1, y1, x2, y2]), optional.
Depth 0 or non-finite means "no measurement" and becomes NaN here. Every error is one line naming
the file (and the field).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egotraj_data.conventions import DEPTH_SCALE_MM
from egotraj_data.errors import EgoTrajError
from egotraj_data.geometry import intrinsics_matrix

INTRINSICS_KEYS = ("fx", "fy", "cx", "cy", "width", "height")


class ClipError(EgoTrajError, ValueError):
    """Unusable clip input; the message names the file."""


@dataclass
class Clip:
    """A loaded clip. Images (T, H, W, 3) uint8 RGB; depth (T, H, W) float32 metres, NaN = none."""

    rgb: np.ndarray
    K: np.ndarray
    depth: np.ndarray | None = None
    mask: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    camera_poses: np.ndarray | None = None  # (T, 4, 4) T_first_from_t, if known
    frames: np.ndarray | None = None  # source frame indices
    root: Path | None = None
    extras: dict = field(default_factory=dict)  # backend-specific side inputs (e.g. synthetic truth)

    @property
    def n_frames(self) -> int:
        return len(self.rgb)

    @property
    def size(self) -> tuple[int, int]:
        return self.rgb.shape[2], self.rgb.shape[1]


def _imread(path: Path, flags) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), flags)
    if img is None:
        raise ClipError(f"{path}: cannot decode image (corrupt or not an image)")
    return img


def read_intrinsics(path: Path) -> tuple[np.ndarray, int, int]:
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise ClipError(f"{path}: missing (needs {', '.join(INTRINSICS_KEYS)})") from None
    except json.JSONDecodeError as e:
        raise ClipError(f"{path}: not valid JSON ({e})") from None
    missing = [k for k in INTRINSICS_KEYS if k not in d]
    if missing:
        raise ClipError(f"{path}: missing key(s) {missing}")
    bad = [k for k in INTRINSICS_KEYS if not isinstance(d[k], (int, float)) or not np.isfinite(d[k]) or d[k] <= 0]
    if bad:
        raise ClipError(f"{path}: key(s) {bad} must be positive numbers")
    return intrinsics_matrix(d["fx"], d["fy"], d["cx"], d["cy"]), int(d["width"]), int(d["height"])


def _frame_files(folder: Path, exts: tuple[str, ...]) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in exts) if folder.is_dir() else []
    return files


def read_depth_file(path: Path) -> np.ndarray:
    """One depth frame in metres, NaN where there is no measurement (0 or non-finite)."""
    import cv2

    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False).astype(np.float32)
        except Exception as e:
            raise ClipError(f"{path}: cannot read depth ({type(e).__name__}: {e})") from None
    else:
        raw = _imread(path, cv2.IMREAD_UNCHANGED)
        if raw.dtype != np.uint16 or raw.ndim != 2:
            raise ClipError(f"{path}: depth PNG must be single-channel 16-bit (mm), got {raw.dtype} {raw.shape}")
        d = raw.astype(np.float32) / DEPTH_SCALE_MM
    d = d.copy()
    d[~np.isfinite(d) | (d <= 0)] = np.nan
    return d


def read_clip(root: str | Path, *, camera_poses: str | Path | None = None) -> Clip:
    """Load a clip directory; raise :class:`ClipError` with a one-line reason on unusable input."""
    import cv2

    root = Path(root)
    if not root.is_dir():
        raise ClipError(f"{root}: not a directory")
    rgb_files = _frame_files(root / "rgb", (".jpg", ".jpeg", ".png"))
    if not rgb_files:
        raise ClipError(f"{root / 'rgb'}: no frames (expected rgb/000000.jpg or .png)")
    K, w, h = read_intrinsics(root / "intrinsics.json")
    rgb = []
    for p in rgb_files:
        img = _imread(p, cv2.IMREAD_COLOR)
        if img.shape[:2] != (h, w):
            raise ClipError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, intrinsics.json says {w}x{h}")
        rgb.append(img[..., ::-1])
    clip = Clip(np.stack(rgb), K, root=root)
    depth_files = _frame_files(root / "depth", (".png", ".npy"))
    if depth_files:
        if len(depth_files) != len(rgb_files):
            raise ClipError(f"{root / 'depth'}: {len(depth_files)} depth frames for {len(rgb_files)} rgb frames")
        depth = np.stack([read_depth_file(p) for p in depth_files])
        if depth.shape[1:] != (h, w):
            raise ClipError(f"{depth_files[0]}: depth is {depth.shape[2]}x{depth.shape[1]}, expected {w}x{h}")
        if not np.isfinite(depth[0]).any():
            raise ClipError(f"{depth_files[0]}: no valid depth in the first frame (all 0 / NaN)")
        clip.depth = depth
    if (root / "mask.png").exists():
        m = _imread(root / "mask.png", cv2.IMREAD_UNCHANGED)
        m = m.max(axis=2) if m.ndim == 3 else m
        if m.shape != (h, w):
            raise ClipError(f"{root / 'mask.png'}: mask is {m.shape[1]}x{m.shape[0]}, expected {w}x{h}")
        if not m.any():
            raise ClipError(f"{root / 'mask.png'}: mask is empty (no non-zero pixel)")
        clip.mask = m > 0
    if (root / "meta.json").exists():
        try:
            clip.meta = json.loads((root / "meta.json").read_text())
        except json.JSONDecodeError as e:
            raise ClipError(f"{root / 'meta.json'}: not valid JSON ({e})") from None
    if camera_poses is not None:
        clip.camera_poses = read_camera_poses(Path(camera_poses), clip.n_frames)
    return clip


def read_camera_poses(path: Path, n_frames: int) -> np.ndarray:
    """Known camera poses: JSON (T, 4, 4) ``T_first_from_t`` (or ``{"camera_poses": ...}``)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ClipError(f"{path}: cannot read camera poses ({type(e).__name__}: {e})") from None
    P = np.asarray(data["camera_poses"] if isinstance(data, dict) else data, dtype=np.float64)
    if P.shape != (n_frames, 4, 4):
        raise ClipError(f"{path}: camera poses must have shape ({n_frames}, 4, 4), got {P.shape}")
    return P
