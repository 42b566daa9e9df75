"""Stage outputs computed earlier (``egotraj precompute``: the model stages run once on a GPU), read back.

Layout of the directory, all in the clips' upright pinhole pixels:

- ``depth/<take>/<frame:06d>.png``: uint16 millimetres (0 = none), per take and source frame index, so any
  window of the take can use it;
- ``masks/<key>.png`` and ``masks/<key>.json`` (``frame``: the source frame it is of, ``score``, ``box``): the
  first-frame object mask of sample ``key``;
- ``spans/<key>.json``: ``start_s``, ``end_s`` (the clip's clock) and the ``description`` they were found for.

A missing file, or a mask of another frame than the clip's first, is an error naming the file.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def overrides_for(root: str | Path) -> dict:
    """Stage overrides using whichever of depth / masks / spans ``root`` holds."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such directory (written by `egotraj precompute`)")
    out = {}
    for stage, sub in (("depth", "depth"), ("segment", "masks"), ("localize", "spans")):
        if (root / sub).is_dir():
            out[stage] = {"backend": "precomputed", "params": {"root": str(root)}}
    if not out:
        raise FileNotFoundError(f"{root}: holds none of depth/, masks/, spans/")
    return out


def _need(clip, what: str) -> str:
    value = getattr(clip, what)
    if not value:
        raise ValueError(f"precomputed outputs are looked up by the clip's {what}, and this clip has none")
    return value


class PrecomputedDepth:
    """Depth maps from ``root/depth/<take>/<frame>.png`` (metres, NaN = none)."""

    def __init__(self, *, root: str):
        """``root``: the ``egotraj precompute`` output directory."""
        self.root = Path(root)

    def estimate(self, clip) -> np.ndarray:
        """Each frame's stored depth; ``FileNotFoundError`` / ``ClipError`` naming the file."""
        from egotraj_builders.clip_dir import read_depth_file

        folder = self.root / "depth" / _need(clip, "take")
        out = []
        for i in clip.frames:
            path = folder / f"{int(i):06d}.png"
            if not path.exists():
                raise FileNotFoundError(f"{path}: no precomputed depth for frame {int(i)} of take {clip.take}")
            d = read_depth_file(path)
            if d.shape != clip.rgb.shape[1:3]:
                raise ValueError(f"{path}: depth is {d.shape[1]}x{d.shape[0]}, the clip's frames "
                                 f"{clip.rgb.shape[2]}x{clip.rgb.shape[1]}")
            out.append(d)
        return np.stack(out)


class PrecomputedMask:
    """The first-frame mask of the clip's sample from ``root/masks/<key>.png`` (+ ``.json``)."""

    def __init__(self, *, root: str):
        """``root``: the ``egotraj precompute`` output directory."""
        self.root = Path(root)

    def segment(self, clip, object_name: str | None = None):
        """The stored mask, its score and box; an error if it is of another frame than the clip's first."""
        import cv2
        from egotraj_builders.clip_dir import read_image
        from egotraj_builders.stages.segment import Segmentation

        key = _need(clip, "key")
        png, meta = self.root / "masks" / f"{key}.png", self.root / "masks" / f"{key}.json"
        if not png.exists() or not meta.exists():
            raise FileNotFoundError(f"{png}: no precomputed mask (and .json) for sample {key}")
        info = json.loads(meta.read_text())
        if int(info["frame"]) != int(clip.frames[0]):
            raise ValueError(f"{meta}: the mask is of frame {info['frame']}, the clip starts at frame "
                             f"{int(clip.frames[0])} (localised differently?)")
        m = read_image(png, cv2.IMREAD_UNCHANGED) > 0
        box = info.get("box")
        return Segmentation(m, float(info.get("score", 1.0)), None, None if box is None else tuple(box))


class PrecomputedSpan:
    """The action's span from ``root/spans/<key>.json``."""

    def __init__(self, *, root: str):
        """``root``: the ``egotraj precompute`` output directory."""
        self.root = Path(root)

    def localize(self, clip, description=None) -> tuple[float, float]:
        """``(start_s, end_s)`` as stored."""
        path = self.root / "spans" / f"{_need(clip, 'key')}.json"
        if not path.exists():
            raise FileNotFoundError(f"{path}: no precomputed span for sample {clip.key}")
        d = json.loads(path.read_text())
        return float(d["start_s"]), float(d["end_s"])
