"""Stage 2a, segmentation of the manipulated object in the first frame.

Backends: ``given`` (the clip's own mask: ``mask.png``, HOT3D's modal mask), ``oracle`` (the synthetic
truth, with the hand as a moving region), ``grabcut`` (CPU, from a box) and ``grounded_sam`` (Grounding DINO
+ SAM through transformers, in ``grounded_sam.py``). A segmenter returns :class:`Segmentation`: the
first-frame mask, a confidence score, and optionally per-frame masks of other moving things (hands) to
keep out of registration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Segmentation:
    """A first-frame object mask (H, W) bool, its confidence, optional moving masks (T, H, W), its box."""

    mask: np.ndarray  # (H, W) bool, first frame
    score: float
    dynamic: np.ndarray | None = None  # (T, H, W) bool: other moving pixels (hands), if known
    box: tuple[float, float, float, float] | None = None


class GivenMask:
    """The clip's own first-frame mask (``mask.png``, the dataset's object mask); score 1."""

    def __init__(self):
        """No parameters."""

    def segment(self, clip, object_name: str | None = None) -> Segmentation:
        """The given mask; ``ValueError`` when the clip has none."""
        if clip.mask is None:
            raise ValueError(f"{clip.root or 'clip'}: segmentation 'given' needs a first-frame mask (mask.png, or "
                             "the dataset's object mask); none is there (use grabcut or grounded_sam)")
        return Segmentation(np.asarray(clip.mask, bool), 1.0)


class OracleSegmenter:
    """The synthetic ground-truth mask (``clip.truth``); score 1; the hand's pixels as ``dynamic``."""

    def __init__(self):
        """No parameters."""

    def segment(self, clip, object_name: str | None = None) -> Segmentation:
        """The true mask; ``ValueError`` without the synthetic ground truth."""
        if clip.truth is None or clip.truth.mask is None:
            raise ValueError(f"{clip.root or 'clip'}: segmentation 'oracle' needs the synthetic ground truth "
                             "(use 'given' for mask.png, or grounded_sam)")
        return Segmentation(clip.truth.mask, 1.0, clip.truth.dynamic)


class GrabCutSegmenter:
    """OpenCV GrabCut initialised with a box: ``meta.json``'s ``box`` [x1, y1, x2, y2] (pixels).

    The score is the mask's share of the box, capped at 1 (a collapsed cut scores low).
    """

    def __init__(self, *, iterations: int = 4, box: list[float] | None = None):
        """``iterations`` of GrabCut; ``box`` overrides the clip's."""
        self.iterations, self.box = int(iterations), box

    def segment(self, clip, object_name: str | None = None) -> Segmentation:
        """GrabCut inside the box; the score penalises a collapsed cut."""
        import cv2

        box = self.box or clip.box
        if box is None:
            raise ValueError(f"{clip.root}: segmentation 'grabcut' needs a box (meta.json 'box': [x1, y1, x2, y2])")
        x1, y1, x2, y2 = (int(round(v)) for v in box)
        img = np.ascontiguousarray(clip.rgb[0][..., ::-1])
        mask = np.zeros(img.shape[:2], np.uint8)
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.grabCut(img, mask, (x1, y1, max(1, x2 - x1), max(1, y2 - y1)), bgd, fgd, self.iterations,
                    cv2.GC_INIT_WITH_RECT)
        m = (mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)
        area = max(1, (x2 - x1) * (y2 - y1))
        return Segmentation(m, float(min(1.0, m.sum() / (0.3 * area))), None, (x1, y1, x2, y2))


def box_iou(a, b) -> float:
    """IoU of two ``[x1, y1, x2, y2]`` boxes (pixels)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0
