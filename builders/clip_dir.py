"""The clip-directory contract that ``egotraj extract`` reads and ``egotraj clips`` writes.

Layout of ``CLIP_DIR``:

- ``rgb/000000.png`` (or ``.jpg``), one per frame, numbered from 0 without gaps;
- ``depth/000000.png`` (uint16 millimetres) or ``.npy`` (float32 metres), optional, one per frame;
- ``intrinsics.json``: ``fx, fy, cx, cy, width, height`` (pixels, pinhole, undistorted);
- ``meta.json``: ``fps`` (required, Hz), optional ``action``, ``object``, ``box`` / ``interaction_box``
  ``[x1, y1, x2, y2]`` (pixels), ``timestamp`` (s), ``key`` (the sample key) and ``take``,
  ``lead_in_frames`` (the first N frames come before the action, the object at rest: the clip's lead-in,
  ``Clip.lead_in``), and free provenance keys (``source``, ``split``, ...);
- ``mask.png``: first-frame object mask (non-zero = object), optional; with ``lead_in_frames`` the mask of
  the first action frame (frame N);
- ``frames.json``: ``{"frames": [...], "times": [...]}``, each step's source frame index and time (s), optional
  (default ``0..T-1`` and ``i / fps``);
- ``camera_poses.json``: (T, 4, 4) ``T_first_from_t``, metres, optional, read only when asked for
  (``egotraj extract --camera-poses``);
- ``object_poses.json``: (T, 4, 4) ``T_first_from_object``, metres, optional (ground-truth object poses,
  HOT3D): the trajectory then comes from them.

Depth 0 or non-finite means "no measurement" and becomes NaN. Every error is one line naming the file and
the field, raised as :class:`~egotraj_builders.clip.ClipError` before anything runs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from egotraj_builders.clip import Clip, ClipError
from egotraj_builders.readers.common import read_json

from egotraj_data.conventions import DEPTH_SCALE_MM
from egotraj_data.geometry import intrinsics_matrix, se3_problems

INTRINSICS_KEYS = ("fx", "fy", "cx", "cy", "width", "height")
#: principal points may lie off-centre, but not further than this fraction of the image outside it
PRINCIPAL_POINT_SLACK = 0.25
#: camera poses: rotation blocks orthonormal to this, translations below this many metres
POSE_ROTATION_TOL = 1e-3
POSE_MAX_TRANSLATION_M = 100.0
_META_TYPES = {"fps": (int, float), "action": (str,), "object": (str,), "timestamp": (int, float),
               "box": (list,), "interaction_box": (list,), "key": (str,), "take": (str,), "lead_in_frames": (int,)}


def _read_json(path: Path, what: str):
    return read_json(path, what, error=ClipError)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def read_intrinsics(path: Path) -> tuple[np.ndarray, int, int]:
    """``K`` (3, 3) and the image size from ``intrinsics.json``, checked (positive, principal point near the image)."""
    d = _read_json(path, f"needs {', '.join(INTRINSICS_KEYS)}")
    if not isinstance(d, dict):
        raise ClipError(f"{path}: must be a JSON object with {', '.join(INTRINSICS_KEYS)}")
    missing = [k for k in INTRINSICS_KEYS if k not in d]
    if missing:
        raise ClipError(f"{path}: missing key(s) {missing}")
    bad = [k for k in INTRINSICS_KEYS if not _number(d[k]) or d[k] <= 0]
    if bad:
        raise ClipError(f"{path}: key(s) {bad} must be positive numbers, got {[d[k] for k in bad]}")
    w, h = d["width"], d["height"]
    if w != int(w) or h != int(h):
        raise ClipError(f"{path}: width and height must be whole pixels, got {w} x {h}")
    for k, size in (("cx", w), ("cy", h)):
        if not -PRINCIPAL_POINT_SLACK * size <= d[k] <= (1 + PRINCIPAL_POINT_SLACK) * size:
            raise ClipError(f"{path}: field '{k}' = {d[k]} is far outside the {int(w)}x{int(h)} image "
                            f"(allowed {-PRINCIPAL_POINT_SLACK * size:g} .. {(1 + PRINCIPAL_POINT_SLACK) * size:g})")
    return intrinsics_matrix(d["fx"], d["fy"], d["cx"], d["cy"]), int(w), int(h)


def read_meta(path: Path) -> dict:
    """``meta.json``, with the types of the fields the pipeline reads checked; ``fps`` is required."""
    meta = _read_json(path, "needs at least 'fps'")
    if not isinstance(meta, dict):
        raise ClipError(f"{path}: must be a JSON object, got {type(meta).__name__}")
    for k, types in _META_TYPES.items():
        if k in meta and meta[k] is not None and (not isinstance(meta[k], types) or isinstance(meta[k], bool)):
            raise ClipError(f"{path}: field '{k}' must be {' or '.join(t.__name__ for t in types)}, "
                            f"got {type(meta[k]).__name__} {meta[k]!r:.40}")
    if not _number(meta.get("fps")) or meta["fps"] <= 0:
        raise ClipError(f"{path}: field 'fps' must be a positive number (Hz), got {meta.get('fps')!r}")
    for k in ("box", "interaction_box"):
        if meta.get(k) is not None and (len(meta[k]) != 4 or not all(_number(v) for v in meta[k])):
            raise ClipError(f"{path}: field '{k}' must be [x1, y1, x2, y2] (4 numbers), got {meta[k]!r:.60}")
    return meta


def _numbered(folder: Path, exts: tuple[str, ...]) -> list[Path]:
    """``000000.<ext>``, ``000001.<ext>``, ... in order; a gap or a stray name is an error naming the file."""
    if not folder.is_dir():
        return []
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in exts)
    for i, p in enumerate(files):
        if p.stem != f"{i:06d}":
            raise ClipError(f"{folder / f'{i:06d}{p.suffix}'}: missing (frames must be numbered 000000, 000001, ... "
                            f"without gaps; found {p.name} in its place)")
    return files


def _complete(path: Path, data: bytes) -> None:
    """Reject truncated JPEG / PNG files (OpenCV would decode them with a grey tail and a warning naming no file)."""
    ext = path.suffix.lower()
    if ext in (".jpg", ".jpeg") and not data.rstrip(b"\x00").endswith(b"\xff\xd9"):
        raise ClipError(f"{path}: truncated JPEG (no end-of-image marker)")
    if ext == ".png" and b"IEND" not in data[-16:]:
        raise ClipError(f"{path}: truncated PNG (no IEND chunk)")


def read_image(path: Path, flags) -> np.ndarray:
    """Decode one image file completely, or raise :class:`ClipError` naming it."""
    import cv2

    try:
        data = path.read_bytes()
    except OSError as e:
        raise ClipError(f"{path}: cannot read ({type(e).__name__}: {e})") from None
    _complete(path, data)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise ClipError(f"{path}: cannot decode image (corrupt or not an image)")
    return img


def read_depth_file(path: Path) -> np.ndarray:
    """One depth frame in metres, NaN where there is no measurement (0 or non-finite)."""
    import cv2

    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except Exception as e:  # object arrays, truncated files: all named
            raise ClipError(f"{path}: cannot read depth ({type(e).__name__}: {e})") from None
        if d.dtype.kind not in "fiu":
            raise ClipError(f"{path}: depth must be a numeric array (metres), got dtype {d.dtype}")
        d = d.astype(np.float32)
    else:
        raw = read_image(path, cv2.IMREAD_UNCHANGED)
        if raw.dtype != np.uint16 or raw.ndim != 2:
            raise ClipError(f"{path}: depth PNG must be single-channel 16-bit (mm), got {raw.dtype} {raw.shape}")
        d = raw.astype(np.float32) / DEPTH_SCALE_MM
    d = d.copy()
    d[~np.isfinite(d) | (d <= 0)] = np.nan
    return d


def read_poses(path: Path, n_frames: int, what: str = "camera poses") -> np.ndarray:
    """(T, 4, 4) ``T_first_from_t`` poses from JSON (a list, or ``{"camera_poses": ...}``), checked as SE(3)."""
    data = _read_json(path, what)
    if isinstance(data, dict):
        data = next((data[k] for k in ("camera_poses", "object_poses", "poses") if k in data), None)
    try:
        P = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ClipError(f"{path}: {what} must be numbers of shape ({n_frames}, 4, 4) "
                        f"({type(e).__name__}: {e})") from None
    if P.shape != (n_frames, 4, 4):
        raise ClipError(f"{path}: {what} must have shape ({n_frames}, 4, 4), got {P.shape}")
    problems = se3_problems(P, rot_tol=POSE_ROTATION_TOL, max_translation=POSE_MAX_TRANSLATION_M)
    if what == "camera poses" and not problems and np.abs(P[0] - np.eye(4)).max() > 1e-6:
        problems = [f"the first pose must be the identity (T_first_from_first), got {P[0].round(4).tolist()}"]
    if problems:
        raise ClipError(f"{path}: {what}: {problems[0]}")
    return P


def _frames_and_times(root: Path, n: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    path = root / "frames.json"
    if not path.exists():
        return np.arange(n), np.arange(n) / fps
    d = _read_json(path, "frames and times")
    try:
        frames, times = np.asarray(d["frames"]), np.asarray(d["times"], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as e:
        raise ClipError(f"{path}: needs 'frames' (ints) and 'times' (seconds) ({type(e).__name__}: {e})") from None
    if frames.shape != (n,) or times.shape != (n,) or frames.dtype.kind not in "iu":
        raise ClipError(f"{path}: 'frames' (ints) and 'times' must each have {n} entries, "
                        f"got {frames.shape} {frames.dtype} and {times.shape}")
    if np.any(np.diff(frames) <= 0) or np.any(np.diff(times) <= 0) or not np.isfinite(times).all():
        raise ClipError(f"{path}: 'frames' and 'times' must increase")
    return frames.astype(np.int64), times


def read_clip(root: str | Path, *, camera_poses: str | Path | None = None) -> Clip:
    """Load and check a clip directory; raise :class:`ClipError` with a one-line reason on unusable input."""
    import cv2

    root = Path(root)
    if not root.is_dir():
        raise ClipError(f"{root}: not a directory")
    rgb_files = _numbered(root / "rgb", (".jpg", ".jpeg", ".png"))
    if len(rgb_files) < 2:
        raise ClipError(f"{root / 'rgb'}: {len(rgb_files)} frame(s); a clip needs at least 2 (rgb/000000.png, ...)")
    K, w, h = read_intrinsics(root / "intrinsics.json")
    meta = read_meta(root / "meta.json")
    rgb = []
    for p in rgb_files:
        img = read_image(p, cv2.IMREAD_COLOR)
        if img.shape[:2] != (h, w):
            raise ClipError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, intrinsics.json says {w}x{h}")
        rgb.append(img[..., ::-1])
    n = len(rgb)
    frames, times = _frames_and_times(root, n, float(meta["fps"]))
    depth = _read_depth(root, n, w, h)
    mask = _read_mask(root / "mask.png", w, h)
    poses = None if camera_poses is None else read_poses(Path(camera_poses), n)
    obj = read_poses(root / "object_poses.json", n, "object poses") if (root / "object_poses.json").exists() else None
    if obj is not None and poses is None:
        raise ClipError(f"{root / 'object_poses.json'}: object poses are in the first camera frame and need the "
                        f"camera poses too: pass --camera-poses {root / 'camera_poses.json'}")
    clip = Clip(np.stack(rgb), K, times, frames, float(meta["fps"]), depth=depth, mask=mask, T_world_camera=poses,
                T_world_object=obj, action=meta.get("action") or "", object_name=meta.get("object"),
                timestamp=meta.get("timestamp"), box=_box(meta.get("box")),
                interaction_box=_box(meta.get("interaction_box")), root=root, key=meta.get("key"),
                take=meta.get("take"))
    lead = meta.get("lead_in_frames") or 0
    if lead:
        if not 0 < lead <= n - 2:
            raise ClipError(f"{root / 'meta.json'}: field 'lead_in_frames' = {lead} must be between 0 and {n - 2} "
                            f"(the clip has {n} frames, the action at least 2)")
        clip = clip.split_lead_in(lead)
    return clip


def _box(v) -> tuple[float, float, float, float] | None:
    return None if v is None else tuple(float(x) for x in v)


def _read_depth(root: Path, n: int, w: int, h: int) -> np.ndarray | None:
    files = _numbered(root / "depth", (".png", ".npy"))
    if not files:
        return None
    if len(files) != n:
        raise ClipError(f"{root / 'depth'}: {len(files)} depth frames for {n} rgb frames")
    out = []
    for p in files:
        d = read_depth_file(p)
        if d.shape != (h, w):
            raise ClipError(f"{p}: depth is {d.shape[1] if d.ndim > 1 else '?'}x{d.shape[0]} pixels "
                            f"(shape {d.shape}), intrinsics.json says {w}x{h}")
        out.append(d)
    if not np.isfinite(out[0]).any():
        raise ClipError(f"{files[0]}: no valid depth in the first frame (all 0 / NaN)")
    return np.stack(out)


def _read_mask(path: Path, w: int, h: int) -> np.ndarray | None:
    import cv2

    if not path.exists():
        return None
    m = read_image(path, cv2.IMREAD_UNCHANGED)
    m = m.max(axis=2) if m.ndim == 3 else m
    if m.shape != (h, w):
        raise ClipError(f"{path}: mask is {m.shape[1]}x{m.shape[0]}, expected {w}x{h}")
    if not m.any():
        raise ClipError(f"{path}: mask is empty (no non-zero pixel)")
    return m > 0


def write_clip_dir(out: str | Path, clip: Clip, meta: dict | None = None, *, image_format: str = "png") -> Path:
    """Write ``clip`` in this contract (PNG frames are lossless, so a re-read gives the same pixels).

    ``meta``: extra provenance keys for ``meta.json`` (the sample key, take, description, ...). A lead-in is
    written as the first frames (``lead_in_frames``); camera and object poses are then relative to its first
    frame, as ``camera_poses.json`` always is to the directory's. Writes into a
    temporary sibling and renames it, so a half-written directory never takes the name.
    """
    import shutil

    from egotraj_builders.images import depth_png_bytes, jpeg_bytes, png_bytes

    out = Path(out)
    lead = 0 if clip.lead_in is None else clip.lead_in.n_frames
    clip = clip.with_lead_in()
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "rgb").mkdir(parents=True)
    for i, f in enumerate(clip.rgb):
        data = png_bytes(f) if image_format == "png" else jpeg_bytes(f, 95)
        (tmp / "rgb" / f"{i:06d}.{'png' if image_format == 'png' else 'jpg'}").write_bytes(data)
    if clip.depth is not None:
        (tmp / "depth").mkdir()
        for i, d in enumerate(clip.depth):
            (tmp / "depth" / f"{i:06d}.png").write_bytes(depth_png_bytes(d))
    if clip.mask is not None:
        (tmp / "mask.png").write_bytes(png_bytes(clip.mask.astype(np.uint8) * 255))
    K = clip.K
    w, h = clip.size
    files = {"intrinsics.json": {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "width": w, "height": h},
             "meta.json": {**(meta or {}), "fps": clip.fps, "action": clip.action, "object": clip.object_name,
                           "key": clip.key or (meta or {}).get("key"), "take": clip.take or (meta or {}).get("take"),
                           "timestamp": clip.timestamp, "box": None if clip.box is None else list(clip.box),
                           "interaction_box": None if clip.interaction_box is None else list(clip.interaction_box),
                           **({"lead_in_frames": lead} if lead else {})},
             "frames.json": {"frames": clip.frames.tolist(), "times": clip.times.tolist()}}
    if clip.camera_poses is not None:
        files["camera_poses.json"] = clip.camera_poses.tolist()
    if clip.object_poses is not None:
        files["object_poses.json"] = clip.object_poses.tolist()
    for name, obj in files.items():
        (tmp / name).write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n")
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    return out
